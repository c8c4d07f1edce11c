"""The training loop: explore, store, learn, evaluate greedily, log, checkpoint; on one robot
or on N at once (``env.num_envs``, :class:`~omniexp.env.vector_env.OmniPoseVectorEnv`)."""

from __future__ import annotations

import copy
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from tqdm import tqdm

from omniexp.agents.ddpg import TD3, NonFiniteError
from omniexp.agents.networks import actor_policy
from omniexp.agents.noise import GaussianNoise
from omniexp.agents.replay import ReplayBuffer
from omniexp.atomic import write_jsonl
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.render import episode_figure
from omniexp.env.rollout import EpisodeResult, Policy, run_episode
from omniexp.env.tasks import episode_set
from omniexp.env.vector_env import OmniPoseVectorEnv
from omniexp.errors import TrainingInterrupted
from omniexp.train.checkpoint import (
    CheckpointError,
    load_checkpoint,
    nonfinite_tensors,
    save_checkpoint,
)
from omniexp.train.hindsight import Hindsight
from omniexp.train.nstep import NStepReturns
from omniexp.train.protocol import SUMMARY_KEYS, Tolerance, run_set, validation_score
from omniexp.train.selection import selection_score
from omniexp.train.tblog import RunLogger

CHECKPOINT_FORMAT = 2

#: The step info entries the step core reads per robot (episode ends, hindsight).
ROBOT_INFO_KEYS = (
    "distance",
    "orientation_error_deg",
    "collision",
    "out_of_map",
    "wheel_speeds",
    "pose",
    "safety_intervention",
)


@dataclass
class TrainerSettings:
    """Loop settings (``trainer`` and parts of the ``agent`` config group).

    Every count is in env steps (robot-steps): with N robots (``env.num_envs``) one
    vector step takes N of them.

    Args:
        total_steps: env step budget (N robots: the run stops at the first multiple of N at
            or above it).
        learning_starts: P, random-action steps before learning (Table 3: 500); with N
            robots checked once per vector step.
        batch_size: M (64).
        updates_per_step: learner updates per env step, a ratio (1; 2: two per step; 0.25:
            one per 4 env steps). The fraction left over carries to the next step, so N
            robots do ``N * updates_per_step`` updates per vector step on average.
        eval_interval: greedy evaluation every this many env steps (0 = only at the end).
        checkpoint_interval: checkpoint every this many env steps (0 = only at the end).
        log_interval: training scalars every this many env steps. With N robots an interval
            that is not a multiple of N fires at the vector step that crosses a multiple of
            it (``step`` then says where it fired).
        progress: show a tqdm bar.
        eval_images: log the Figure-3 trajectory image at each evaluation.
        final_policy: ``last`` reports the policy at ``total_steps``; ``best`` reports the
            policy of the best validation result on the way (:func:`validation_score`; SB3's
            EvalCallback practice), with the last policy's numbers kept as ``last_*``.
        candidate_actors: the actors the shipped policy is chosen from, on validation:
            ``online`` (the trained actor) and ``target`` (its Polyak average, the target
            actor; validated as ``target_val_*``, its last test set as
            ``last_target_test_*``). ``final_policy=best`` chooses among every evaluation's
            candidates, ``last`` among the last evaluation's (``[target]``: ship the last
            target actor). Selection only: the training stream is the same.
        eval_episodes, test_episodes: sizes of the validation and test sets
            (omniexp/train/protocol.py); eval_seed, test_seed: their seeds.
        goal_position_tol [m], goal_orientation_tol_deg [deg]: "within goal".
    """

    total_steps: int = 50_000
    learning_starts: int = 500
    batch_size: int = 64
    updates_per_step: float = 1
    eval_interval: int = 5_000
    checkpoint_interval: int = 10_000
    log_interval: int = 250
    progress: bool = True
    eval_images: bool = True
    final_policy: str = "last"
    candidate_actors: tuple[str, ...] = ("online",)
    eval_episodes: int = 20
    test_episodes: int = 100
    eval_seed: int = 1
    test_seed: int = 2
    goal_position_tol: float = 0.02
    goal_orientation_tol_deg: float = 1.0

    @property
    def tolerance(self) -> Tolerance:
        return Tolerance(self.goal_position_tol, self.goal_orientation_tol_deg)


