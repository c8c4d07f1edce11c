"""A fixed-size FIFO replay buffer over numpy arrays (paper Table 3: |D| = 10000)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class Batch:
    """A minibatch of B transitions: obs (B, obs_dim), actions (B, act_dim), rewards (B,),
    next_obs (B, obs_dim), terminated (B,) as float 0/1."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray


class ReplayBuffer:
    """Ring buffer of transitions. Stores ``terminated`` only: a truncated transition is an
    ordinary one whose next state is bootstrapped."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int) -> None:
        if capacity < 1:
            raise ValueError(f"agent.buffer_size: must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        # One row per transition, [obs, action, reward, next_obs, terminated]: a sample reads
        # B rows (a cache line or two each), not B scattered entries of five arrays. The
        # per-field arrays are views of it.
        self.rows = np.zeros((capacity, 2 * obs_dim + act_dim + 2), dtype=np.float32)
        fields = np.cumsum([0, obs_dim, act_dim, 1, obs_dim, 1])
        self._fields = [slice(int(a), int(b)) for a, b in itertools.pairwise(fields)]
        obs, actions, rewards, next_obs, terminated = (self.rows[:, f] for f in self._fields)
        self.obs, self.actions, self.next_obs = obs, actions, next_obs
        self.rewards, self.terminated = rewards[:, 0], terminated[:, 0]
        self.position = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
    ) -> None:
        """Store one transition, overwriting the oldest when full."""
        i = self.position
        self.obs[i] = obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = float(terminated)
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def add_batch(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
    ) -> None:
        """Store N transitions (leading axis N, in that order), as N calls of :meth:`add`
        store them."""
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
            self.position = (i + k) % self.capacity
            self.size = min(self.size + k, self.capacity)
            start += k

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """Uniform sample of ``batch_size`` stored transitions (with replacement)."""
        idx = rng.integers(0, self.size, size=batch_size)
        rows = self.rows.take(idx, 0)  # = rows[idx], with less overhead per call
        obs, actions, rewards, next_obs, terminated = (rows[:, f] for f in self._fields)
        # The networks' inputs as contiguous arrays; the others are views of ``rows`` (only
        # copied or used elementwise: the same numbers whatever their strides).
        return Batch(obs.copy(), actions, rewards[:, 0], next_obs.copy(), terminated[:, 0])

    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {
            "obs": self.obs[:n].copy(),
            "actions": self.actions[:n].copy(),
            "rewards": self.rewards[:n].copy(),
            "next_obs": self.next_obs[:n].copy(),
            "terminated": self.terminated[:n].copy(),
            "position": self.position,
            "size": self.size,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = int(state["size"])
        if n > self.capacity:
            raise ValueError(
                f"checkpoint: replay buffer holds {n} > agent.buffer_size={self.capacity}"
            )
        for key in ("obs", "actions", "rewards", "next_obs", "terminated"):
            getattr(self, key)[:n] = state[key]
        self.position = int(state["position"])
        self.size = n
