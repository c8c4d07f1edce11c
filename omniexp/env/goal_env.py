"""``OmniPoseGoalEnv``: the pose task as a goal-conditioned env (gymnasium-robotics style).

For hindsight relabelling (SB3's ``HerReplayBuffer``) the goal is separate from the
observation and the reward is a function of (achieved goal, desired goal) that can be
recomputed for any goal:

| key             | entries                                                        | bounds   |
|-----------------|----------------------------------------------------------------|----------|
| ``observation`` | x / W, y / H (in [0, 1]), sin theta, cos theta, and per nearest | [-1, 1]; |
|                 | obstacle (``n_obstacles``) the body-frame vector to its surface | +-range; |
|                 | (<= ``sensing_range`` [m]) and a proximity in [0, 1]            | 0..1     |
| ``achieved_goal`` | the pose: x / W, y / H, sin theta, cos theta                  |          |
| ``desired_goal``  | the target pose, the same way                                  |          |

Reward: ``-1`` per step unless the pose is within ``position_tol`` [m] and
``orientation_tol_deg`` of the goal (``0``) — the sparse reward of the robotics goal envs.
Episodes end on collision or leaving the map (terminated; neither depends on the goal, so a
relabelled transition stays valid) and at ``max_episode_steps`` (truncated); reaching the
pose does not end them. Every episode draws its layout, start and target from the
task distribution (``env.task``, default: all random), with the env's seeded ``np_random``.

    env = gymnasium.make("omniexp/OmniPoseGoal-v0")
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.states import GoalObstaclesState
from omniexp.env.terminations import OnCollision, OnOutOfMap
from omniexp.sim.world import World


class GoalObserver:
    """The goal env's dict observation of any :class:`OmniPoseEnv`'s current state: what an
    agent trained on ``omniexp/OmniPoseGoal-v0`` sees, computed from the pose, target and
    layout of an env with another state definition (``python -m omniexp.evaluate`` drives
    SB3 models this way on the test episodes of a run).

    Args:
        n_obstacles, sensing_range: the obstacle sensing (``goal_obstacles``, raw) [m].
    """

    def __init__(self, n_obstacles: int = 2, sensing_range: float = 2.0) -> None:
        self.sensing = GoalObstaclesState(n_obstacles=n_obstacles, sensing_range=sensing_range)
        self.n_sensed = 3 * self.sensing.n_obstacles
        self._world: World | None = None

    @staticmethod
    def goal(world: World, pose: np.ndarray) -> np.ndarray:
        """A pose (x [m], y [m], theta [rad]) as a goal: x / W, y / H (clipped to [0, 1]),
        sin theta, cos theta; float32 (4,)."""
        x, y, theta = (float(v) for v in pose)
        xy = np.clip([x / world.width, y / world.height], 0.0, 1.0)
        return np.array([*xy, math.sin(theta), math.cos(theta)], dtype=np.float32)

    def observe(self, env: OmniPoseEnv, sensed: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """``observation`` / ``achieved_goal`` / ``desired_goal`` of ``env`` now; ``sensed``:
        the obstacle entries if already computed (the goal env's own state gives them)."""
        if sensed is None:
            if env.world is not self._world:  # a new layout: sense its obstacles
                self.sensing.bind(env.world)
                self._world = env.world
            x, y, theta = env.pose.tolist()
            tx, ty, ttheta = env.target.tolist()
            sensed = self.sensing.observe_floats(x, y, theta, (tx, ty, ttheta))[-self.n_sensed :]
        achieved = self.goal(env.world, env.pose)
        return {
            "observation": np.concatenate([achieved, sensed]).astype(np.float32),
            "achieved_goal": achieved,
            "desired_goal": self.goal(env.world, env.target),
        }


class OmniPoseGoalEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """The pose task with a dict observation and a recomputable sparse reward.

    Args:
        position_tol: [m] and orientation_tol_deg: [deg], what counts as reaching the goal.
        n_obstacles, sensing_range: the obstacle sensing of ``goal_obstacles`` [m].
        **env_kwargs: :class:`OmniPoseEnv` arguments; ``task`` defaults to random start,
            target and layout.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012

    def __init__(
        self,
        position_tol: float = 0.02,
        orientation_tol_deg: float = 1.0,
        n_obstacles: int = 2,
        sensing_range: float = 2.0,
        **env_kwargs: Any,
    ) -> None:
        super().__init__()
        if not position_tol > 0 or not orientation_tol_deg > 0:
            raise ValueError(
                "goal env: position_tol and orientation_tol_deg must be > 0, got "
                f"{position_tol}, {orientation_tol_deg}"
            )
        self.position_tol = float(position_tol)
        self.orientation_tol = math.radians(orientation_tol_deg)
        self.observer = GoalObserver(n_obstacles, sensing_range)
        self._sensing = self.observer.sensing
        env_kwargs.setdefault("task", {"start": "random", "target": "random", "layout": "random"})
        env_kwargs.setdefault(
            "terminations", {"collision": OnCollision(), "out_of_map": OnOutOfMap()}
        )
        env_kwargs.setdefault("rewards", {})
        self.env = OmniPoseEnv(state=self._sensing, **env_kwargs)
        self.render_mode = self.env.render_mode
        self.action_space = self.env.action_space
        self._n_sensed = self.observer.n_sensed
        low = np.array([0.0, 0.0, -1.0, -1.0], dtype=np.float32)
        high = np.ones(4, dtype=np.float32)
        box = self.env.observation_space
        assert isinstance(box, spaces.Box)
        sensed_low, sensed_high = box.low[-self._n_sensed :], box.high[-self._n_sensed :]
        goal = spaces.Box(low, high, dtype=np.float32)
        self.observation_space = spaces.Dict(  # type: ignore[assignment]
            {
                "observation": spaces.Box(
                    np.concatenate([low, sensed_low]),
                    np.concatenate([high, sensed_high]),
                    dtype=np.float32,
                ),
                "achieved_goal": goal,
                "desired_goal": goal,
            }
        )

    def _goal(self, pose: np.ndarray) -> np.ndarray:
        return self.observer.goal(self.env.world, pose)

    def _observe(self, state_obs: np.ndarray) -> dict[str, np.ndarray]:
        return self.observer.observe(self.env, state_obs[-self._n_sensed :])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        obs, info = self.env.reset(seed=seed, options=options)
        return self._observe(obs), info

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.env.step(action)
        out = self._observe(obs)
        reward = float(self.compute_reward(out["achieved_goal"], out["desired_goal"], info))
        return out, reward, terminated, truncated, info

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any
    ) -> np.ndarray:
        """0 where the pose is within tolerance of the goal, else -1; goals (..., 4), batched
        over leading axes (``info`` is not used)."""
        a = np.asarray(achieved_goal, dtype=np.float64)
        d = np.asarray(desired_goal, dtype=np.float64)
        w, h = self.env.world.width, self.env.world.height
        distance = np.hypot((a[..., 0] - d[..., 0]) * w, (a[..., 1] - d[..., 1]) * h)
        angle = np.abs(
            np.arctan2(
                a[..., 2] * d[..., 3] - a[..., 3] * d[..., 2],
                a[..., 3] * d[..., 3] + a[..., 2] * d[..., 2],
            )
        )
        reached = (distance <= self.position_tol) & (angle <= self.orientation_tol)
        return np.where(reached, 0.0, -1.0).astype(np.float32)

    def render(self) -> np.ndarray | None:
        return self.env.render()
