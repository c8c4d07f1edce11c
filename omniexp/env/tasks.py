"""Task distributions: which layout, start pose and target pose an episode has.

An episode's task is (layout, start, target). Each part is ``fixed`` (the configured one: the
paper's start, target and ``layout_seed``) or ``random``:

| part     | ``random`` draws                                                            |
|----------|-----------------------------------------------------------------------------|
| start    | a uniform pose whose disc keeps ``pose_margin`` [m] from walls and obstacles |
| target   | the same, and at least ``min_target_distance`` [m] from the start (under the |
|          | distance curriculum, in training, at most its bound)                        |
| layout   | a new layout seed from the split's range; obstacles as in the paper         |
|          | (count, diameters, no overlap) with no free space reserved: start and       |
|          | target are then drawn free on it                                            |

Layout seeds are split into three ranges that never overlap (:data:`LAYOUT_SEEDS`): training
episodes draw from ``train``, validation episodes from ``validation``, test episodes from
``test``, so a test layout is never a training layout — held out by construction.

Evaluation sets (:func:`episode_set`) are lists of tasks drawn from their own seed stream
(``SeedSequence([seed, tag])``, tags 1 = validation, 2 = test), which never coincides with the
training env's stream (``SeedSequence(seed)``). On a task whose start is ``fixed`` (the
paper's), evaluation episodes start from random free poses: the fixed start is the one
episode the paper reports, run separately.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from omniexp.sim.world import World, sample_obstacles

Part = Literal["fixed", "random"]
PARTS: tuple[str, ...] = ("fixed", "random")
Split = Literal["train", "validation", "test"]
#: Half-open layout-seed ranges per split (disjoint).
LAYOUT_SEEDS: dict[str, tuple[int, int]] = {
    "train": (0, 1 << 30),
    "validation": (1 << 30, 3 << 29),
    "test": (3 << 29, 1 << 31),
}
#: Seed-stream tags of the evaluation sets.
SPLIT_TAGS: dict[str, int] = {"validation": 1, "test": 2}
MAX_TRIES = 10_000


class TaskError(ValueError):
    """A task distribution that cannot produce the requested episode."""


@dataclass(frozen=True)
class Task:
    """One episode's task. ``start`` / ``target``: (x [m], y [m], theta [rad]) arrays (3,);
    ``obstacles``: (K, 3) of (x, y, radius) [m]; ``layout_seed``: where they came from."""

    start: np.ndarray
    target: np.ndarray
    obstacles: np.ndarray
    layout_seed: int

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: poses with theta in degrees (as configs write them)."""

        def pose(p: np.ndarray) -> list[float]:
            return [round(float(p[0]), 6), round(float(p[1]), 6), round(math.degrees(p[2]), 4)]

        return {"layout_seed": int(self.layout_seed), "start": pose(self.start),
                "target": pose(self.target)}  # fmt: skip


def random_free_pose(
    world: World, rng: np.random.Generator, margin: float, max_tries: int = 1000
) -> tuple[float, float, float] | None:
    """A uniform pose (x, y, theta [rad]) whose disc keeps ``margin`` [m] from walls and
    obstacles; ``None`` after ``max_tries`` draws. The draws are those of the env's exploring
    starts (x, y, then theta of the accepted position)."""
    r = world.robot_radius + margin
    w, h = world.width, world.height
    for _ in range(max_tries):
        x, y = rng.uniform(r, w - r), rng.uniform(r, h - r)
        if world.obstacle_clearance(np.array([[x, y]]))[0] > margin:
            return float(x), float(y), float(rng.uniform(-math.pi, math.pi))
    return None


