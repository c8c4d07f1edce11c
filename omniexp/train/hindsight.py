"""Hindsight goal relabelling (HER, Andrychowicz et al. 2017), episode-level.

At the end of each training episode every transition is stored ``goals`` more times, each
time with a pose the robot reached later in the same episode as the target (``future``) or
the episode's last pose (``final``). The observation, reward terms and termination rules are
recomputed for that target with the env's own state definition, reward terms and rules, on
the episode's layout, so a relabelled transition is one the env would have produced: reaching
the relabelled pose pays the bonus and terminates. Every episode — also one that ends in a
collision — thus teaches the final approach somewhere.

Only states that observe the target (:class:`~omniexp.env.states.GoalRelativeState` and its
subclasses) can be relabelled: the paper's states (Eq. 3, 5) do not see the target.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from omniexp.agents.replay import ReplayBuffer
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.states import GoalRelativeState
from omniexp.env.transition import Transition
from omniexp.sim.angles import wrap
from omniexp.sim.geodesic import in_sight, sight_margin

STRATEGIES = ("future", "final")


class Hindsight:
    """Collects one training episode's steps and stores their relabelled copies.

    Args:
        env: the training env (its state definition, reward terms, rules and current layout
            are read at :meth:`relabel` time, before the env is reset).
        goals: relabelled copies per transition (0: off).
        strategy: ``future`` (a pose reached at this step or later, uniformly) or ``final``.
        track_path: record the poses from each step's ``info["pose"]`` instead of reading
            ``env.path`` (a robot of :class:`~omniexp.env.vector_env.OmniPoseVectorEnv`:
            its scalar env holds the episode's start, layout and RNG but is not stepped).
        n_step, gamma: store each relabelled transition with its n-step return under the
            relabelled target (``agent.n_step``, :mod:`omniexp.train.nstep`): up to
            ``n_step`` steps, fewer where a rule ends the episode for that target or the
            episode's steps run out; its discount ``gamma^k``.
        line_of_sight: store a copy only if its target is in straight sight of every pose
            its n-step return reads (:func:`~omniexp.sim.geodesic.in_sight`), so that a path
            distance reward (``reward.terms.progress.distance=path``) equals the straight
            one there and needs no distance field per relabelled target.
        crash_in_sight: with ``line_of_sight``, a pose that ends its step in a collision or
            off the map is not tested (the path distance progress with
            ``crash_progress=false`` reads no distance there); otherwise it sees nothing, and
            every copy whose return reads it is dropped.
        sight_clearance: the margin [m] sight keeps from obstacles
            (``reward.terms.progress.clearance``, :func:`~omniexp.sim.geodesic.sight_margin`
            per relabelled target), so that in sight is where that path distance is straight.
    """

    def __init__(
        self,
        env: OmniPoseEnv,
        goals: int,
        strategy: str = "future",
        track_path: bool = False,
        n_step: int = 1,
        gamma: float = 1.0,
        line_of_sight: bool = False,
        crash_in_sight: bool = False,
        sight_clearance: float = 0.0,
    ) -> None:
        if goals < 0:
            raise ValueError(f"agent.her.goals: must be >= 0 (0 = off), got {goals}")
        if strategy not in STRATEGIES:
            raise ValueError(
                f"agent.her.strategy: must be one of {', '.join(STRATEGIES)}, got {strategy!r}"
            )
        if goals > 0 and not isinstance(env.state_def, GoalRelativeState):
            raise ValueError(
                "agent.her.goals: relabelling needs a state that observes the target "
                f"(state=goal_relative or goal_obstacles), got {type(env.state_def).__name__}"
            )
        self.env, self.goals, self.strategy = env, int(goals), strategy
        self.n_step, self.gamma = int(n_step), float(gamma)
        self.track_path = bool(track_path)
        self.line_of_sight = bool(line_of_sight)
        self.crash_in_sight = bool(crash_in_sight)
        self.sight_clearance = float(sight_clearance)
        self.poses: list[np.ndarray] = []  # track_path: the pose after each step
        self.actions: list[np.ndarray] = []
        self.flags: list[tuple[bool, bool]] = []  # (collided, out_of_map) per step
        self.wheels: list[np.ndarray] = []
        self.interventions: list[float] = []  # the safety filter's change per step

    @property
    def enabled(self) -> bool:
        return self.goals > 0

    def record(self, action: np.ndarray, info: dict[str, Any]) -> None:
        """Remember one step of the current episode (its action and what it hit); the
        trainer calls it only when relabelling is on."""
        if self.enabled:
            self.actions.append(np.array(action, dtype=np.float32))
            self.flags.append((bool(info["collision"]), bool(info["out_of_map"])))
            self.wheels.append(np.array(info["wheel_speeds"], dtype=float))
            self.interventions.append(float(info.get("safety_intervention", 0.0)))
            if self.track_path:
                self.poses.append(np.array(info["pose"], dtype=float))

    def relabel(self, buffer: ReplayBuffer, rng: np.random.Generator) -> int:
        """Store the finished episode's relabelled transitions in ``buffer`` (call before the
        env is reset); returns how many were stored."""
        if not self.enabled or not self.actions:
            self.clear()
            return 0
        env = self.env
        path = env.path  # (T + 1, 3): path[t] before step t + 1, path[t + 1] after
        if self.track_path:  # the unstepped env's path is the episode's start pose
            path = np.vstack([path[:1], *self.poses])
        steps = len(self.actions)
        if path.shape[0] != steps + 1:
            raise RuntimeError(f"hindsight: {steps} recorded steps, env path has {path.shape[0]}")
        if self.strategy == "future":
            later = rng.integers(np.arange(steps)[:, None], steps, size=(steps, self.goals))
        else:
            later = np.full((steps, self.goals), steps - 1)
        observe = env.state_def.observe
        stored = 0
        for t in range(steps):
            prev, pose = path[t], path[t + 1]
            sighted = self._sighted(path, t, later[t]) if self.line_of_sight else None
            for g, j in enumerate(later[t].tolist()):
                if sighted is not None and not sighted[g]:
                    continue
                stored += 1
                goal = path[j + 1]
                reward, terminated = self._step_outcome(path, t, goal)
                if buffer.discount is None:
                    buffer.add(
                        observe(prev, goal),
                        self.actions[t],
                        reward,
                        observe(pose, goal),
                        terminated,
                    )
                    continue
                k, ret = 1, reward  # the n-step return under this goal
                while not terminated and k < self.n_step and t + k < steps:
                    reward, terminated = self._step_outcome(path, t + k, goal)
                    ret += self.gamma**k * reward
                    k += 1
                buffer.add(
                    observe(prev, goal),
                    self.actions[t],
                    ret,
                    observe(path[t + k], goal),
                    terminated,
                    self.gamma**k,
                )
        self.clear()
        return stored

    def _sighted(self, path: np.ndarray, t: int, later: np.ndarray) -> np.ndarray:
        """Whether each relabelled target path[later + 1] (G,) is in sight of every pose the
        copy of step t + 1 reads (path[t] ... path[t + n_step], within the episode); (G,)."""
        window = path[t : min(t + self.n_step, len(path) - 1) + 1, :2]  # (W, 2)
        if self.crash_in_sight:  # path[t + w] ends step t + w: flags[t + w - 1]
            crashed = [w > 0 and any(self.flags[t + w - 1]) for w in range(len(window))]
            window = window[~np.array(crashed)]
        goals = path[later + 1, :2]  # (G, 2)
        points = np.repeat(window[None], len(goals), axis=0).reshape(-1, 2)
        targets = np.repeat(goals, len(window), axis=0)
        world = self.env.world
        margin = sight_margin(world, targets, self.sight_clearance)
        seen = in_sight(world, points, targets, margin).reshape(len(goals), len(window))
        return np.asarray(seen.all(axis=1))

    def _step_outcome(self, path: np.ndarray, t: int, goal: np.ndarray) -> tuple[float, bool]:
        """Step ``t + 1``'s reward and whether a rule ends the episode there, for ``goal``."""
        env = self.env
        trans = self._transition(path, t, goal)
        reward = env.reward_scale * sum(term(trans) for term in env.rewards.values())
        return reward, any(rule(trans) for rule in env.terminations.values())

    def _transition(self, path: np.ndarray, t: int, goal: np.ndarray) -> Transition:
        """Step ``t + 1`` of the episode as the env would have seen it with target ``goal``."""
        prev, pose = path[t], path[t + 1]
        d0 = self.env.d0
        before = np.hypot(path[: t + 1, 0] - goal[0], path[: t + 1, 1] - goal[1])
        distance = math.hypot(pose[0] - goal[0], pose[1] - goal[1])
        collided, out_of_map = self.flags[t]
        return Transition(
            prev_pose=prev,
            pose=pose,
            target=goal,
            prev_distance=math.hypot(prev[0] - goal[0], prev[1] - goal[1]),
            distance=distance,
            orientation_error=wrap(float(goal[2] - pose[2])),
            orientation_change=wrap(float(pose[2] - prev[2])),
            collided=collided,
            out_of_map=out_of_map,
            in_region=distance <= d0,
            region_entered_before=bool((before <= d0).any()),
            wheel_speeds=self.wheels[t],
            step=t + 1,
            world=self.env.world,
            intervention=self.interventions[t],
        )

    def clear(self) -> None:
        self.actions, self.flags, self.wheels, self.poses = [], [], [], []
        self.interventions = []

    def state_dict(self) -> dict[str, Any]:
        state = {
            "actions": [a.copy() for a in self.actions],
            "flags": np.array(self.flags, dtype=bool).reshape(-1, 2),
            "wheels": [w.copy() for w in self.wheels],
            "interventions": np.array(self.interventions, dtype=float),
        }
        if self.track_path:
            state["poses"] = [p.copy() for p in self.poses]
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actions = [np.asarray(a, dtype=np.float32) for a in state["actions"]]
        self.flags = [(bool(c), bool(o)) for c, o in np.asarray(state["flags"]).tolist()]
        self.wheels = [np.asarray(w, dtype=float) for w in state["wheels"]]
        # checkpoints from before the safety filter's penalty: no filter, no change
        default = np.zeros(len(self.wheels))
        self.interventions = np.asarray(state.get("interventions", default), float).tolist()
        self.poses = [np.asarray(p, dtype=float) for p in state.get("poses", [])]
