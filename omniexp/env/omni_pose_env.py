"""``OmniPoseEnv``: drive a 3-wheeled omnidirectional robot to a target pose (x, y, theta)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np

from omniexp.env.actions import ActionDefinition, Pose, WheelSpeeds
from omniexp.env.rewards import (
    CollisionPenalty,
    DistancePenalty,
    OrientationChangePenalty,
    OrientationPenalty,
    OutOfMapPenalty,
    RewardTerm,
    SafetyInterventionPenalty,
    TargetRegionBonus,
)
from omniexp.env.safety import SafetyFilter
from omniexp.env.states import PoseState, StateDefinition
from omniexp.env.tasks import Task, TaskDistribution, random_free_pose
from omniexp.env.terminations import (
    DistanceIncrease,
    OnCollision,
    OnOutOfMap,
    TerminationRule,
)
from omniexp.env.transition import Transition
from omniexp.sim.angles import wrap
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


class OmniPoseEnv(gym.Env[np.ndarray, np.ndarray]):
    """Pose control of a 3-wheeled omnidirectional robot (Kim et al., paper section 3).

    The robot, a disc of radius L (the kinematics' body radius), starts at ``start`` and must
    reach ``target`` = (x, y, theta) on a ``width`` x ``height`` map with circular obstacles,
    without touching them or a wall. The map spans [0, width] x [0, height] metres.

    ## Observation space

    Set by the state definition (``state`` config group), a float32 ``Box``. Angles are wrapped
    to [-pi, pi]; positions are clipped to the map grown by 1 m. With ``normalize=true`` every
    entry is mapped affinely from these bounds to [-1, 1]. The paper's states leave obstacles out
    (Eq. 5); ``goal_obstacles`` senses the nearest ones.

    | state             | entries                                       | bounds (raw)          |
    |-------------------|-----------------------------------------------|-----------------------|
    | ``xy``            | x, y [m]; the previous method [16], Eq. 3     | [-1, W+1] x [-1, H+1] |
    | ``pose``          | x, y [m], wrap(theta) [rad]; the paper, Eq. 5 | x, y as xy; +-pi      |
    | ``pose_sincos``   | x, y [m], sin theta, cos theta                | x, y as xy; +-1       |
    | ``goal_relative`` | dx_b, dy_b [m] (target offset in the robot    | +-(diagonal + 1);     |
    |                   | frame), wrap(theta_t - theta) [rad], x, y [m] | +-pi; x, y as xy      |
    |                   | (+ optional fine tanh(offset / scale) terms)  | +-1                   |
    | ``goal_obstacles``| goal_relative, then per nearest obstacle      | as goal_relative;     |
    |                   | (``n_obstacles``): the body-frame vector to   | +-sensing_range; 0..1 |
    |                   | its surface (<= range) [m], a proximity       |                       |
    |                   | (+ with ``sense_walls`` the same for the      |                       |
    |                   | nearest map edge; + with ``path_direction``   | +-1; 0..1             |
    |                   | the body-frame direction of the shortest path |                       |
    |                   | to the target and tanh(detour / 1 m); + with  |                       |
    |                   | ``sense_ahead`` the disc's clearance along    | -1..1                 |
    |                   | the line to the target, over the range)       |                       |

    ## Action space

    Set by the action definition (``action`` config group), a float32 ``Box`` in [-1, 1]^n
    (gymnasium's and SB3's checkers ask for a normalised box). Entries outside the box are
    clipped to it; a NaN entry or a wrong size raises ValueError.

    | action           | a         | effect during one step of ``dt``                          |
    |------------------|-----------|-----------------------------------------------------------|
    | ``wheel_speeds`` | [-1, 1]^3 | wheel speeds w_i = wheel_limit * a_i (5 pi rad/s default), |
    |                  |           | body velocity by Eq. 1, pose by Eq. 7                     |
    | ``heading``      | [-1, 1]   | heading phi = pi * a [rad]; x, y move a fixed step d      |
    |                  |           | along phi (Eq. 4); theta is kept                          |

    A tanh actor thus computes the paper's 5 pi tanh wheel speeds exactly (Table 1).

    ## Reward

    The sum of the configured terms (Eq. 8-9, Table 4), times ``reward_scale``. d is the
    distance [m] from the robot centre to the target after the step, theta_i its orientation:

    | term (``reward.terms`` key) | value per step (Table 4 defaults)                        |
    |-----------------------------|----------------------------------------------------------|
    | ``collision`` (R1)          | r1 = -1000 if the step touched an obstacle, else 0       |
    | ``out_of_map`` (R2)         | r2 = -1000 if the robot's disc crossed a wall, else 0    |
    | ``target_region`` (R3)      | min(k3 / d, cap) while d <= d0, else 0; k3 = 10, cap 1000 |
    | ``orientation`` (R4)        | -k4 * abs(wrap(theta_t - theta_i)), k4 = 5               |
    | ``orientation_change`` (R5) | -k5 * abs(wrap(theta_i - theta_(i-1))), k5 = 20          |
    | ``distance`` (R6)           | -k6 * d, k6 = 3                                          |
    | (``ProgressReward``)        | k * (d_prev - gamma * d); not in the paper or a preset   |

    The default (no ``rewards`` given) is R1-R6 with Table 4's values. ``reward=shaped`` (not
    the paper; omniexp/env/shaping.py) keeps ``collision``, ``out_of_map`` (r1 = r2 = -100),
    ``orientation``, ``orientation_change`` and ``distance`` with small coefficients, drops
    ``target_region`` and adds ``progress`` (``PoseProgress``: k_d (d_prev - d) + k_theta
    (abs(e_prev) - abs(e)), e the orientation error), ``log_progress`` (``LogPoseProgress``:
    the same in log(error + eps)) and ``pose_reached`` (``PoseReachedBonus``: ``bonus`` on a
    step ending within ``position_tol`` [m] and ``orientation_tol_deg``).

    ## Starting state

    ``reset`` starts the episode's task (omniexp/env/tasks.py): by default the configured one,
    the robot at ``start`` (default (2, 2, 0 deg), section 4.1) on the configured layout;
    with ``task`` (``env.task``: start / target / layout each ``fixed`` or ``random``) a task
    drawn from the env's seeded ``np_random`` — a random free start, a random free target at
    least ``min_target_distance`` away, a new layout from the training range of layout seeds.
    ``options`` may set new configured ``start`` / ``target`` poses as (x [m], y [m],
    theta [deg]), or give ``task``, a :class:`~omniexp.env.tasks.Task` for this episode only.

    ## Episode end

    | rule (``termination.rules`` key) | fires when                               | kind       |
    |----------------------------------|------------------------------------------|------------|
    | ``collision``                    | the step's swept disc touched an obstacle | terminated |
    | ``out_of_map``                   | the disc crosses a wall after the step   | terminated |
    | ``target_region``                | d <= d0 (the previous method)            | terminated |
    | ``distance_increase``            | d grows, d <= d0 having been reached     | terminated |
    |                                  | earlier in the episode (the paper)       |            |
    | ``pose_reached``                 | d and abs(orientation error) within      | terminated |
    |                                  | tolerances (``termination=pose_reached``, |            |
    |                                  | not the paper)                           |            |
    | ``env.max_episode_steps``        | the step count reaches it, no rule fired | truncated  |

    The default (no ``terminations`` given) is collision, out_of_map, distance_increase.
    Collision is checked on the straight segment the centre travels in a step, so no step
    passes through an obstacle unseen; the map is convex, so the walls are checked at the
    end point.

    ## Info

    | key                     | meaning                                                   |
    |-------------------------|-----------------------------------------------------------|
    | ``reward_terms``        | dict term name -> its reward this step (before scaling)   |
    | ``distance``            | d [m]                                                     |
    | ``orientation_error_deg`` | wrap(theta_t - theta) [deg], in [-180, 180]             |
    | ``collision``, ``out_of_map`` | the flags of this step                              |
    | ``in_region``           | d <= d0 after this step                                   |
    | ``region_entered``      | d <= d0 at some point of the episode so far               |
    | ``wheel_speeds``        | the applied wheel speeds [rad/s], shape (3,)              |
    | ``pose``                | (x, y, theta) after the step, theta unwrapped (read-only) |
    | ``termination``         | list of the names of the rules that fired                 |
    | ``safety_intervention`` | how far the safety filter moved the action (0: unchanged  |
    |                         | or no filter; :meth:`SafetyFilter.change`)                |

    ``reset`` returns ``distance``, ``orientation_error_deg`` and ``pose``.

    ## Arguments

    ``kinematics`` (a :class:`Kinematics`, default paper variant, R = 0.04 m, L = 0.125 m),
    ``state`` / ``action`` (definitions, default ``pose`` / ``wheel_speeds``), ``rewards`` /
    ``terminations`` (dicts name -> term / rule), ``reward_scale`` (> 0), ``dt`` [s] (> 0),
    map ``width`` / ``height`` [m], ``start`` / ``target`` as (x [m], y [m], theta [deg])
    with the robot's disc inside the map and its centre outside every obstacle, ``d0`` [m]
    (> 0), ``max_episode_steps`` (>= 1), obstacles either ``obstacles`` (explicit list of
    (x, y, radius) [m]) or sampled from ``obstacle_count``, ``obstacle_diameter_range`` [m],
    ``layout_seed`` and ``clearance`` [m] (>= 0, free space kept around start and target
    beyond L); ``random_start_prob`` (in [0, 1]: the chance that an episode starts from a
    uniformly drawn collision-free pose with a uniform orientation instead of ``start`` —
    exploring starts, 0 in the paper presets; drawn from the env's seeded ``np_random``);
    ``task`` (a :class:`~omniexp.env.tasks.TaskDistribution` or the ``env.task`` mapping);
    ``safety_filter`` (None or a :class:`~omniexp.env.safety.SafetyFilter`: every action
    passes it before it moves the robot, ``env.safety_filter``; wheel speeds only);
    ``render_mode`` (None or ``"rgb_array"``). Bad values raise ValueError naming the
    config key.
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
        random_start_prob: float = 0.0,
        task: TaskDistribution | Mapping[str, Any] | None = None,
        safety_filter: SafetyFilter | None = None,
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
        for key, value in (("width", width), ("height", height)):
            if not value > 0:
                raise ValueError(f"env.{key}: must be > 0, got {value}")
        if not clearance >= 0:
            raise ValueError(f"env.obstacles.clearance: must be >= 0, got {clearance}")
        if len(obstacle_diameter_range) != 2:
            raise ValueError(
                "env.obstacles.diameter_range: need [low, high], got "
                f"{list(obstacle_diameter_range)}"
            )
        self.kinematics = kinematics or Kinematics()
        self.dt = float(dt)
        self.d0 = float(d0)
        self.max_episode_steps = int(max_episode_steps)
        self.reward_scale = float(reward_scale)
        self.render_mode = render_mode
        if not 0.0 <= random_start_prob <= 1.0:
            raise ValueError(f"env.random_start_prob: must be in [0, 1], got {random_start_prob}")
        self.random_start_prob = float(random_start_prob)
        robot_radius = self.kinematics.body_radius
        self.start = self._pose_from_config("start", start, width, height, robot_radius)
        self.target = self._pose_from_config("target", target, width, height, robot_radius)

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
                free_radius=robot_radius + float(clearance),
                layout_seed=int(layout_seed),
            )
        else:
            layout = np.asarray(obstacles, dtype=float)
            if layout.size and (layout.ndim != 2 or layout.shape[1] != 3):
                raise ValueError(
                    f"env.obstacles.explicit: need a list of [x, y, radius], got {layout.tolist()}"
                )
            layout = layout.reshape(-1, 3)
        self.world = World(width=width, height=height, obstacles=layout, robot_radius=robot_radius)
        self._check_free("start", self.start)
        self._check_free("target", self.target)

        self.layout_seed = int(layout_seed)
        self._configured = Task(
            start=self.start.copy(),
            target=self.target.copy(),
            obstacles=self.world.obstacles,
            layout_seed=self.layout_seed,
        )
        if isinstance(task, TaskDistribution):
            self.task_distribution = task
        else:
            self.task_distribution = TaskDistribution(
                **dict(task or {}),
                width=float(width),
                height=float(height),
                robot_radius=robot_radius,
                obstacle_count=int(obstacle_count),
                diameter_range=(
                    float(obstacle_diameter_range[0]),
                    float(obstacle_diameter_range[1]),
                ),
            )

        self.state_def = state or PoseState()
        self.action_def = action or WheelSpeeds()
        if safety_filter is not None:
            SafetyFilter.check(self.action_def)
        self.safety_filter = safety_filter
        self.rewards = dict(rewards) if rewards is not None else paper_rewards(self.d0)
        for name, term in self.rewards.items():
            if isinstance(term, SafetyInterventionPenalty) and safety_filter is None:
                raise ValueError(
                    f"reward.terms.{name}: charges for the safety filter's changes; "
                    "set env.safety_filter.enabled=true"
                )
        self.terminations = dict(terminations) if terminations is not None else paper_terminations()
        self.observation_space = self.state_def.bind(self.world)
        self.action_space = self.action_def.space(self.kinematics)

        self._train_tasks = 0  # training tasks drawn so far (the curricula)
        self._pose: Pose = (float(self.start[0]), float(self.start[1]), float(self.start[2]))
        self._pose_array = np.array(self._pose)
        self._steps = 0
        self._region_entered = False
        self._path: list[Pose] = [self._pose]

    @staticmethod
    def _pose_from_config(
        key: str, value: Sequence[float], width: float, height: float, margin: float
    ) -> np.ndarray:
        """(x [m], y [m], theta [deg]) -> array (x, y, theta [rad]); the robot's disc of
        radius ``margin`` must fit inside the map."""
        if len(value) != 3:
            raise ValueError(f"env.{key}: need (x, y, theta_deg), got {list(value)}")
        x, y, theta_deg = (float(v) for v in value)
        if not math.isfinite(theta_deg):
            raise ValueError(f"env.{key}: theta must be finite, got {theta_deg}")
        if not (margin <= x <= width - margin and margin <= y <= height - margin):
            raise ValueError(
                f"env.{key}: ({x}, {y}) must lie in [{margin}, {width - margin}] x "
                f"[{margin}, {height - margin}] (the {width}x{height} map less the robot radius)"
            )
        return np.array([x, y, math.radians(theta_deg)])

    @property
    def target(self) -> np.ndarray:
        """Target pose (x [m], y [m], theta [rad]), shape (3,)."""
        return self._target

    @target.setter
    def target(self, value: np.ndarray) -> None:
        self._target = np.array(value, dtype=float).reshape(3)
        tx, ty, ttheta = self._target.tolist()
        self._target_floats: Pose = (tx, ty, ttheta)

    def _set_pose(self, pose: Pose) -> None:
        self._pose = pose
        self._pose_array = np.array(pose)
        self._pose_array.flags.writeable = False

    # -- gymnasium API -----------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: the configured task, or one drawn from the task distribution
        (``env.task``) with the env's ``np_random``. ``options`` may set ``start`` /
        ``target`` poses as (x [m], y [m], theta [deg]) of the configured task (this and later
        episodes), or give ``task``, a :class:`~omniexp.env.tasks.Task` for this episode only
        (evaluation episodes); neither draws from ``np_random``."""
        super().reset(seed=seed)
        options = options or {}
        for key in ("start", "target"):
            if key in options:
                pose = self._pose_from_config(
                    key,
                    options[key],
                    self.world.width,
                    self.world.height,
                    self.world.robot_radius,
                )
                self._apply_task(self._configured)
                self._check_free(key, pose)
                self._configured = (
                    replace(self._configured, start=pose)
                    if key == "start"
                    else replace(self._configured, target=pose)
                )
        task = options.get("task")
        exploring = False
        if task is None and self.task_distribution.randomizes:
            exploring = bool(
                self.random_start_prob > 0 and self.np_random.random() < self.random_start_prob
            )
            task = self.task_distribution.sample(
                self.np_random,
                self._configured,
                "train",
                random_start=exploring,
                obstacle_count=self.task_distribution.curriculum_count(self._train_tasks),
                max_distance=self.task_distribution.curriculum_max_distance(self._train_tasks),
                tight=self.task_distribution.draw_tight(self.np_random),
            )
            self._train_tasks += 1
        self._apply_task(task if task is not None else self._configured)
        x, y, theta = (float(v) for v in self.start)
        if (
            task is None
            and self.random_start_prob > 0
            and self.np_random.random() < self.random_start_prob
        ):
            x, y, theta = self._random_pose()
        self._set_pose((x, y, theta))
        self._steps = 0
        tx, ty, ttheta = self._target_floats
        distance = math.hypot(x - tx, y - ty)
        self._region_entered = distance <= self.d0
        self._path = [self._pose]
        info = {
            "distance": distance,
            "orientation_error_deg": math.degrees(wrap(ttheta - theta)),
            "pose": np.array(self._pose),
            "layout_seed": self.layout_seed,
        }
        return self.state_def.observe_floats(x, y, theta, self._target_floats), info

    def _apply_task(self, task: Task) -> None:
        """Make ``task``'s layout, start and target the current episode's."""
        if task.obstacles is not self.world.obstacles:
            self.world = self.task_distribution.world(task.obstacles)
            self.state_def.bind(self.world)  # obstacle sensing; the bounds stay the same
        self.layout_seed = int(task.layout_seed)
        self.start = np.array(task.start, dtype=float)
        self.target = task.target

    @property
    def task(self) -> Task:
        """The current episode's task."""
        return Task(self.start.copy(), self.target.copy(), self.world.obstacles, self.layout_seed)

    @property
    def configured_task(self) -> Task:
        """The configured task (``env.start``, ``env.target``, ``env.obstacles``)."""
        return self._configured

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        prev = self._pose
        prev_array = self._pose_array
        intervention = 0.0
        if self.safety_filter is not None:
            chosen = action
            action = self.safety_filter(
                prev, action, self.world, self.kinematics, self.action_def, self.dt
            )
            intervention = self.safety_filter.change(self.action_def, chosen, action)
        pose, wheel_tuple = self.action_def.apply(prev, action, self.kinematics, self.dt)
        x, y, theta = pose
        tx, ty, ttheta = self._target_floats
        self._steps += 1
        collided = self.world.collides_one(prev[0], prev[1], x, y)
        out_of_map = self.world.out_of_map_one(x, y)
        distance = math.hypot(x - tx, y - ty)
        in_region = distance <= self.d0
        self._set_pose(pose)
        wheels = np.array(wheel_tuple)
        orientation_error = wrap(ttheta - theta)
        t = Transition(
            prev_pose=prev_array,
            pose=self._pose_array,
            target=self._target,
            prev_distance=math.hypot(prev[0] - tx, prev[1] - ty),
            distance=distance,
            orientation_error=orientation_error,
            orientation_change=wrap(theta - prev[2]),
            collided=collided,
            out_of_map=out_of_map,
            in_region=in_region,
            region_entered_before=self._region_entered,
            wheel_speeds=wheels,
            step=self._steps,
            world=self.world,
            intervention=intervention,
        )
        terms = {name: term(t) for name, term in self.rewards.items()}
        reward = self.reward_scale * sum(terms.values())
        fired = [name for name, rule in self.terminations.items() if rule(t)]
        terminated = bool(fired)
        truncated = not terminated and self._steps >= self.max_episode_steps
        self._region_entered = self._region_entered or in_region
        self._path.append(pose)
        info = {
            "reward_terms": terms,
            "distance": distance,
            "orientation_error_deg": math.degrees(orientation_error),
            "collision": collided,
            "out_of_map": out_of_map,
            "in_region": in_region,
            "region_entered": self._region_entered,
            "wheel_speeds": wheels,
            "pose": self._pose_array,
            "termination": fired,
            "safety_intervention": intervention,
        }
        obs = self.state_def.observe_floats(x, y, theta, self._target_floats)
        return obs, float(reward), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """An RGB array (H, W, 3) uint8 of the map, obstacles, target and the path so far."""
        if self.render_mode != "rgb_array":
            return None
        from omniexp.env.render import render_rgb

        return render_rgb(self.world, self.start, self.target, self.d0, self.path)

    # -- checkpointing -----------------------------------------------------------------

    def _random_pose(
        self, margin: float = 0.2, max_tries: int = 1000
    ) -> tuple[float, float, float]:
        """A uniform pose whose disc keeps ``margin`` [m] from walls and obstacles."""
        pose = random_free_pose(self.world, self.np_random, margin, max_tries)
        return pose if pose is not None else tuple(float(v) for v in self.start)  # type: ignore[return-value]

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue the current episode exactly (for checkpoints)."""
        return {
            "np_random": self.np_random.bit_generator.state,
            "pose": np.array(self._pose),
            "steps": self._steps,
            "region_entered": self._region_entered,
            "path": self.path,
            "start": self.start.copy(),
            "target": self.target.copy(),
            "obstacles": self.world.obstacles.copy(),
            "layout_seed": self.layout_seed,
            "configured_start": self._configured.start.copy(),
            "configured_target": self._configured.target.copy(),
            "train_tasks": self._train_tasks,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`get_state`."""
        x, y, theta = np.asarray(state["pose"], dtype=float).reshape(3).tolist()
        self._set_pose((x, y, theta))
        self._steps = int(state["steps"])
        self._region_entered = bool(state["region_entered"])
        path = np.asarray(state["path"], dtype=float).reshape(-1, 3)
        self._path = [(px, py, pt) for px, py, pt in path.tolist()]
        self._train_tasks = int(state.get("train_tasks", 0))
        if "obstacles" in state:
            self._configured = replace(
                self._configured,
                start=np.asarray(state["configured_start"], dtype=float).copy(),
                target=np.asarray(state["configured_target"], dtype=float).copy(),
            )
            obstacles = np.asarray(state["obstacles"], dtype=float).reshape(-1, 3)
            if np.array_equal(obstacles, self._configured.obstacles):
                obstacles = self._configured.obstacles
            self._apply_task(
                Task(
                    start=np.asarray(state["start"], dtype=float),
                    target=np.asarray(state["target"], dtype=float),
                    obstacles=obstacles,
                    layout_seed=int(state["layout_seed"]),
                )
            )
        else:  # a checkpoint written before task distributions: the configured layout
            self.start = np.asarray(state["start"], dtype=float).copy()
            self.target = np.asarray(state["target"], dtype=float)
        if "np_random" in state:
            self.np_random.bit_generator.state = state["np_random"]

    def observe(self) -> np.ndarray:
        """The observation of the current pose."""
        x, y, theta = self._pose
        return self.state_def.observe_floats(x, y, theta, self._target_floats)

    # -- helpers -----------------------------------------------------------------------

    def _check_free(self, key: str, pose: np.ndarray) -> None:
        if self.world.obstacle_clearance(pose[None, :2])[0] <= 0:
            raise ValueError(f"env.{key}: {pose[:2].tolist()} lies inside an obstacle")

    @property
    def pose(self) -> np.ndarray:
        """Current pose (x [m], y [m], theta [rad], unwrapped), a copy."""
        return np.array(self._pose)

    @property
    def path(self) -> np.ndarray:
        """Poses visited in this episode, shape (T + 1, 3)."""
        return np.array(self._path, dtype=float).reshape(-1, 3)
