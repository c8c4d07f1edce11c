"""The OmniPose gymnasium environment and its pluggable pieces."""

from omniexp.env.omni_pose_env import OmniPoseEnv

__all__ = ["OmniPoseEnv"]
