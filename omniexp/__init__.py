"""omniexp: configuration-driven RL experiments on omnidirectional-robot pose control."""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

if "omniexp/OmniPose-v0" not in registry:
    register(
        id="omniexp/OmniPose-v0",
        entry_point="omniexp.env.omni_pose_env:OmniPoseEnv",
        # gymnasium.make_vec(..., vectorization_mode="vector_entry_point"): N robots batched
        vector_entry_point="omniexp.env.vector_env:OmniPoseVectorEnv",
        # the env's default limit; it truncates there itself, so make's TimeLimit agrees
        # (make_vec passes it to the vector env as its max_episode_steps)
        max_episode_steps=500,
    )
if "omniexp/OmniPoseGoal-v0" not in registry:
    register(
        id="omniexp/OmniPoseGoal-v0",
        entry_point="omniexp.env.goal_env:OmniPoseGoalEnv",
        max_episode_steps=500,  # the inner env's default limit; it truncates there itself
    )
