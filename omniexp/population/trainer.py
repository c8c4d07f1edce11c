"""The population's training loop: every member does ``Trainer.train``'s step, in lockstep.

Per env step: one batched forward for all members' greedy actions, each member's own noise
and env step (its own RNG, buffer and env, in the order ``Trainer.train`` uses them), one
batched learner update for all members, then each member's episode ends, logs, evaluations and
checkpoints through its own :class:`~omniexp.train.trainer.Trainer` and logger. A member whose
numbers blow up fails alone (its status.json says why); the others go on.

Timing: every member advances one step per population step, so each member's ``wall_time``,
``charts/sps`` and ``steps_per_second`` are the population's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from omniexp.agents.ddpg import NonFiniteError
from omniexp.population.learner import PopulationDDPG
from omniexp.population.member import Member
from omniexp.train.trainer import TrainerSettings

#: Loop settings every member must share (they step and learn in lockstep).
LOCKSTEP = (
    "total_steps",
    "learning_starts",
    "batch_size",
    "updates_per_step",
    "eval_interval",
    "checkpoint_interval",
    "log_interval",
)


def _settings(members: Sequence[Member]) -> TrainerSettings:
    s = members[0].trainer.s
    for m in members:
        for key in LOCKSTEP:
            if getattr(m.trainer.s, key) != getattr(s, key):
                raise ValueError(f"population: members differ in trainer setting {key}")
        if m.trainer.step != 0:
            raise ValueError("population: members must start from step 0 (no resume)")
    return s


class PopulationTrainer:
    """Trains ``members`` together; :meth:`train` returns each member's final metrics
    (``None`` for a member that failed)."""

    def __init__(self, members: Sequence[Member]) -> None:
        self.members = list(members)
        self.s = _settings(self.members)  # members[0]'s; every member's must stay equal
        self.learner = PopulationDDPG([m.trainer.agent for m in self.members])
        self.step = 0

    def _active(self) -> list[tuple[int, Member]]:
        return [(i, m) for i, m in enumerate(self.members) if m.active]

    def _guard(self, m: Member, fn: Any, *args: Any) -> Any:
        """Run ``fn(*args)`` for member ``m``; an exception fails the member only."""
        try:
            return fn(*args)
        except Exception as exc:
            m.fail(exc)
            return None

    def _actions(self, active: list[tuple[int, Member]]) -> np.ndarray:
        """Every member's action (K, act_dim) float32, computed as ``Trainer._select_action``
        computes it (the same RNG draws; greedy + noise, clipped, in float64, then float32:
        elementwise, so all members at once give the same numbers); an inactive member's is
        zero (its weights may be NaN: it stays still, it no longer counts)."""
        act_dim = self.learner.act_dim
        out = np.zeros((len(self.members), act_dim), dtype=np.float32)
        if self.step < self.s.learning_starts:
            for i, m in active:
                out[i] = m.trainer.rng.uniform(-1.0, 1.0, size=act_dim).astype(np.float32)
            return out
        greedy = self.learner.act(np.stack([m.trainer.obs for m in self.members]))
        noise = np.zeros((len(self.members), act_dim))
        for i, m in active:
            noise[i] = m.trainer.noise.sample(m.trainer.rng)
        noisy = np.clip(greedy + noise, -1.0, 1.0).astype(np.float32)
        rows = [i for i, _ in active]
        out[rows] = noisy[rows]
        return out

    def _learn(self, active: list[tuple[int, Member]]) -> None:
        """``updates_per_step`` batched updates on every active member's own minibatch; a
        failed member's row learns on an active member's rows (its numbers are no longer
        used)."""
        is_active = {i for i, _ in active}
        buffers = [m.trainer.buffer if i in is_active else None for i, m in enumerate(self.members)]
        rngs = [m.trainer.rng for m in self.members]
        batch = self.s.batch_size
        for _ in range(self.s.updates_per_step):
            self.learner.sample(buffers, rngs, batch)
            stats = self.learner.update_sampled(batch)
            for i, m in active:
                if not m.active:  # failed at an earlier update of this step
                    continue
                st = stats[i]
                if all(math.isfinite(v) for v in st.values()):
                    m.trainer.learner_stats = st
                    continue
                m.fail(
                    NonFiniteError(
                        f"non-finite learner statistics at update {self.learner.updates}: "
                        f"{st} at env step {self.step}; {m.trainer._kept()} (try a smaller "
                        "agent.critic_lr / agent.actor_lr or set agent.grad_clip)"
                    )
                )
                buffers[i] = None

    def train(self) -> list[dict[str, Any] | None]:
        """Run until ``total_steps`` (continuing if called again after raising it); returns
        each member's final greedy evaluation, ``None`` for a failed member."""
        if self.step == 0:
            for m in self.members:
                t = m.trainer
                t.obs, _ = t.env.reset(seed=t.seed)
                t.noise.reset()
        for m in self.members:
            m.trainer.finished = False
        start = time.perf_counter() - self.members[0].trainer.wall_time
        steps_at_log, time_at_log = self.step, start
        s = self.s
        while self.step < s.total_steps:
            active = self._active()
            if not active:
                break
            actions = self._actions(active)
            ends: dict[int, dict[str, Any]] = {}
            for i, m in active:
                t = m.trainer
                step = self._guard(m, t.env.step, actions[i])
                if step is None:
                    continue
                next_obs, reward, terminated, truncated, info = step
                t.buffer.add(t.obs, actions[i], reward, next_obs, terminated)
                t.obs = next_obs
                t.step += 1
                t.noise.schedule.on_step()
                t.episode_return += reward
                for name, value in info["reward_terms"].items():
                    t.episode_terms[name] = t.episode_terms.get(name, 0.0) + value
                if terminated or truncated:
                    ends[i] = info
            self.step += 1
            active = self._active()
            if (
                active
                and self.step > s.learning_starts
                and len(active[0][1].trainer.buffer) >= s.batch_size
            ):
                self._learn(active)
            for i, m in self._active():
                if i in ends:
                    self._guard(m, m.trainer._end_episode, m.logger, ends[i])
            if s.log_interval > 0 and self.step % s.log_interval == 0:
                now = time.perf_counter()
                sps = (self.step - steps_at_log) / max(now - time_at_log, 1e-9)
                steps_at_log, time_at_log = self.step, now
                for _, m in self._active():
                    self._guard(m, self._log, m, sps)
            due_eval = s.eval_interval > 0 and self.step % s.eval_interval == 0
            if due_eval and self.step < s.total_steps:
                for _, m in self._active():
                    self._guard(m, m.trainer.evaluate, m.logger)
            due_ckpt = s.checkpoint_interval > 0 and self.step % s.checkpoint_interval == 0
            if due_ckpt and self.step < s.total_steps:
                for _, m in self._active():
                    m.trainer.wall_time = time.perf_counter() - start
                    self._guard(m, self._save, m)
        finals: list[dict[str, Any] | None] = [None] * len(self.members)
        for i, m in self._active():
            finals[i] = self._guard(m, m.trainer.final_evaluation, m.logger)
        wall = time.perf_counter() - start
        for m in self.members:
            m.trainer.wall_time = wall
        return finals

    @staticmethod
    def _log(m: Member, sps: float) -> None:
        t = m.trainer
        m.logger.scalars({f"losses/{k}": v for k, v in t.learner_stats.items()}, t.step)
        m.logger.scalars({"charts/sps": sps, "charts/noise_sigma": t.noise.schedule.sigma}, t.step)

    @staticmethod
    def _save(m: Member) -> None:
        with m.own_rng():
            m.trainer.save(m.logger)
