"""The population's training loop: every member does ``Trainer.train``'s step, in lockstep.

Per env step: one batched forward for all members' greedy actions, each member's own noise
and env step (its own RNG, buffer and env, in the order ``Trainer.train`` uses them), one
batched learner update for all members, then each member's episode end, logs, evaluations and
checkpoints through its own :class:`~omniexp.train.trainer.Trainer`'s step core (``record``,
``end_episode``, ``after_step``) and logger: only acting and learning are batched here. A
member whose numbers blow up fails alone (its status.json says why); the others go on.

Timing: every member advances one step per population step, so each member's ``wall_time``,
``charts/sps`` and ``steps_per_second`` are the population's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from functools import partial
from typing import Any

import numpy as np

from omniexp.agents.ddpg import NonFiniteError
from omniexp.population.learner import PopulationTD3
from omniexp.population.member import Member
from omniexp.train.trainer import StepRate, TrainerSettings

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
        self.learner = PopulationTD3(
            [m.trainer.agent for m in self.members], [m.torch_rng for m in self.members]
        )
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
        """Every member's action (K, act_dim) float32, computed as ``Trainer.select_action``
        computes it (the same RNG draws; greedy + noise, clipped, in float64, then float32:
        elementwise, so all members at once give the same numbers); an inactive member's is
        zero (its weights may be NaN: it stays still, it no longer counts)."""
        act_dim = self.learner.act_dim
        out = np.zeros((len(self.members), act_dim), dtype=np.float32)
        if self.step < self.s.learning_starts:
            for i, m in active:
                out[i] = m.trainer.rng.uniform(-1.0, 1.0, size=act_dim).astype(np.float32)
            return out
        greedy = self.learner.act(np.stack([m.trainer.obs[0] for m in self.members]))
        noise = np.zeros((len(self.members), act_dim))
        for i, m in active:
            noise[i] = m.trainer.noise.sample(m.trainer.rng)
        noisy = np.clip(greedy + noise, -1.0, 1.0).astype(np.float32)
        rows = [i for i, _ in active]
        out[rows] = noisy[rows]
        return out

    def _learn(self, active: list[tuple[int, Member]]) -> None:
        """The updates this step owes (``Trainer.updates_due``, the same for every member:
        they share the settings and step in lockstep), batched, on every active member's own
        minibatch; a failed member's row learns on an active member's rows (its numbers are no
        longer used)."""
        is_active = {i for i, _ in active}
        buffers = [m.trainer.buffer if i in is_active else None for i, m in enumerate(self.members)]
        rngs = [m.trainer.rng for m in self.members]
        batch = self.s.batch_size
        owed = [m.trainer.updates_due() for _, m in active]  # each member's carry advances
        updates = owed[0]
        for _ in range(updates):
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
                        f"{st} at env step {self.step}; {m.trainer.kept_message()} (try a smaller "
                        "agent.critic_lr / agent.actor_lr or set agent.grad_clip)"
                    )
                )
                buffers[i] = None

    def train(self) -> list[dict[str, Any] | None]:
        """Run until ``total_steps`` (continuing if called again after raising it); returns
        each member's final greedy evaluation, ``None`` for a failed member."""
        for m in self.members:
            m.trainer.begin()
        start = time.perf_counter() - self.members[0].trainer.wall_time
        rate = StepRate(self.step)
        s = self.s
        while self.step < s.total_steps:
            active = self._active()
            if not active:
                break
            actions = self._actions(active)
            ends: dict[int, list[tuple[int, dict[str, Any]]]] = {}
            for i, m in active:
                step = self._guard(m, m.trainer.env_step, actions[i : i + 1])
                if step is None:
                    continue
                ended = m.trainer.record(actions[i : i + 1], step)
                if ended:
                    ends[i] = ended
            self.step += 1
            active = self._active()
            if active and active[0][1].trainer.learning_due():
                self._learn(active)
            for i, m in self._active():
                for robot, info in ends.get(i, []):
                    self._guard(m, m.trainer.end_episode, m.logger, info, robot)
            log_due = s.log_interval > 0 and self.step % s.log_interval == 0
            sps = rate.tick(self.step) if log_due else 0.0
            for _, m in self._active():
                self._guard(m, m.trainer.after_step, m.logger, sps, start, partial(self._save, m))
        finals: list[dict[str, Any] | None] = [None] * len(self.members)
        for i, m in self._active():
            finals[i] = self._guard(m, m.trainer.final_evaluation, m.logger)
        wall = time.perf_counter() - start
        for m in self.members:
            m.trainer.wall_time = wall
        return finals

    @staticmethod
    def _save(m: Member) -> None:
        with m.own_rng():
            m.trainer.save(m.logger)
