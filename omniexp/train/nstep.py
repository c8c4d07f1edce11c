"""n-step returns (Sutton and Barto 2018, section 7.1; as in Rainbow, D4PG and SB3's
``n_steps`` replay): each stored transition carries ``R = r_t + gamma r_{t+1} + ... +
gamma^(k-1) r_{t+k-1}``, the observation ``k`` steps later and that state's bootstrap
discount ``gamma^k``, with ``k = n`` or fewer where the episode ended first.

A terminated episode's last transitions keep ``terminated = 1`` (no bootstrap); a truncated
one's bootstrap from the real last observation with ``gamma^k``. The critic target is then
``y = R + gamma^k (1 - terminated) Q'(s_{t+k}, mu'(s_{t+k}))``. The returns are off-policy
(the exploring actions of steps t+1 .. t+k-1, uncorrected), as in the agents named above.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np


class Transitions(NamedTuple):
    """M stored transitions: obs (M, obs_dim), actions (M, act_dim), returns (M,) float32,
    next_obs (M, obs_dim), terminated (M,) 0/1, discount (M,) float32 ``gamma^k``."""

    obs: np.ndarray
    actions: np.ndarray
    returns: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    discount: np.ndarray


def discounted_return(rewards: np.ndarray, gamma: float) -> float:
    """sum_i gamma^i rewards[i] (float64), the first reward undiscounted."""
    return float(np.sum(np.asarray(rewards, dtype=float) * gamma ** np.arange(len(rewards))))


class NStepReturns:
    """Holds each robot's last (up to ``n - 1``) steps and emits their n-step transitions.

    Args:
        n: steps per return (>= 1; 1 stores each step as it comes).
        gamma: the agent's discount.
        num_envs: robots stepped together (each its own queue).
    """

    def __init__(self, n: int, gamma: float, num_envs: int = 1) -> None:
        if int(n) != n or n < 1:
            raise ValueError(f"agent.n_step: must be an integer >= 1, got {n}")
        self.n, self.gamma, self.num_envs = int(n), float(gamma), int(num_envs)
        # per robot: the pending steps (obs, action, reward), oldest first
        self.pending: list[list[tuple[np.ndarray, np.ndarray, float]]] = [
            [] for _ in range(self.num_envs)
        ]

    def push(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        ended: np.ndarray,
    ) -> Transitions | None:
        """One vector step of N robots (leading axis N; ``ended`` = terminated or truncated):
        the transitions that are complete now, in robot order and, per robot, in time
        order; None if there are none. A robot whose episode ended emits all it holds."""
        rows: list[tuple[np.ndarray, np.ndarray, float, np.ndarray, float, float]] = []
        for i in range(self.num_envs):
            queue = self.pending[i]
            queue.append((np.array(obs[i]), np.array(actions[i]), float(rewards[i])))
            if ended[i]:
                done = float(terminated[i])
                while queue:
                    rows.append(self._row(queue, next_obs[i], done))
                    queue.pop(0)
            elif len(queue) == self.n:
                rows.append(self._row(queue, next_obs[i], 0.0))
                queue.pop(0)
        if not rows:
            return None
        o, a, r, no, t, d = zip(*rows, strict=True)
        return Transitions(
            np.stack(o),
            np.stack(a),
            np.array(r, dtype=np.float32),
            np.stack(no),
            np.array(t, dtype=np.float32),
            np.array(d, dtype=np.float32),
        )

    def _row(
        self, queue: list[tuple[np.ndarray, np.ndarray, float]], next_obs: np.ndarray, done: float
    ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, float, float]:
        """The oldest pending step's transition, bootstrapping from ``next_obs``."""
        ret = discounted_return(np.array([r for _, _, r in queue]), self.gamma)
        return queue[0][0], queue[0][1], ret, np.array(next_obs), done, self.gamma ** len(queue)

    def state_dict(self) -> dict[str, Any]:
        return {
            "pending": [[(o.copy(), a.copy(), r) for o, a, r in queue] for queue in self.pending]
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pending = state["pending"]
        if len(pending) != self.num_envs:
            raise ValueError(
                f"agent.n_step: the checkpoint holds {len(pending)} robots' steps, "
                f"this run {self.num_envs}"
            )
        self.pending = [
            [(np.asarray(o), np.asarray(a), float(r)) for o, a, r in queue] for queue in pending
        ]