FINAL_POLICIES = ("last", "best")
#: ``trainer.candidate_actors``: the online actor and its Polyak-averaged target actor.
CANDIDATE_ACTORS = ("online", "target")

#: metrics of the last policy that a ``final_policy=best`` run keeps as ``last_<key>``.
LAST_KEYS = ("final_position_error", "orientation_error_deg", "success", "collision", "out_of_map")


class Trainer:
    """Trains ``agent`` on ``env`` and evaluates it greedily: the paper's episode on
    ``eval_env`` (the configured start, target and layout), and with a ``protocol_env`` the
    validation set at every evaluation and the test set at the end (``val_*`` / ``test_*``).

    ``env`` is one robot (:class:`OmniPoseEnv`) or N (``env.num_envs``: an
    :class:`OmniPoseVectorEnv`, robot i reset with seed ``seed + i``). The step core works on
    N robots either way: the actor acts on the (N, obs_dim) batch, each robot draws its own
    noise (in robot order from the trainer's RNG), N transitions are stored per vector step
    and each robot's episode ends on its own (its final transition keeps the real last
    observation; then that robot alone is reset). One robot gives the numbers of the loop
    before vector envs, bit for bit. ``updates_per_step`` is a ratio per env step (see
    :class:`TrainerSettings`); every count and interval is in env steps.

    Use: ``try_resume()`` (optional), ``train(logger)`` -> final metrics, then
    ``finish(logger, config, metrics)`` writes HParams and the final checkpoint. The settings
    come from a validated config (``omniexp.config.validate``, the one place for ranges and
    for ``agent.batch_size <= agent.buffer_size``; ``build.make_trainer`` builds from it).
    """

    def __init__(
        self,
        env: OmniPoseEnv | OmniPoseVectorEnv,
        eval_env: OmniPoseEnv,
        agent: TD3,
        buffer: ReplayBuffer,
        noise: GaussianNoise,
        settings: TrainerSettings,
        run_dir: str | Path,
        seed: int,
        protocol_env: OmniPoseEnv | None = None,
        hindsight: Hindsight | Sequence[Hindsight] | None = None,
        nstep: NStepReturns | None = None,
    ) -> None:
        ratio = settings.updates_per_step
        if not (math.isfinite(ratio) and ratio >= 0):
            raise ValueError(f"trainer.updates_per_step: must be a number >= 0, got {ratio}")
        self._ratio = Fraction(str(ratio))  # 0.1 is 1/10: counted exactly, in integers
        self.env, self.eval_env, self.agent = env, eval_env, agent
        self.vector = isinstance(env, OmniPoseVectorEnv)
        if isinstance(env, OmniPoseVectorEnv) and env.autoreset_mode != AutoresetMode.NEXT_STEP:
            # SAME_STEP would hand back the reset observation as the ended step's next_obs
            raise ValueError("env: the trainer steps a vector env in NEXT_STEP autoreset mode")
        self.num_envs = env.num_envs if isinstance(env, OmniPoseVectorEnv) else 1
        space = env.single_action_space if isinstance(env, OmniPoseVectorEnv) else env.action_space
        assert space.shape is not None
        self.act_dim = int(space.shape[0])
        self.buffer, self.noise, self.s = buffer, noise, settings
        noise.set_robots(self.num_envs)
        self.run_dir = Path(run_dir)
        self.ckpt_path = self.run_dir / "checkpoints" / "last.pt"
        self.seed = int(seed)
        self.rng = np.random.default_rng(seed)
        self.step = 0
        self.update_carry = 0  # updates_per_step's remainder, in units of its denominator
        self.episode = 0
        self.episode_return = np.zeros(self.num_envs)  # per robot
        self.episode_terms: dict[str, np.ndarray] = {}  # per reward term, per robot
        self.last_episode: dict[str, float] = {}
        self.last_eval: dict[str, Any] = {}
        self.last_path = np.zeros((0, 3))
        self.evaluations: list[dict[str, Any]] = []
        self.learner_stats: dict[str, float] = {}
        self.obs = np.zeros((self.num_envs, 0), dtype=np.float32)  # (N, obs_dim)
        self.wall_time = 0.0
        # {step, score, actor, source}: final_policy=best; source is a candidate actor
        self.best: dict[str, Any] | None = None
        self.test_rows: list[dict[str, Any]] = []  # the test episodes of the shipped policy
        self.protocol_env = protocol_env
        if hindsight is None:
            hindsight = [Hindsight(self.robot_env(i), 0) for i in range(self.num_envs)]
        elif isinstance(hindsight, Hindsight):
            hindsight = [hindsight]
        #: each robot's episode recorder (``agent.her``); ``hindsight`` is robot 0's
        self.hindsights = list(hindsight)
        if len(self.hindsights) != self.num_envs:
            raise ValueError(
                f"hindsight: need one recorder per robot ({self.num_envs}), "
                f"got {len(self.hindsights)}"
            )
        self.hindsight = self.hindsights[0]
        #: n-step returns (``agent.n_step`` > 1), or None: each step stored as it comes
        self.nstep = nstep
        if nstep is not None and (nstep.num_envs != self.num_envs or buffer.discount is None):
            raise ValueError(
                "agent.n_step: needs one queue per robot and a buffer that stores discounts"
            )
        self.validation, self.test = [], []
        if protocol_env is not None:
            dist, fixed = protocol_env.task_distribution, protocol_env.configured_task
            s = settings
            self.validation = episode_set(dist, fixed, s.eval_seed, s.eval_episodes, "validation")
            self.test = episode_set(dist, fixed, s.test_seed, s.test_episodes, "test")
        if settings.final_policy == "best" and not self.validation:
            raise ValueError(
                "trainer.final_policy: best selects on the validation set; "
                "set trainer.eval_episodes >= 1"
            )
        self.finished = False  # the final evaluation, HParams and checkpoint are written
        self.stop_requested = 0  # a signal number: checkpoint and stop at the end of this step

    # -- state ---------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bit-for-bit: nets, optimisers, buffer, RNGs, env."""
        return {
            "format": CHECKPOINT_FORMAT,
            "num_envs": self.num_envs,
            "step": self.step,
            "update_carry": self.update_carry,
            "episode": self.episode,
            "episode_return": self.episode_return.copy(),
            "episode_terms": {k: v.copy() for k, v in self.episode_terms.items()},
            "last_episode": dict(self.last_episode),
            "last_eval": dict(self.last_eval),
            "last_path": self.last_path.copy(),
            "evaluations": list(self.evaluations),
            "learner_stats": dict(self.learner_stats),
            "obs": self.obs.copy(),
            "wall_time": self.wall_time,
            "best": self.best,
            "test_rows": list(self.test_rows),
            "finished": self.finished,
            "agent": self.agent.state_dict(),
            "buffer": self.buffer.state_dict(),
            "hindsight": self.hindsight.state_dict(),
            **({"nstep": self.nstep.state_dict()} if self.nstep is not None else {}),
            **(
                {"robot_hindsight": [h.state_dict() for h in self.hindsights[1:]]}
                if self.num_envs > 1
                else {}
            ),
            "noise": self.noise.state_dict(),
            "env": self.env.get_state(),
            "rng": {
                "numpy": self.rng.bit_generator.state,
                "torch": torch.get_rng_state(),
                "python": random.getstate(),
            },
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = self.num_envs
        if int(state.get("num_envs", 1)) != n:
            raise ValueError(f"env.num_envs: the checkpoint has {state['num_envs']}, this run {n}")
        self.step = int(state["step"])
        self.update_carry = int(state.get("update_carry", 0))
        self.episode = int(state["episode"])
        self.episode_return = np.asarray(state["episode_return"], dtype=float).reshape(n).copy()
        self.episode_terms = {
            k: np.asarray(v, dtype=float).reshape(n).copy()
            for k, v in state["episode_terms"].items()
        }
        self.last_episode = dict(state["last_episode"])
        self.last_eval = dict(state["last_eval"])
        self.last_path = np.asarray(state["last_path"], dtype=float)
        self.evaluations = list(state["evaluations"])
        self.learner_stats = dict(state["learner_stats"])
        self.obs = np.asarray(state["obs"], dtype=np.float32).reshape(n, -1).copy()
        self.wall_time = float(state["wall_time"])
        self.best = state.get("best")
        self.test_rows = list(state.get("test_rows", []))
        self.finished = bool(state["finished"])
        self.agent.load_state_dict(state["agent"])
        self.buffer.load_state_dict(state["buffer"])
        if "hindsight" in state:
            self.hindsight.load_state_dict(state["hindsight"])
        for h, h_state in zip(self.hindsights[1:], state.get("robot_hindsight", []), strict=True):
            h.load_state_dict(h_state)
        if self.nstep is not None:
            self.nstep.load_state_dict(state["nstep"])
        self.noise.load_state_dict(state["noise"])
        self.env.set_state(state["env"])
        self.rng.bit_generator.state = state["rng"]["numpy"]
        torch.set_rng_state(state["rng"]["torch"])
        random.setstate(state["rng"]["python"])

    def save(self, logger: RunLogger | None = None) -> None:
        """Write ``checkpoints/last.pt`` atomically, after flushing ``logger`` so that the
        event files hold every step the checkpoint covers. A state with non-finite network
        or optimiser values is refused: the previous checkpoint stays."""
        state = self.state_dict()
        bad = nonfinite_tensors(state["agent"])
        if bad:
            raise NonFiniteError(
                f"non-finite values in {', '.join(bad[:4])} at env step {self.step}; "
                f"not checkpointed, {self.kept_message()}"
            )
        if logger is not None:
            logger.flush()
        save_checkpoint(state, self.ckpt_path)

    def try_resume(self) -> bool:
        """Load ``checkpoints/last.pt`` if it exists; True if a run was resumed.

        Raises:
            CheckpointError: the file is unreadable or does not fit this run's config.
        """
        if not self.ckpt_path.exists():
            return False
        state = load_checkpoint(self.ckpt_path)
        if state["format"] != CHECKPOINT_FORMAT:
            raise CheckpointError(
                f"checkpoint {self.ckpt_path}: format {state['format']}, "
                f"this version reads {CHECKPOINT_FORMAT}"
            )
        try:
            self.load_state_dict(state)
        except (KeyError, RuntimeError, ValueError, TypeError) as exc:
            first = (str(exc).strip().splitlines() or [""])[0]
            raise CheckpointError(
                f"checkpoint {self.ckpt_path}: does not fit this run's config "
                f"({type(exc).__name__}: {first})"
            ) from exc
        return True

    @property
    def purge_step(self) -> int:
        """TensorBoard ``purge_step`` for this process's writer: events of earlier writers at
        or after it are hidden. A resumed run redoes the steps after its checkpoint; a fresh
        run hides everything an earlier attempt in the same directory logged."""
        return self.step + 1 if self.step > 0 else 0

    def kept_message(self) -> str:
        """Which checkpoint survives a failure (for error messages)."""
        if self.ckpt_path.exists():
            return f"last good checkpoint kept: {self.ckpt_path}"
        return "no checkpoint written yet"

    # -- the step core: what every training loop (single, population) does per env step ----
    #
    # One vector step of N robots (N = 1: a single env): select_action -> env_step -> record
    # -> (learning_due: learn) -> end_episode per robot that ended -> after_step.

    def robot_env(self, robot: int = 0) -> OmniPoseEnv:
        """Robot ``robot``'s scalar env: the training env itself, or the vector env's robot
        (its task, layout and RNG; a vector env does not step its pose)."""
        if isinstance(self.env, OmniPoseVectorEnv):
            return self.env.robots[robot]
        return self.env

    def begin(self) -> None:
        """Before the first step of :meth:`train` (or of a population's loop): a fresh run's
        first reset; a run continued below ``total_steps`` is not finished any more."""
        if self.step == 0:
            obs, _ = self.env.reset(seed=self.seed)
            self.obs = obs if self.vector else obs[None]
            self.noise.reset()
        if self.step < self.s.total_steps:
            self.finished = False

    def select_action(self) -> np.ndarray:
        """The exploring actions (N, act_dim) float32: uniform before ``learning_starts``,
        then greedy (one forward pass on the (N, obs_dim) batch) + each robot's noise,
        clipped to [-1, 1]; a stochastic agent's (SAC) own samples instead."""
        shape = (self.num_envs, self.act_dim)
        if self.step < self.s.learning_starts:
            return self.rng.uniform(-1.0, 1.0, size=shape).astype(np.float32)
        if self.agent.stochastic:
            return self.agent.sample_batch(self.obs).astype(np.float32, copy=False)
        action = self.agent.act_batch(self.obs) + self.noise.sample_batch(self.rng, shape[0])
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def env_step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every robot with ``actions`` (N, act_dim): next observations (N, obs_dim),
        rewards, terminated, truncated (N,), and the env's info (a vector env's arrays, or
        the single env's own info). An ended robot's observation is its real last one: the
        vector env runs in ``NEXT_STEP`` autoreset mode and :meth:`end_episode` resets the
        robot before the next step, so no step is spent on an automatic reset."""
        if isinstance(self.env, OmniPoseVectorEnv):
            return self.env.step(actions)
        obs, reward, terminated, truncated, info = self.env.step(actions[0])
        return obs[None], np.array([reward]), np.array([terminated]), np.array([truncated]), info

    def robot_info(self, info: dict[str, Any], robot: int) -> dict[str, Any]:
        """Robot ``robot``'s entries of a step's ``info`` (what the step core reads)."""
        if not self.vector:
            return info
        return {k: info[k][robot] for k in ROBOT_INFO_KEYS}

    def record(
        self,
        actions: np.ndarray,
        step: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]],
    ) -> list[tuple[int, dict[str, Any]]]:
        """Store one vector step's N transitions (:meth:`env_step`'s result for ``actions``)
        and count them; returns (robot, its info) for each robot whose episode ended (call
        :meth:`end_episode` for each after learning), in robot order."""
        next_obs, rewards, terminated, truncated, info = step
        ended = terminated | truncated
        # Only a real termination masks the bootstrap; truncation is stored as non-terminal.
        if self.nstep is None:
            self.buffer.add_batch(self.obs, actions, rewards, next_obs, terminated)
        else:
            ready = self.nstep.push(self.obs, actions, rewards, next_obs, terminated, ended)
            if ready is not None:
                self.buffer.add_batch(*ready)
        if self.hindsight.goals:  # no call per step when relabelling is off
            for i, h in enumerate(self.hindsights):
                h.record(actions[i], self.robot_info(info, i))
        self.obs = next_obs
        n = self.num_envs
        self.step += n
        self.noise.schedule.on_step(n)
        self.episode_return += rewards
        terms = self.episode_terms
        for name, value in info["reward_terms"].items():
            if name not in terms:
                terms[name] = np.zeros(n)
            terms[name] += value
        if not ended.any():
            return []
        return [(i, self.robot_info(info, i)) for i in np.flatnonzero(ended).tolist()]

    def learning_due(self) -> bool:
        return self.step > self.s.learning_starts and len(self.buffer) >= self.s.batch_size

    def due(self, interval: int) -> bool:
        """Whether the vector step just taken (N env steps, ending at ``step``) reached a
        multiple of ``interval`` (N = 1: ``step % interval == 0``)."""
        return interval > 0 and self.step // interval > (self.step - self.num_envs) // interval

    def updates_due(self) -> int:
        """The learner updates this vector step owes: ``updates_per_step`` per env step, the
        fraction left over carried (in exact integers) to the next learning step."""
        total = self.update_carry + self.num_envs * self._ratio.numerator
        count, self.update_carry = divmod(total, self._ratio.denominator)
        return count

    def learn(self) -> None:
        """:meth:`updates_due` updates on minibatches drawn with the trainer's RNG."""
        try:
            for _ in range(self.updates_due()):
                self.learner_stats = self.agent.update(
                    self.buffer.sample(self.s.batch_size, self.rng)
                )
        except NonFiniteError as exc:
            raise NonFiniteError(
                f"{exc} at env step {self.step}; {self.kept_message()} "
                "(try a smaller agent.critic_lr / agent.actor_lr or set agent.grad_clip)"
            ) from exc

    def after_step(
        self,
        logger: RunLogger,
        sps: float,
        started: float,
        save: Callable[[], None] | None = None,
    ) -> None:
        """What is due after a step: training scalars (``sps``: env steps/s since the last
        log), an evaluation, a checkpoint (``save``, default :meth:`save`; ``started``: the
        ``perf_counter`` the wall time counts from). None at ``total_steps``: the final
        evaluation and checkpoint follow."""
        if self.due(self.s.log_interval):
            logger.scalars({f"losses/{k}": v for k, v in self.learner_stats.items()}, self.step)
            logger.scalars(
                {"charts/sps": sps, "charts/noise_sigma": self.noise.schedule.sigma}, self.step
            )
        if self.step >= self.s.total_steps:
            return
        if self.due(self.s.eval_interval):
            self.evaluate(logger)
        if self.due(self.s.checkpoint_interval):
            self.wall_time = time.perf_counter() - started
            if save is None:
                self.save(logger)
            else:
                save()

    # -- loop ----------------------------------------------------------------------------

    def train(self, logger: RunLogger) -> dict[str, Any]:
        """Run until ``total_steps``; returns the final greedy evaluation's metrics.

        A run resumed from its final checkpoint is not evaluated again: its final
        evaluation is already logged and kept in the checkpoint.
        """
        self.begin()
        start = time.perf_counter() - self.wall_time
        bar = tqdm(
            total=self.s.total_steps,
            initial=min(self.step, self.s.total_steps),
            disable=not self.s.progress,
            unit="step",
            dynamic_ncols=True,
            mininterval=1.0,
        )
        rate = StepRate(self.step)
        while self.step < self.s.total_steps:
            actions = self.select_action()
            ended = self.record(actions, self.env_step(actions))
            if self.learning_due():
                self.learn()
            for robot, info in ended:
                self.end_episode(logger, info, robot)
            log_due = self.due(self.s.log_interval)
            sps = rate.tick(self.step) if log_due else 0.0
            self.after_step(logger, sps, start)
            if log_due:
                bar.set_postfix(self._postfix(sps), refresh=False)
            bar.update(self.num_envs)
            if self.stop_requested:
                self.wall_time = time.perf_counter() - start
                self.save(logger)
                raise TrainingInterrupted(self.stop_requested, self.step, str(self.ckpt_path))
        bar.close()
        if self.finished:
            return dict(self.last_eval)
        final = self.final_evaluation(logger)
        self.wall_time = time.perf_counter() - start
        return final

    def finish(self, logger: RunLogger, config: dict[str, Any], metrics: dict[str, float]) -> None:
        """HParams (``config`` against the final ``metrics``) and the final checkpoint; a run
        resumed from its final checkpoint has both already."""
        if self.finished:
            return
        logger.hparams(config, metrics, self.step)
        self.finished = True
        self.save(logger)

    def _postfix(self, sps: float) -> dict[str, str]:
        post = {"sps": f"{sps:.0f}"}
        if self.last_episode:
            post["ret"] = f"{self.last_episode['return']:.0f}"
        if self.last_eval:
            post["pos_err"] = f"{self.last_eval['final_position_error']:.3f}"
            post["ori_err"] = f"{self.last_eval['orientation_error_deg']:.1f}"
        return post

    def end_episode(self, logger: RunLogger, info: dict[str, Any], robot: int = 0) -> None:
        """Robot ``robot``'s episode ended (``info``: its entries of the last step's info):
        store its relabelled transitions (``agent.her``), log the episode, advance the noise
        schedule, reset that robot."""
        self.hindsights[robot].relabel(self.buffer, self.rng)
        self.episode += 1
        if isinstance(self.env, OmniPoseVectorEnv):
            length = float(self.env.steps[robot])
        else:
            length = float(self.env.path.shape[0] - 1)
        self.last_episode = {
            "return": float(self.episode_return[robot]),
            "length": length,
            "final_position_error": float(info["distance"]),
            "orientation_error_deg": abs(float(info["orientation_error_deg"])),
            "collision": float(info["collision"]),
            "out_of_map": float(info["out_of_map"]),
        }
        logger.scalars({f"train/{k}": v for k, v in self.last_episode.items()}, self.step)
        terms = self.episode_terms
        logger.scalars({f"reward/{k}": float(v[robot]) for k, v in terms.items()}, self.step)
        self.noise.schedule.on_episode_end()
        self.noise.reset(robot)
        self.episode_return[robot] = 0.0
        for value in terms.values():
            value[robot] = 0.0
        if isinstance(self.env, OmniPoseVectorEnv):
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[robot] = True
            self.obs, _ = self.env.reset(options={"reset_mask": mask})
        else:
            obs, _ = self.env.reset()
            self.obs = obs[None]

    def evaluate(self, logger: RunLogger) -> dict[str, Any]:
        """The paper's greedy episode on ``eval_env`` (deterministic env and policy: one
        episode), and the validation set (``val_*``). Touches neither the training env nor
        any RNG."""
        result: EpisodeResult = run_episode(self.eval_env, self.agent.act, self._paper_task)
        metrics = dict(result.metrics)
        metrics.update(self._protocol("val", self.agent.act, self.validation)[0])
        if "target" in self.s.candidate_actors:
            target = actor_policy(self.agent.actor_target)
            metrics.update(self._protocol("target_val", target, self.validation)[0])
        with torch.no_grad():
            obs = torch.as_tensor(
                self.eval_env.state_def.observe(
                    self.eval_env.start.tolist(), self.eval_env.target.tolist()
                )
            )
            q0 = float(self.agent.critic(obs[None], self.agent.actor(obs[None]))[0, 0])
        if not math.isfinite(q0):
            raise NonFiniteError(
                f"non-finite Q value at env step {self.step}: {q0}; {self.kept_message()}"
            )
        metrics["q_start"] = q0
        numeric = {k: float(v) for k, v in metrics.items() if isinstance(v, bool | int | float)}
        logger.scalars({f"eval/{k}": v for k, v in numeric.items()}, self.step)
        logger.scalars({f"eval_reward/{k}": v for k, v in result.reward_terms.items()}, self.step)
        if self.s.eval_images:
            fig = episode_figure(
                self.eval_env.world,
                self.eval_env.start,
                self.eval_env.target,
                self.eval_env.d0,
                result.path,
                title=f"step {self.step}: pos err {metrics['final_position_error']:.3f} m, "
                f"ori err {metrics['orientation_error_deg']:.1f} deg",
            )
            logger.figure("eval/trajectory", fig, self.step)
        self.last_eval = metrics
        self.last_path = result.path
        self.evaluations.append({"step": self.step, **numeric})
        self._remember_if_best(metrics)
        return metrics

    @property
    def _paper_task(self) -> dict[str, Any]:
        """``reset`` options of the paper's episode: the configured task, whatever the
        distribution (a randomized one would draw from the eval env's unseeded RNG)."""
        return {"task": self.eval_env.configured_task}

    def _protocol(
        self, prefix: str, policy: Policy, tasks: list[Any]
    ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """``policy`` on ``tasks``: the summary as ``<prefix>_<key>`` and the episode rows."""
        if not tasks or self.protocol_env is None:
            return {}, []
        summary, rows = run_set(self.protocol_env, policy, tasks, self.s.tolerance)
        return {f"{prefix}_{k}": summary[k] for k in SUMMARY_KEYS}, rows

    def _best_candidate(self, metrics: dict[str, Any]) -> dict[str, Any] | None:
        """The candidate actor (``trainer.candidate_actors``) with the best validation score in
        this evaluation's ``metrics`` (ties: online before target), as ``{step, score, actor,
        source}`` with a copy of its weights; None if none was validated."""
        best: tuple[float, str] | None = None
        for source in self.s.candidate_actors:
            prefix = "val_" if source == "online" else f"{source}_val_"
            if f"{prefix}within_goal_rate" in metrics:
                score = validation_score({k: metrics[f"{prefix}{k}"] for k in SUMMARY_KEYS})
            elif source == "online":  # a trainer built without a protocol env (loop tests)
                score = selection_score(metrics)
            else:
                continue
            if best is None or score < best[0]:
                best = (score, source)
        if best is None:
            return None
        net = self.agent.actor if best[1] == "online" else self.agent.actor_target
        actor = {k: v.detach().clone() for k, v in net.state_dict().items()}
        return {"step": self.step, "score": best[0], "actor": actor, "source": best[1]}

    def _remember_if_best(self, metrics: dict[str, Any]) -> None:
        """``final_policy=best``: keep this evaluation's best candidate actor if it beats every
        earlier one (ties keep the earlier)."""
        if self.s.final_policy != "best":
            return
        candidate = self._best_candidate(metrics)
        if candidate is not None and (self.best is None or candidate["score"] < self.best["score"]):
            self.best = candidate

    def _shipped(self, last: dict[str, Any]) -> dict[str, Any] | None:
        """The policy to ship if it is not the last online actor: the best validated one
        (``final_policy=best``), or the last evaluation's best candidate when ``final_policy=
        last`` has candidates besides the online actor. None: the last online actor."""
        if self.s.final_policy == "best":
            return self.best
        if self.s.candidate_actors == ("online",):
            return None
        chosen = self._best_candidate(last)
        return None if chosen is None or chosen["source"] == "online" else chosen

    def final_evaluation(self, logger: RunLogger) -> dict[str, Any]:
        """The evaluation at ``total_steps``, then the test set (``test_*``) of the shipped
        policy. With ``final_policy=best`` the shipped policy is the best validated one, with
        ``last`` the last evaluation's best candidate actor (the online one by default): a
        shipped policy other than the last online actor has its paper episode and test set
        returned (``selected_step`` and ``selected_actor`` say which), the last online
        actor's kept as ``last_<key>`` and ``last_test_*``. With the target actor a candidate,
        its last test set is ``last_target_test_*``."""
        last = self.evaluate(logger)
        # the actor module, as omniexp.evaluate drives it: the same kernels on every CPU
        # (agent.act runs the manual backend's, which may round differently)
        last_test, last_rows = self._protocol("test", actor_policy(self.agent.actor), self.test)
        if "target" in self.s.candidate_actors:
            target_test = self._protocol("test", actor_policy(self.agent.actor_target), self.test)
            last.update({f"last_target_{k}": v for k, v in target_test[0].items()})
        shipped = self._shipped(last)
        if shipped is None:
            last.update(last_test)
            logger.scalars(_test_tags(last_test), self.step)
            self.last_eval, self.test_rows = last, last_rows
            return last
        actor = copy.deepcopy(self.agent.actor)
        actor.load_state_dict(shipped["actor"])
        policy = actor_policy(actor)
        result = run_episode(self.eval_env, policy, self._paper_task)
        metrics: dict[str, Any] = dict(result.metrics)
        metrics["q_start"] = last["q_start"]
        metrics["selected_step"] = int(shipped["step"])
        metrics["selected_actor"] = str(shipped.get("source", "online"))
        metrics.update({k: v for k, v in last.items() if k.startswith("last_target_")})
        metrics.update({f"last_{k}": last[k] for k in LAST_KEYS})
        test, self.test_rows = self._protocol("test", policy, self.test)
        metrics.update(test)
        metrics.update({f"last_{k}": v for k, v in last_test.items()})
        numeric = _numeric(metrics)
        logger.scalars({f"selected/{k}": v for k, v in numeric.items()}, self.step)
        logger.scalars(_test_tags(test), self.step)
        self.last_eval = metrics
        self.last_path = result.path
        return metrics

    def write_evaluations(self, path: str | Path) -> None:
        """All greedy evaluations so far as JSON lines; the shipped policy's test episodes,
        one row each, beside them in ``test_episodes.jsonl``."""
        path = Path(path)
        write_jsonl(path, self.evaluations)
        if self.test_rows:
            write_jsonl(path.with_name("test_episodes.jsonl"), self.test_rows)


class StepRate:
    """Env steps per second between successive :meth:`tick` calls (``charts/sps``)."""

    def __init__(self, step: int) -> None:
        self.step, self.time = step, time.perf_counter()

    def tick(self, step: int) -> float:
        now = time.perf_counter()
        rate = (step - self.step) / max(now - self.time, 1e-9)
        self.step, self.time = step, now
        return rate


def _numeric(metrics: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in metrics.items() if isinstance(v, bool | int | float)}


def _test_tags(test: dict[str, Any]) -> dict[str, float]:
    """``test_<key>`` metrics as TensorBoard ``test/<key>`` scalars."""
    return {f"test/{k.removeprefix('test_')}": v for k, v in _numeric(test).items()}
