"""``OmniPoseEnv``: drive a 3-wheeled omnidirectional robot to a target pose (x, y, theta)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from omniexp.env.actions import ActionDefinition, WheelSpeeds
from omniexp.env.rewards import (
    CollisionPenalty,
    DistancePenalty,
    OrientationChangePenalty,
    OrientationPenalty,
    OutOfMapPenalty,
    RewardTerm,
    TargetRegionBonus,
)
from omniexp.env.states import PoseState, StateDefinition
from omniexp.env.terminations import (
    DistanceIncrease,
    OnCollision,
    OnOutOfMap,
    TerminationRule,
)
from omniexp.env.transition import Transition
from omniexp.sim.kinematics import DEFAULT_DT, Kinematics
from omniexp.sim.world import DEFAULT_CLEARANCE, World, sample_obstacles

PAPER_START = (2.0, 2.0, 0.0)  # (x [m], y [m], theta [deg]), paper section 4.1
PAPER_TARGET = (8.0, 7.2, 90.0)


def paper_rewards(d0: float = 0.5) -> dict[str, RewardTerm]:
    """R1..R6 with Table 4's values."""
    return {
        "collision": CollisionPenalty(-1000.0),
        "out_of_map": OutOfMapPenalty(-1000.0),
        "target_region": TargetRegionBonus(k3=10.0, d0=d0, cap=1000.0),
        "orientation": OrientationPenalty(k4=5.0),
        "orientation_change": OrientationChangePenalty(k5=20.0),
        "distance": DistancePenalty(k6=3.0),
    }


def paper_terminations() -> dict[str, TerminationRule]:
    """The proposed method's rules: collision, out of map, distance increase inside d0."""
    return {
        "collision": OnCollision(),
        "out_of_map": OnOutOfMap(),
        "distance_increase": DistanceIncrease(),
    }


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


