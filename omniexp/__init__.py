"""omniexp: configuration-driven RL experiments on omnidirectional-robot pose control."""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

if "omniexp/OmniPose-v0" not in registry:
    register(id="omniexp/OmniPose-v0", entry_point="omniexp.env.omni_pose_env:OmniPoseEnv")
if "omniexp/OmniPoseGoal-v0" not in registry:
    register(
        id="omniexp/OmniPoseGoal-v0",
        entry_point="omniexp.env.goal_env:OmniPoseGoalEnv",
        max_episode_steps=500,  # the inner env's default limit; it truncates there itself
    )
