"""A fixed-size FIFO replay buffer over numpy arrays (paper Table 3: |D| = 10000)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class Batch:
    """A minibatch of B transitions: obs (B, obs_dim), actions (B, act_dim), rewards (B,),
    next_obs (B, obs_dim), terminated (B,) as float 0/1; with n-step returns also each
    transition's bootstrap discount (B,) ``gamma^k`` (None: one step, the agent's gamma)."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    discount: np.ndarray | None = None


def row_width(obs_dim: int, act_dim: int, discounts: bool = False) -> int:
    """Floats per stored transition (:class:`ReplayBuffer`'s row)."""
    return 2 * obs_dim + act_dim + 2 + int(discounts)


class ReplayBuffer:
    """Ring buffer of transitions. Stores ``terminated`` only: a truncated transition is an
    ordinary one whose next state is bootstrapped. ``discounts``: also store each
    transition's bootstrap discount (n-step returns, :mod:`omniexp.train.nstep`)."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, discounts: bool = False) -> None:
        if capacity < 1:
            raise ValueError(f"agent.buffer_size: must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        # One row per transition, [obs, action, reward, next_obs, terminated(, discount)]: a
        # sample reads B rows (a cache line or two each), not B scattered entries of five
        # arrays. The per-field arrays are views of it.
        self.rows = np.zeros((capacity, row_width(obs_dim, act_dim, discounts)), dtype=np.float32)
        widths = [0, obs_dim, act_dim, 1, obs_dim, 1] + ([1] if discounts else [])
        fields = np.cumsum(widths)
        self._fields = [slice(int(a), int(b)) for a, b in itertools.pairwise(fields)]
        obs, actions, rewards, next_obs, terminated = (self.rows[:, f] for f in self._fields[:5])
        self.obs, self.actions, self.next_obs = obs, actions, next_obs
        self.rewards, self.terminated = rewards[:, 0], terminated[:, 0]
        #: (capacity,) each transition's gamma^k, or None (one-step returns)
        self.discount = self.rows[:, self._fields[5]][:, 0] if discounts else None
        self.position = 0
        self.size = 0

    def _check_discount(self, discount: Any) -> None:
        if (discount is None) != (self.discount is None):
            raise ValueError(
                "replay buffer: a discount per transition is stored exactly when agent.n_step > 1"
            )

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        discount: float | None = None,
    ) -> None:
        """Store one transition, overwriting the oldest when full (``discount``: its
        gamma^k, exactly when the buffer stores discounts)."""
        self._check_discount(discount)
        i = self.position
        self.obs[i] = obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = float(terminated)
        if self.discount is not None:
            self.discount[i] = discount
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def add_batch(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        discount: np.ndarray | None = None,
    ) -> None:
        """Store N transitions (leading axis N, in that order), as N calls of :meth:`add`
        store them."""
        self._check_discount(discount)
        n = len(rewards)
        start = 0
        if n > self.capacity:  # only the last ``capacity`` would survive
            start = n - self.capacity
        while start < n:
            i = self.position
            k = min(n - start, self.capacity - i)
            rows = slice(i, i + k)
            src = slice(start, start + k)
            self.obs[rows] = obs[src]
            self.actions[rows] = actions[src]
            self.rewards[rows] = rewards[src]
            self.next_obs[rows] = next_obs[src]
            self.terminated[rows] = terminated[src]
            if self.discount is not None:
                self.discount[rows] = discount[src]  # type: ignore[index]
            self.position = (i + k) % self.capacity
            self.size = min(self.size + k, self.capacity)
            start += k

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """Uniform sample of ``batch_size`` stored transitions (with replacement)."""
        idx = rng.integers(0, self.size, size=batch_size)
        rows = self.rows.take(idx, 0)  # = rows[idx], with less overhead per call
        obs, actions, rewards, next_obs, terminated = (rows[:, f] for f in self._fields[:5])
        # The networks' inputs as contiguous arrays; the others are views of ``rows`` (only
        # copied or used elementwise: the same numbers whatever their strides).
        discount = None if self.discount is None else rows[:, self._fields[5]][:, 0]
        return Batch(
            obs.copy(), actions, rewards[:, 0], next_obs.copy(), terminated[:, 0], discount
        )

    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {
            "obs": self.obs[:n].copy(),
            "actions": self.actions[:n].copy(),
            "rewards": self.rewards[:n].copy(),
            "next_obs": self.next_obs[:n].copy(),
            "terminated": self.terminated[:n].copy(),
            **({} if self.discount is None else {"discount": self.discount[:n].copy()}),
            "position": self.position,
            "size": self.size,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = int(state["size"])
        if n > self.capacity:
            raise ValueError(
                f"checkpoint: replay buffer holds {n} > agent.buffer_size={self.capacity}"
            )
        if ("discount" in state) != (self.discount is not None):
            raise ValueError(
                "checkpoint: its replay buffer "
                f"{'stores' if 'discount' in state else 'does not store'} n-step discounts, "
                "this run's agent.n_step does not match"
            )
        keys = ("obs", "actions", "rewards", "next_obs", "terminated")
        for key in (*keys, "discount") if self.discount is not None else keys:
            getattr(self, key)[:n] = state[key]
        self.position = int(state["position"])
        self.size = n