@dataclass(frozen=True)
class TaskDistribution:
    """Draws :class:`Task` s (see the module docstring); the fixed parts come from the
    configured task given to :meth:`sample`.

    Args:
        start, target, layout: ``fixed`` or ``random`` each.
        width, height, robot_radius: the map [m].
        obstacle_count, diameter_range: the random layouts' obstacles (paper: 4, 1.5-2.5 m).
        min_target_distance: [m] between a random start or target and the other.
        pose_margin: [m] a random pose's disc keeps from walls and obstacles.
        obstacle_curriculum_episodes: > 0: training episode k of a random-layout task has
            round(obstacle_count * min(1, k / this)) obstacles (from none up to all);
            evaluation episodes always have all. 0: off.
        distance_curriculum_episodes: > 0: in training episode k of a task with a random
            start or target, the two are at most :meth:`curriculum_max_distance` apart, from
            ``curriculum_start_distance`` [m] growing linearly to the map's diagonal (no
            bound) over this many episodes; evaluation episodes are never bounded. 0: off.
        curriculum_start_distance: [m] the bound at episode 0 (> ``min_target_distance``).
        tight_fraction: in [0, 1]: the share of training tasks (with a random start or
            target) drawn *tight*: one random end's disc keeps at most ``tight_margin`` [m]
            from the nearest obstacle or edge (and more than ``pose_margin``). A task's widest
            path never keeps more room than its ends, so these tasks have less than
            ``tight_margin`` of room; untight draws are the plain distribution (which has such
            tasks too, about a tenth at 0.25 m). Evaluation episodes are never forced. 0: off.
        tight_margin: [m] that bound (> ``pose_margin``).
    """

    start: str = "fixed"
    target: str = "fixed"
    layout: str = "fixed"
    width: float = 10.0
    height: float = 10.0
    robot_radius: float = 0.125
    obstacle_count: int = 4
    diameter_range: tuple[float, float] = (1.5, 2.5)
    min_target_distance: float = 1.0
    pose_margin: float = 0.2
    obstacle_curriculum_episodes: int = 0
    distance_curriculum_episodes: int = 0
    curriculum_start_distance: float = 2.0
    tight_fraction: float = 0.0
    tight_margin: float = 0.25

    def __post_init__(self) -> None:
        for part in ("start", "target", "layout"):
            value = getattr(self, part)
            if value not in PARTS:
                raise TaskError(f"env.task.{part}: must be one of fixed, random, got {value!r}")
        if not self.obstacle_curriculum_episodes >= 0:
            raise TaskError(
                "env.task.obstacle_curriculum_episodes: must be >= 0 (0: off), got "
                f"{self.obstacle_curriculum_episodes}"
            )
        if not self.distance_curriculum_episodes >= 0:
            raise TaskError(
                "env.task.distance_curriculum_episodes: must be >= 0 (0: off), got "
                f"{self.distance_curriculum_episodes}"
            )
        if self.distance_curriculum_episodes > 0 and not (
            self.curriculum_start_distance > self.min_target_distance
        ):
            raise TaskError(
                "env.task.curriculum_start_distance: must be > env.task.min_target_distance "
                f"({self.min_target_distance} m), got {self.curriculum_start_distance}"
            )
        if not self.pose_margin >= 0:
            raise TaskError(f"env.task.pose_margin: must be >= 0 (metres), got {self.pose_margin}")
        if not 0 <= self.tight_fraction <= 1:
            raise TaskError(
                f"env.task.tight_fraction: must be in [0, 1] (0: off), got {self.tight_fraction}"
            )
        if self.tight_fraction > 0 and not self.tight_margin > self.pose_margin:
            raise TaskError(
                "env.task.tight_margin: must be > env.task.pose_margin "
                f"({self.pose_margin} m), got {self.tight_margin}"
            )
        reach = self.robot_radius + self.pose_margin
        diagonal = math.hypot(self.width - 2 * reach, self.height - 2 * reach)
        if not 0 <= self.min_target_distance < diagonal:
            raise TaskError(
                f"env.task.min_target_distance: must be in [0, {diagonal:.3f}) (the diagonal "
                f"of the {self.width}x{self.height} m map less the robot radius and "
                f"env.task.pose_margin), got {self.min_target_distance}"
            )

    def curriculum_count(self, episode: int) -> int | None:
        """Obstacles of training episode ``episode`` (0-based) under the curriculum, ``None``
        without one."""
        n = self.obstacle_curriculum_episodes
        if n <= 0 or self.layout != "random":
            return None
        return round(self.obstacle_count * min(1.0, episode / n))

    def curriculum_max_distance(self, episode: int) -> float | None:
        """The most [m] start and target of training episode ``episode`` (0-based) may be
        apart under the distance curriculum; ``None`` without one, or once it reaches the
        map's diagonal."""
        n = self.distance_curriculum_episodes
        if n <= 0 or not (self.start == "random" or self.target == "random"):
            return None
        if episode >= n:
            return None
        low, diagonal = self.curriculum_start_distance, math.hypot(self.width, self.height)
        return low + (diagonal - low) * episode / n

    def draw_tight(self, rng: np.random.Generator) -> bool:
        """Whether the next training task is forced tight; draws from ``rng`` only when the
        option is on and a start or target is random (so it leaves other streams as they
        were)."""
        if self.tight_fraction <= 0 or not (self.start == "random" or self.target == "random"):
            return False
        return bool(rng.random() < self.tight_fraction)

    @property
    def randomizes(self) -> bool:
        """Whether a training episode's task differs from the configured one."""
        return "random" in (self.start, self.target, self.layout)

    def world(self, obstacles: np.ndarray) -> World:
        return World(self.width, self.height, obstacles, self.robot_radius)

    def layout_obstacles(self, layout_seed: int, count: int | None = None) -> np.ndarray:
        """The random-layout generator's obstacles (K, 3) for ``layout_seed``; ``count``
        obstacles (default ``obstacle_count``)."""
        return sample_obstacles(
            count=self.obstacle_count if count is None else count,
            diameter_range=self.diameter_range,
            width=self.width,
            height=self.height,
            keep_free=[],
            free_radius=0.0,
            layout_seed=int(layout_seed),
        )

    def sample(
        self,
        rng: np.random.Generator,
        fixed: Task,
        split: Split = "train",
        random_start: bool = False,
        layout_seed: int | None = None,
        obstacle_count: int | None = None,
        max_distance: float | None = None,
        tight: bool = False,
    ) -> Task:
        """One task drawn from ``rng``; ``fixed`` supplies the parts that are ``fixed``.
        ``random_start`` forces a random start (evaluation episodes, exploring starts);
        ``layout_seed`` takes that layout of the random-layout generator;
        ``obstacle_count`` overrides how many obstacles a random layout has (curriculum);
        ``max_distance`` [m] bounds how far a random target (or a random start, to a fixed
        target) is from the other pose (curriculum); ``tight`` draws one random end (start
        or target, evenly when both are) within ``tight_margin`` of an obstacle or edge.

        Raises:
            TaskError: no free start or target was found on the layout.
        """
        if layout_seed is not None:
            seed = int(layout_seed)
            obstacles = self.layout_obstacles(seed)
        elif self.layout == "random":
            low, high = LAYOUT_SEEDS[split]
            seed = int(low + rng.integers(high - low))
            obstacles = self.layout_obstacles(seed, obstacle_count)
        else:
            seed, obstacles = fixed.layout_seed, fixed.obstacles
        world = self.world(obstacles)
        start, target = fixed.start, fixed.target
        draw_start = self.start == "random" or random_start
        ends = [e for e, on in (("start", draw_start), ("target", self.target == "random")) if on]
        tight_end = None
        if tight and ends:  # the tight end: the one random end, or either of two evenly
            tight_end = ends[int(rng.integers(len(ends)))] if len(ends) > 1 else ends[0]
        if draw_start:
            start = self._free_pose(world, rng, "start", None, seed, tight=tight_end == "start")
        if self.target == "random":
            target = self._free_pose(
                world, rng, "target", start, seed, max_distance, tight=tight_end == "target"
            )
        elif draw_start:
            for _ in range(MAX_TRIES):  # a start far enough from the fixed target
                if self._apart(start, target, max_distance):
                    break
                start = self._free_pose(world, rng, "start", None, seed, tight=tight_end == "start")
            else:
                raise self._not_found("start", seed, max_distance)
        return Task(start=start, target=target, obstacles=obstacles, layout_seed=seed)

    def _free_pose(
        self,
        world: World,
        rng: np.random.Generator,
        part: str,
        away_from: np.ndarray | None,
        layout_seed: int,
        max_distance: float | None = None,
        tight: bool = False,
    ) -> np.ndarray:
        for _ in range(MAX_TRIES):
            pose = random_free_pose(world, rng, self.pose_margin)
            if pose is None:
                break
            if tight and not float(world.clearance(np.array(pose[:2]))) < self.tight_margin:
                continue
            if away_from is None or self._apart(pose, away_from, max_distance):
                return np.array(pose)
        raise self._not_found(part, layout_seed, max_distance, tight)

    def _apart(
        self,
        a: Sequence[float] | np.ndarray,
        b: Sequence[float] | np.ndarray,
        max_distance: float | None,
    ) -> bool:
        """Whether poses ``a`` and ``b`` are at least ``min_target_distance`` and at most
        ``max_distance`` (None: any) apart."""
        d = math.dist(a[:2], b[:2])
        return d >= self.min_target_distance and (max_distance is None or d <= max_distance)

    def _not_found(
        self, part: str, layout_seed: int, max_distance: float | None = None, tight: bool = False
    ) -> TaskError:
        within = "" if max_distance is None else f" and within {max_distance:.3f} m"
        near = f" (and within {self.tight_margin} m of one: env.task.tight_margin)" if tight else ""
        return TaskError(
            f"env.task.{part}: no free pose {self.pose_margin} m from walls and obstacles{near} "
            f"and {self.min_target_distance} m{within} from the other pose on layout "
            f"{layout_seed}; lower env.task.pose_margin or env.task.min_target_distance"
        )


def episode_set(
    dist: TaskDistribution,
    fixed: Task,
    seed: int,
    count: int,
    split: Split,
    layouts: tuple[int, int] | None = None,
) -> list[Task]:
    """``count`` tasks of an evaluation ``split``, drawn from ``SeedSequence([seed, tag])``;
    every one starts from a random free pose. ``layouts`` = (A, B): the random-layout
    generator's layouts A .. B-1, spread evenly (episode i on A + i mod (B - A)), with random
    targets, whatever the distribution says."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), SPLIT_TAGS[split]]))
    if layouts is None:
        return [dist.sample(rng, fixed, split, random_start=True) for _ in range(count)]
    low, high = layouts
    if not 0 <= low < high:
        raise TaskError(f"--layouts: need 0 <= A < B, got {low}:{high}")
    spread = replace(dist, start="random", target="random")
    return [
        spread.sample(rng, fixed, split, layout_seed=low + i % (high - low)) for i in range(count)
    ]
