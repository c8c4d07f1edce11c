"""``OmniPoseVectorEnv``: N robots of :class:`OmniPoseEnv` stepped in one numpy step.

A gymnasium :class:`~gymnasium.vector.VectorEnv`. Each robot is an independent copy of the
scalar env: its own task (start, target, layout, drawn from the env's task distribution) and
its own RNG. The step runs the same physics (kinematics, swept collision, walls), state
definition, reward terms and termination rules as :meth:`OmniPoseEnv.step`, on arrays of N
robots (:class:`~omniexp.env.transition.TransitionBatch`, the ``batch`` methods of the terms
and rules, :meth:`~omniexp.env.states.StateDefinition.observe_batch`); a term, rule or state
without a batched form is called per robot.

Resets are not batched: robot i keeps a scalar :class:`OmniPoseEnv` (``robots[i]``) that
draws its episodes' tasks exactly as a scalar env does; its pose is not stepped.

## Seeds

``reset(seed=s)`` resets robot i with seed ``s + i`` (a list gives each robot its seed), as
gymnasium's ``SyncVectorEnv`` seeds its sub-envs: robot i's trajectory equals that of
``OmniPoseEnv`` reset with ``seed=s + i`` and then reset without a seed at each episode end,
given the same actions (equal bit for bit in poses and flags; rewards and observations to the
last bits of numpy's atan2 / hypot / tanh / log, which may round differently from ``math``'s).

## Autoreset

``autoreset_mode`` (``metadata["autoreset_mode"]``) is gymnasium's
:class:`~gymnasium.vector.AutoresetMode`:

- ``NEXT_STEP`` (default, as gymnasium's own vector envs): the step that ends an episode
  returns its final observation; the next ``step`` ignores that robot's action and returns
  the new episode's first observation with reward 0, ``terminated`` and ``truncated`` False,
  and the reset's info.
- ``SAME_STEP``: the step that ends an episode returns the new episode's first observation;
  the final observation is in ``info["final_obs"]`` (an object array, set for the robots that
  ended, masked by ``info["_final_obs"]``), the step's info in ``info["final_info"]`` (a
  dict of arrays like ``info``, masked by the robots that ended), as in ``SyncVectorEnv``.

## Info

Arrays with a leading robot axis, each key ``k`` with gymnasium's mask ``info["_k"]`` (which
robots report it): the keys of :meth:`OmniPoseEnv.step`'s info (``reward_terms`` a dict of
arrays (N,); ``termination`` a dict rule name -> bool (N,) instead of a list of names), and
after resets those of :meth:`OmniPoseEnv.reset` (``distance``, ``orientation_error_deg``,
``pose``, ``layout_seed``).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from omniexp.env.actions import action_array
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.tasks import Task
from omniexp.env.transition import TransitionBatch
from omniexp.sim.angles import wrap_angle
from omniexp.sim.world import WorldBatch

#: Info keys of a reset (``distance``, ``orientation_error_deg``, ``pose``: of a step too).
RESET_KEYS = ("distance", "orientation_error_deg", "pose", "layout_seed")


class OmniPoseVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """N omnidirectional robots, each an :class:`OmniPoseEnv`, stepped as arrays.

    Args:
        num_envs: N >= 1.
        env: the scalar env to copy N times (its configuration and current configured task;
            not used itself). Default: ``OmniPoseEnv(**kwargs)``.
        autoreset_mode: ``NEXT_STEP`` (default) or ``SAME_STEP`` (an
            :class:`~gymnasium.vector.AutoresetMode` or its value string).
        kwargs: :class:`OmniPoseEnv`'s arguments (``gymnasium.make_vec`` passes them).

    Observations are float32 (N, obs_dim), actions (N, act_dim) in [-1, 1], rewards float64
    (N,), flags bool (N,).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int = 1,
        *,
        env: OmniPoseEnv | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **kwargs: Any,
    ) -> None:
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs: must be an integer >= 1, got {num_envs}")
        mode = AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode: must be NextStep or SameStep, got {mode.value}")
        if kwargs.get("render_mode") is not None:
            raise ValueError("render_mode: OmniPoseVectorEnv does not render; use OmniPoseEnv")
        kwargs.pop("render_mode", None)
        if env is not None and kwargs:
            raise ValueError(f"OmniPoseVectorEnv: give env or its arguments, not both: {kwargs}")
        template = env if env is not None else OmniPoseEnv(**kwargs)
        self.num_envs = int(num_envs)
        self.autoreset_mode = mode
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        #: Robot i's scalar env: draws its tasks at resets (its pose is not stepped).
        self.robots: list[OmniPoseEnv] = [copy.deepcopy(template) for _ in range(self.num_envs)]
        robot = self.robots[0]
        self.kinematics, self.dt, self.d0 = robot.kinematics, robot.dt, robot.d0
        self.max_episode_steps, self.reward_scale = robot.max_episode_steps, robot.reward_scale
        self.action_def = robot.action_def
        self.safety_filter = robot.safety_filter  # the scalar filter, called per robot
        self.state_def = copy.deepcopy(robot.state_def)  # batched observations; own bindings
        self.rewards, self.terminations = robot.rewards, robot.terminations
        self.single_observation_space = robot.observation_space
        self.single_action_space = robot.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._act_dim = int(self.single_action_space.shape[0])  # type: ignore[index]

        n = self.num_envs
        self.worlds = WorldBatch([r.world for r in self.robots])
        self._pose = np.tile(robot.pose, (n, 1))  # (N, 3) x, y [m], theta [rad] unwrapped
        self._target = np.tile(robot.target, (n, 1))  # (N, 3)
        self._distance = np.hypot(
            self._pose[:, 0] - self._target[:, 0], self._pose[:, 1] - self._target[:, 1]
        )  # (N,) [m] to the target, at the current pose
        self._steps = np.zeros(n, dtype=np.int64)
        self._region_entered = np.zeros(n, dtype=bool)
        self._obs = np.zeros((n, *self.single_observation_space.shape), dtype=np.float32)  # type: ignore[misc]
        self._autoreset = np.zeros(n, dtype=bool)  # NEXT_STEP: reset these on the next step
        self._started = False

    # -- gymnasium API -----------------------------------------------------------------

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every robot (or those of ``options["reset_mask"]``, bool (N,)): robot i with
        seed ``seed + i`` (or ``seed[i]`` of a list; None: fresh entropy) and the other
        ``options`` of :meth:`OmniPoseEnv.reset`. Returns observations (N, obs_dim), info."""
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int | np.integer):
            super().reset(seed=int(seed))
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(
                    f"seed: a list of seeds needs num_envs={n} entries, got {len(seeds)}"
                )
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=bool)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n,)):
            raise ValueError(f"options['reset_mask']: need a bool array of shape ({n},)")
        elif not self._started and not mask.all():
            raise ValueError("options['reset_mask']: the first reset must reset every robot")
        indices = np.flatnonzero(mask)
        info = self._reset_robots(indices, [seeds[i] for i in indices], options or None)
        self._autoreset[indices] = False
        self._started = True
        return self._obs.copy(), info

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of ``dt`` for every robot: actions (N, act_dim) in [-1, 1] (clipped; NaN
        raises ValueError). Returns observations float32 (N, obs_dim), rewards (N,),
        terminated (N,), truncated (N,), info (module docstring)."""
        if not self._started:
            raise RuntimeError("OmniPoseVectorEnv: call reset before step")
        n = self.num_envs
        resetting = np.flatnonzero(self._autoreset)  # NEXT_STEP: ignore their actions
        if len(resetting):
            actions = np.array(actions, dtype=float).reshape(n, self._act_dim)
            actions[resetting] = 0.0
        a = action_array(actions, n, self._act_dim)
        prev = self._pose
        intervention = np.zeros(n)
        if self.safety_filter is not None:
            a = a.copy()  # action_array may return the caller's array: never write into it
            worlds, shield = self.worlds.worlds, self.safety_filter
            for i, (x, y, theta) in enumerate(prev.tolist()):
                chosen = a[i]
                filtered = shield(
                    (x, y, theta), chosen, worlds[i], self.kinematics, self.action_def, self.dt
                )
                intervention[i] = shield.change(self.action_def, chosen, filtered)
                a[i] = filtered
        pose, wheels = self.action_def.apply_batch(prev, a, self.kinematics, self.dt)
        x, y, theta = pose[:, 0], pose[:, 1], pose[:, 2]
        target = self._target
        self._steps += 1
        distance = np.hypot(x - target[:, 0], y - target[:, 1])
        in_region = distance <= self.d0
        orientation_error = np.asarray(wrap_angle(target[:, 2] - theta))
        t = TransitionBatch(
            prev_pose=prev,
            pose=pose,
            target=target,
            prev_distance=self._distance,
            distance=distance,
            orientation_error=orientation_error,
            orientation_change=np.asarray(wrap_angle(theta - prev[:, 2])),
            collided=self.worlds.collides(prev[:, 0], prev[:, 1], x, y),
            out_of_map=self.worlds.out_of_map(x, y),
            in_region=in_region,
            region_entered_before=self._region_entered,
            wheel_speeds=wheels,
            step=self._steps,
            worlds=self.worlds,
            intervention=intervention,
        )
        terms = {name: term.batch(t) for name, term in self.rewards.items()}
        total = np.zeros(n)
        for value in terms.values():  # the order of OmniPoseEnv's sum(terms.values())
            total = total + value
        rewards = self.reward_scale * total
        fired = {name: rule.batch(t) for name, rule in self.terminations.items()}
        terminated = np.zeros(n, dtype=bool)
        for flags in fired.values():
            terminated |= flags
        truncated = ~terminated & (self._steps >= self.max_episode_steps)
        self._region_entered = self._region_entered | in_region
        self._pose, self._distance = pose, distance
        self._obs = self.state_def.observe_batch(pose, target, self.worlds)
        stepped = np.ones(n, dtype=bool)
        stepped[resetting] = False
        info: dict[str, Any] = {
            "reward_terms": terms,
            "distance": distance,
            "orientation_error_deg": np.degrees(orientation_error),
            "collision": t.collided,
            "out_of_map": t.out_of_map,
            "in_region": in_region,
            "region_entered": self._region_entered.copy(),
            "wheel_speeds": wheels,
            "pose": pose.copy(),
            "termination": fired,
            "safety_intervention": intervention,
        }
        for key in list(info):
            info[f"_{key}"] = stepped
        if len(resetting):  # NEXT_STEP: these robots start their next episode instead
            rewards[resetting] = 0.0
            terminated[resetting] = False
            truncated[resetting] = False
            self._merge_reset_info(info, self._reset_robots(resetting, None, None))
        ended = terminated | truncated
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._autoreset = ended
        elif ended.any():  # SAME_STEP
            final_obs = np.full(n, None, dtype=object)
            for i in np.flatnonzero(ended).tolist():
                final_obs[i] = self._obs[i].copy()
            final_info: dict[str, Any] = {}
            for key in [k for k in info if not k.startswith("_")]:
                final_info[key], final_info[f"_{key}"] = info[key], ended
                info[f"_{key}"] = stepped & ~ended  # they report their reset's info instead
            self._merge_reset_info(info, self._reset_robots(np.flatnonzero(ended), None, None))
            info.update(
                final_obs=final_obs, _final_obs=ended, final_info=final_info, _final_info=ended
            )
        return self._obs.copy(), rewards, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        for robot in self.robots:
            robot.close()

    # -- checkpointing -----------------------------------------------------------------

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue every robot's episode exactly (for checkpoints): each
        robot's :meth:`OmniPoseEnv.get_state` (its RNG, task and episode count) and the batched
        arrays. gymnasium's own ``np_random`` of the vector env is not kept: nothing draws
        from it."""
        return {
            "num_envs": self.num_envs,
            "robots": [robot.get_state() for robot in self.robots],
            "pose": self._pose.copy(),
            "target": self._target.copy(),
            "distance": self._distance.copy(),
            "steps": self._steps.copy(),
            "region_entered": self._region_entered.copy(),
            "obs": self._obs.copy(),
            "autoreset": self._autoreset.copy(),
            "started": self._started,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`get_state`; a state of another number of robots raises
        ValueError."""
        n = self.num_envs
        if int(state["num_envs"]) != n or len(state["robots"]) != n:
            raise ValueError(f"env.num_envs: the state holds {state['num_envs']} robots, not {n}")
        for i, (robot, robot_state) in enumerate(zip(self.robots, state["robots"], strict=True)):
            robot.set_state(robot_state)
            if robot.world is not self.worlds.worlds[i]:
                self.worlds.set(i, robot.world)
        self._pose = np.asarray(state["pose"], dtype=float).reshape(n, 3).copy()
        self._target = np.asarray(state["target"], dtype=float).reshape(n, 3).copy()
        self._distance = np.asarray(state["distance"], dtype=float).reshape(n).copy()
        self._steps = np.asarray(state["steps"], dtype=np.int64).reshape(n).copy()
        self._region_entered = np.asarray(state["region_entered"], dtype=bool).reshape(n).copy()
        self._obs = np.asarray(state["obs"], dtype=np.float32).reshape(self._obs.shape).copy()
        self._autoreset = np.asarray(state["autoreset"], dtype=bool).reshape(n).copy()
        self._started = bool(state["started"])

    # -- robots ------------------------------------------------------------------------

    @property
    def tasks(self) -> list[Task]:
        """Each robot's current task."""
        return [robot.task for robot in self.robots]

    @property
    def pose(self) -> np.ndarray:
        """Poses (N, 3): x, y [m], theta [rad] unwrapped (a copy)."""
        return self._pose.copy()

    @property
    def steps(self) -> np.ndarray:
        """Steps taken in each robot's current episode, (N,) (a copy)."""
        return self._steps.copy()

    def _reset_robots(
        self, indices: np.ndarray, seeds: list[int | None] | None, options: dict[str, Any] | None
    ) -> dict[str, Any]:
        """Reset robots ``indices`` with their scalar envs; load their episodes into the
        arrays. Returns the reset info of every robot (zeros where not reset) with masks."""
        n = self.num_envs
        mask = np.zeros(n, dtype=bool)
        mask[indices] = True
        distance = np.zeros(n)
        error = np.zeros(n)
        pose = np.zeros((n, 3))
        layout_seed = np.zeros(n, dtype=np.int64)
        pose_array, target_array = self._pose.copy(), self._target
        for k, i in enumerate(indices.tolist()):
            robot = self.robots[i]
            obs, info = robot.reset(seed=None if seeds is None else seeds[k], options=options)
            self._obs[i] = obs  # the scalar env's own observation: exact
            pose_array[i] = info["pose"]
            target_array[i] = robot.target
            if robot.world is not self.worlds.worlds[i]:
                self.worlds.set(i, robot.world)
            distance[i] = info["distance"]
            error[i] = info["orientation_error_deg"]
            pose[i] = info["pose"]
            layout_seed[i] = info["layout_seed"]
        self._pose = pose_array
        self._distance = self._distance.copy()
        self._distance[indices] = distance[indices]
        self._steps[indices] = 0
        self._region_entered = self._region_entered.copy()
        self._region_entered[indices] = distance[indices] <= self.d0
        values = {
            "distance": distance,
            "orientation_error_deg": error,
            "pose": pose,
            "layout_seed": layout_seed,
        }
        info_out: dict[str, Any] = {}
        for key, value in values.items():
            info_out[key], info_out[f"_{key}"] = value, mask
        return info_out

    @staticmethod
    def _merge_reset_info(info: dict[str, Any], reset: dict[str, Any]) -> None:
        """Write the reset robots' entries of ``reset`` over the step's ``info``."""
        mask = reset["_distance"]
        for key in RESET_KEYS:
            if key in info:
                value = info[key].copy()
                value[mask] = reset[key][mask]
                info[key] = value
                info[f"_{key}"] = info[f"_{key}"] | mask
            else:
                info[key], info[f"_{key}"] = reset[key], mask