class OmniPoseEnv(gym.Env[np.ndarray, np.ndarray]):
    """Pose control of a 3-wheeled omnidirectional robot (Kim et al., paper section 3).

    The robot starts at ``start`` and must reach ``target`` = (x, y, theta) on a
    ``width`` x ``height`` map with circular obstacles, without touching them or a wall.

    ## Observation space

    Set by the state definition (``state`` config group), float32:

    | state           | vector                                              |
    |-----------------|-----------------------------------------------------|
    | ``xy``          | (x, y) [m] — the previous method [16]               |
    | ``pose``        | (x, y [m], wrap(theta) [rad]) — the paper, Eq. 5    |
    | ``pose_sincos`` | (x, y, sin theta, cos theta)                        |
    | ``goal_relative`` | (target offset in robot frame [m] ×2, wrap(theta_t − theta), x, y) |

    Positions are clipped to the map grown by 1 m; with ``normalize`` every entry is in [-1, 1].

    ## Action space

    | action          | vector                                          | effect               |
    |-----------------|-------------------------------------------------|----------------------|
    | ``wheel_speeds``| a in [−1, 1]³: wheel speeds 5π·a rad/s          | Eq. 1 then Eq. 7     |
    | ``heading``     | a in [−1, 1]: heading φ = π·a rad               | Eq. 4, fixed step d  |

    Both are normalised (gymnasium's and SB3's checkers ask for [−1, 1]); a tanh actor then
    computes the paper's 5π·tanh wheel speeds exactly.

    ## Reward

    The sum of the configured terms (Eq. 8–9, Table 4), times ``reward_scale``:

    | term                | value                                   |
    |---------------------|-----------------------------------------|
    | collision (R1)      | −1000 on the colliding step             |
    | out_of_map (R2)     | −1000 on the step that leaves the map   |
    | target_region (R3)  | min(k3/d, 1000) while d ≤ d0            |
    | orientation (R4)    | −k4·|wrap(θt − θ)|                      |
    | orientation_change (R5) | −k5·|wrap(θi − θi−1)|               |
    | distance (R6)       | −k6·d                                   |

    ## Episode end

    | reason                                               | kind       |
    |------------------------------------------------------|------------|
    | collision, out of map                                | terminated |
    | ``target_region``: d ≤ d0                            | terminated |
    | ``distance_increase``: d grows after entering d0     | terminated |
    | ``max_episode_steps`` reached                        | truncated  |

    ## Info

    ``reward_terms`` (per-term rewards, unscaled), ``distance`` [m], ``orientation_error_deg``
    (wrapped), ``collision``, ``out_of_map``, ``in_region``, ``region_entered``,
    ``wheel_speeds`` [rad/s], ``pose``, ``termination`` (names of the rules that fired).

    ## Arguments

    Geometry and physics: ``kinematics`` (a :class:`Kinematics`), ``dt`` [s], map
    ``width``/``height`` [m], ``start``/``target`` as (x [m], y [m], theta [deg]), ``d0`` [m],
    obstacles either ``obstacles`` (explicit (K, 3) list of x, y, radius) or sampled from
    ``obstacle_count``, ``obstacle_diameter_range``, ``layout_seed``, ``clearance``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012

    def __init__(
        self,
        *,
        kinematics: Kinematics | None = None,
        state: StateDefinition | None = None,
        action: ActionDefinition | None = None,
        rewards: Mapping[str, RewardTerm] | None = None,
        terminations: Mapping[str, TerminationRule] | None = None,
        reward_scale: float = 1.0,
        dt: float = DEFAULT_DT,
        width: float = 10.0,
        height: float = 10.0,
        start: Sequence[float] = PAPER_START,
        target: Sequence[float] = PAPER_TARGET,
        d0: float = 0.5,
        max_episode_steps: int = 500,
        obstacles: Sequence[Sequence[float]] | None = None,
        obstacle_count: int = 4,
        obstacle_diameter_range: Sequence[float] = (1.5, 2.5),
        layout_seed: int = 0,
        clearance: float = DEFAULT_CLEARANCE,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        if not dt > 0:
            raise ValueError(f"env.dt: must be > 0, got {dt}")
        if not d0 > 0:
            raise ValueError(f"env.d0: must be > 0, got {d0}")
        if not max_episode_steps >= 1:
            raise ValueError(f"env.max_episode_steps: must be >= 1, got {max_episode_steps}")
        if not reward_scale > 0:
            raise ValueError(f"reward.scale: must be > 0, got {reward_scale}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: must be None or 'rgb_array', got {render_mode!r}")
        self.kinematics = kinematics or Kinematics()
        self.dt = float(dt)
        self.d0 = float(d0)
        self.max_episode_steps = int(max_episode_steps)
        self.reward_scale = float(reward_scale)
        self.render_mode = render_mode
        self.start = self._pose_from_config("start", start, width, height)
        self.target = self._pose_from_config("target", target, width, height)

        robot_radius = self.kinematics.body_radius
        if obstacles is None:
            layout = sample_obstacles(
                count=int(obstacle_count),
                diameter_range=(
                    float(obstacle_diameter_range[0]),
                    float(obstacle_diameter_range[1]),
                ),
                width=width,
                height=height,
                keep_free=[(self.start[0], self.start[1]), (self.target[0], self.target[1])],
                free_radius=robot_radius + max(float(clearance), 0.0),
                layout_seed=int(layout_seed),
            )
        else:
            layout = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        self.world = World(width=width, height=height, obstacles=layout, robot_radius=robot_radius)
        for key, pose in (("start", self.start), ("target", self.target)):
            if self.world.obstacle_clearance(pose[None, :2])[0] <= 0:
                raise ValueError(f"env.{key}: {pose[:2].tolist()} lies inside an obstacle")

        self.state_def = state or PoseState()
        self.action_def = action or WheelSpeeds()
        self.rewards = dict(rewards) if rewards is not None else paper_rewards(self.d0)
        self.terminations = dict(terminations) if terminations is not None else paper_terminations()
        self.observation_space = self.state_def.bind(self.world)
        self.action_space = self.action_def.space(self.kinematics)

        self._pose = self.start.copy()
        self._steps = 0
        self._region_entered = False
        self._path: list[np.ndarray] = []

    @staticmethod
    def _pose_from_config(
        key: str, value: Sequence[float], width: float, height: float
    ) -> np.ndarray:
        if len(value) != 3:
            raise ValueError(f"env.{key}: need (x, y, theta_deg), got {list(value)}")
        x, y, theta_deg = (float(v) for v in value)
        if not (0 < x < width and 0 < y < height):
            raise ValueError(f"env.{key}: ({x}, {y}) lies outside the {width}x{height} map")
        return np.array([x, y, math.radians(theta_deg)])

    # -- gymnasium API -----------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Put the robot at the start pose. ``options`` may set ``start`` / ``target`` poses
        as (x [m], y [m], theta [deg]) for this and later episodes."""
        super().reset(seed=seed)
        if options:
            for key in ("start", "target"):
                if key in options:
                    pose = self._pose_from_config(
                        key, options[key], self.world.width, self.world.height
                    )
                    setattr(self, key, pose)
        self._pose = self.start.copy()
        self._steps = 0
        distance = self._distance(self._pose)
        self._region_entered = distance <= self.d0
        self._path = [self._pose.copy()]
        info = {
            "distance": distance,
            "orientation_error_deg": math.degrees(_wrap(self.target[2] - self._pose[2])),
            "pose": self._pose.copy(),
        }
        return self.state_def.observe(self._pose, self.target), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        prev_pose = self._pose
        new_pose, wheels = self.action_def.apply(prev_pose, action, self.kinematics, self.dt)
        self._steps += 1
        collided = bool(self.world.swept_collision(prev_pose[None, :2], new_pose[None, :2])[0])
        out_of_map = bool(self.world.out_of_map(new_pose[None, :2])[0])
        prev_distance = self._distance(prev_pose)
        distance = self._distance(new_pose)
        in_region = distance <= self.d0
        t = Transition(
            prev_pose=prev_pose,
            pose=new_pose,
            target=self.target,
            prev_distance=prev_distance,
            distance=distance,
            orientation_error=_wrap(self.target[2] - new_pose[2]),
            orientation_change=_wrap(new_pose[2] - prev_pose[2]),
            collided=collided,
            out_of_map=out_of_map,
            in_region=in_region,
            region_entered_before=self._region_entered,
            wheel_speeds=wheels,
            step=self._steps,
        )
        terms = {name: term(t) for name, term in self.rewards.items()}
        reward = self.reward_scale * sum(terms.values())
        fired = [name for name, rule in self.terminations.items() if rule(t)]
        terminated = bool(fired)
        truncated = not terminated and self._steps >= self.max_episode_steps
        self._region_entered = self._region_entered or in_region
        self._pose = new_pose
        self._path.append(new_pose.copy())
        info = {
            "reward_terms": terms,
            "distance": distance,
            "orientation_error_deg": math.degrees(t.orientation_error),
            "collision": collided,
            "out_of_map": out_of_map,
            "in_region": in_region,
            "region_entered": self._region_entered,
            "wheel_speeds": wheels,
            "pose": new_pose.copy(),
            "termination": fired,
        }
        return (
            self.state_def.observe(new_pose, self.target),
            float(reward),
            terminated,
            truncated,
            info,
        )

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """An RGB array (H, W, 3) of the map, obstacles, target and the path so far."""
        if self.render_mode != "rgb_array":
            return None
        from omniexp.env.render import render_rgb

        return render_rgb(self.world, self.start, self.target, self.d0, np.array(self._path))

    # -- checkpointing -----------------------------------------------------------------

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue the current episode exactly (for checkpoints)."""
        return {
            "pose": self._pose.copy(),
            "steps": self._steps,
            "region_entered": self._region_entered,
            "path": np.array(self._path),
            "start": self.start.copy(),
            "target": self.target.copy(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`get_state`."""
        self._pose = np.asarray(state["pose"], dtype=float).copy()
        self._steps = int(state["steps"])
        self._region_entered = bool(state["region_entered"])
        self._path = [p.copy() for p in np.asarray(state["path"], dtype=float)]
        self.start = np.asarray(state["start"], dtype=float).copy()
        self.target = np.asarray(state["target"], dtype=float).copy()

    def observe(self) -> np.ndarray:
        """The observation of the current pose."""
        return self.state_def.observe(self._pose, self.target)

    # -- helpers -----------------------------------------------------------------------

    def _distance(self, pose: np.ndarray) -> float:
        return math.hypot(pose[0] - self.target[0], pose[1] - self.target[1])

    @property
    def pose(self) -> np.ndarray:
        """Current pose (x [m], y [m], theta [rad], unwrapped), a copy."""
        return self._pose.copy()

    @property
    def path(self) -> np.ndarray:
        """Poses visited in this episode, shape (T + 1, 3)."""
        return np.array(self._path)
