"""``omniexp/OmniPoseGoal-v0``: the goal-conditioned form HER implementations expect."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import omniexp  # noqa: F401  (registers the envs)
from omniexp.env.goal_env import OmniPoseGoalEnv


def test_passes_the_checkers_and_registers_its_time_limit() -> None:
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make("omniexp/OmniPoseGoal-v0")
    assert env.spec is not None and env.spec.max_episode_steps == 500
    gym_check(env.unwrapped)
    sb3_check(OmniPoseGoalEnv(), warn=True)


def test_compute_reward_is_the_step_reward_and_batches() -> None:
    env = OmniPoseGoalEnv()
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    achieved, desired, rewards = [], [], []
    for _ in range(50):
        obs, reward, terminated, truncated, info = env.step(
            rng.uniform(-1, 1, 3).astype(np.float32)
        )
        assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        rewards.append(reward)
        if terminated or truncated:
            obs, _ = env.reset()
    batched = env.compute_reward(np.array(achieved), np.array(desired), [{}] * len(rewards))
    np.testing.assert_array_equal(batched, rewards)
    # relabelled with the achieved goal itself, every transition reaches it
    np.testing.assert_array_equal(
        env.compute_reward(np.array(achieved), np.array(achieved), None), 0
    )


@pytest.mark.parametrize(
    ("offset", "dtheta_deg", "reward"),
    [(0.0, 0.0, 0.0), (0.019, 0.0, 0.0), (0.021, 0.0, -1.0), (0.0, 0.99, 0.0), (0.0, 1.01, -1.0)],
)
def test_the_tolerance_is_in_metres_and_degrees(
    offset: float, dtheta_deg: float, reward: float
) -> None:
    env = OmniPoseGoalEnv()
    env.reset(seed=0)
    x, y, theta = 5.0, 5.0, 3.1  # near +-pi: the angle difference wraps
    goal = env._goal(np.array([x, y, theta]))
    moved = env._goal(np.array([x + offset, y, theta + np.radians(dtheta_deg)]))
    assert env.compute_reward(moved, goal, {}) == reward


def test_reaching_the_goal_does_not_end_the_episode() -> None:
    env = OmniPoseGoalEnv()
    assert set(env.env.terminations) == {"collision", "out_of_map"}


def test_her_replay_buffer_accepts_it() -> None:
    from stable_baselines3 import SAC, HerReplayBuffer

    model = SAC(
        "MultiInputPolicy",
        OmniPoseGoalEnv(max_episode_steps=40),
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        learning_starts=100,
        batch_size=16,
        policy_kwargs={"net_arch": [16, 16]},
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=160)
    assert model.replay_buffer.size() > 0


def test_the_observer_sees_any_env_as_the_goal_env_does() -> None:
    """GoalObserver on another env in the same state (another state definition, the layouts
    changing every episode) gives the goal env's observation bit for bit."""
    from omniexp.env.goal_env import GoalObserver
    from omniexp.env.omni_pose_env import OmniPoseEnv
    from omniexp.env.states import GoalRelativeState

    goal_env = OmniPoseGoalEnv(max_episode_steps=30)
    other = OmniPoseEnv(state=GoalRelativeState(normalize=True), max_episode_steps=30)
    observer = GoalObserver(n_obstacles=2, sensing_range=2.0)
    rng = np.random.default_rng(1)
    layouts = set()
    for episode in range(4):
        obs, _ = goal_env.reset(seed=episode)
        other.reset(options={"task": goal_env.env.task})
        layouts.add(goal_env.env.layout_seed)
        done = False
        while not done:
            seen = observer.observe(other)
            for key in obs:
                np.testing.assert_array_equal(seen[key], obs[key], err_msg=key)
                assert seen[key].dtype == obs[key].dtype == np.float32
            action = rng.uniform(-1, 1, 3).astype(np.float32)
            obs, _, terminated, truncated, _ = goal_env.step(action)
            other.step(action)
            done = terminated or truncated
    assert len(layouts) == 4
