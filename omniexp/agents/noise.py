"""Exploration noise (paper Table 3: N = 0.5 x 0.995^n).

The paper leaves open the unit of 0.5 and what n counts. Here the scale is in units of the
normalised action, i.e. a fraction of the action half-range (0.5 -> std 0.5 * 5 pi rad/s for
wheel speeds), and n counts finished training episodes by default (``decay_unit: episode``);
``decay_unit: step`` counts env steps instead. ``sigma_min`` floors the schedule.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class NoiseSchedule:
    """sigma(n) = max(sigma0 * decay**n, sigma_min), with n the episode or step count."""

    def __init__(
        self,
        sigma0: float = 0.5,
        decay: float = 0.995,
        decay_unit: str = "episode",
        sigma_min: float = 0.0,
    ) -> None:
        if not sigma0 >= 0:
            raise ValueError(f"agent.noise.sigma0: must be >= 0, got {sigma0}")
        if not 0 < decay <= 1:
            raise ValueError(f"agent.noise.decay: must be in (0, 1], got {decay}")
        if decay_unit not in ("episode", "step"):
            raise ValueError(f"agent.noise.decay_unit: must be episode or step, got {decay_unit!r}")
        if not sigma_min >= 0:
            raise ValueError(f"agent.noise.sigma_min: must be >= 0, got {sigma_min}")
        self.sigma0, self.decay, self.decay_unit, self.sigma_min = (
            sigma0,
            decay,
            decay_unit,
            sigma_min,
        )
        self.episodes = 0
        self.steps = 0

    @property
    def n(self) -> int:
        return self.episodes if self.decay_unit == "episode" else self.steps

    @property
    def sigma(self) -> float:
        return max(self.sigma0 * self.decay**self.n, self.sigma_min)

    def on_step(self, count: int = 1) -> None:
        """``count`` env steps taken (N robots: N)."""
        self.steps += count

    def on_episode_end(self) -> None:
        self.episodes += 1


class GaussianNoise:
    """Independent N(0, sigma^2) per action dimension, sigma from the schedule."""

    def __init__(self, act_dim: int, schedule: NoiseSchedule) -> None:
        self.act_dim = act_dim
        self.schedule = schedule

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return rng.normal(0.0, self.schedule.sigma, size=self.act_dim)

    def sample_batch(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Noise (n, act_dim) for n robots: the draws of n :meth:`sample` calls, robot by
        robot (one robot: :meth:`sample`'s numbers)."""
        return rng.normal(0.0, self.schedule.sigma, size=(n, self.act_dim))

    def set_robots(self, n: int) -> None:
        """Keep per-robot state for ``n`` robots (before the first sample)."""

    def reset(self, robot: int | None = None) -> None:
        """Called at episode start (of ``robot``, or of every robot); Gaussian noise keeps no
        state."""

    def state_dict(self) -> dict[str, Any]:
        return {"episodes": self.schedule.episodes, "steps": self.schedule.steps}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.schedule.episodes = int(state["episodes"])
        self.schedule.steps = int(state["steps"])


class OrnsteinUhlenbeckNoise(GaussianNoise):
    """Temporally correlated noise x += theta (mu - x) dt + sigma sqrt(dt) N(0, 1) (DDPG paper)."""

    def __init__(
        self, act_dim: int, schedule: NoiseSchedule, theta: float = 0.15, dt: float = 1.0
    ) -> None:
        super().__init__(act_dim, schedule)
        if not theta >= 0:
            raise ValueError(f"agent.noise.theta: must be >= 0, got {theta}")
        self.theta, self.dt = theta, dt
        self.x = np.zeros(act_dim)  # (act_dim,); (N, act_dim) after set_robots(N > 1)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        self.x = (
            self.x
            - self.theta * self.x * self.dt
            + self.schedule.sigma * np.sqrt(self.dt) * rng.normal(size=self.act_dim)
        )
        return self.x.copy()

    def sample_batch(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Each robot's own process, stepped at once (elementwise: one robot's numbers are
        :meth:`sample`'s)."""
        x = self.x.reshape(n, self.act_dim)
        x = (
            x
            - self.theta * x * self.dt
            + self.schedule.sigma * np.sqrt(self.dt) * rng.normal(size=(n, self.act_dim))
        )
        self.x = x.reshape(self.x.shape)
        return x.copy()

    def set_robots(self, n: int) -> None:
        self.x = np.zeros(self.act_dim) if n == 1 else np.zeros((n, self.act_dim))

    def reset(self, robot: int | None = None) -> None:
        if robot is None or self.x.ndim == 1:
            self.x = np.zeros(self.x.shape)
        else:
            self.x = self.x.copy()
            self.x[robot] = 0.0

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "x": self.x.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.x = np.asarray(state["x"], dtype=float).reshape(self.x.shape)


def make_noise(
    kind: str,
    act_dim: int,
    sigma0: float,
    decay: float,
    decay_unit: str,
    sigma_min: float,
    theta: float = 0.15,
) -> GaussianNoise:
    """Build the noise named ``kind`` (``gaussian`` or ``ou``)."""
    schedule = NoiseSchedule(sigma0, decay, decay_unit, sigma_min)
    if kind == "gaussian":
        return GaussianNoise(act_dim, schedule)
    if kind == "ou":
        return OrnsteinUhlenbeckNoise(act_dim, schedule, theta)
    raise ValueError(f"agent.noise.kind: unknown value {kind!r}; allowed: gaussian, ou")
