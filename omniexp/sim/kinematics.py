"""Kinematics of a 3-wheeled omnidirectional robot (paper Eq. 1, 2 and 7).

All functions are pure numpy and vectorised over a leading batch axis: a pose array has
shape ``(N, 3)`` holding ``(x [m], y [m], theta [rad])``, a wheel-speed array ``(N, 3)`` in
rad/s, a body-velocity array ``(N, 3)`` holding ``(v_x [m/s], v_y [m/s], omega [rad/s])``
in the robot frame.

Physical defaults (the paper gives none): a Festo Robotino has wheel radius R = 0.040 m and
body radius L = 0.125 m; wheels at alpha = 0, 120, 240 deg; the wheel limit of +-5 pi rad/s is
the actor's output range in the paper's Table 1; dt = 0.1 s.

Two forward models are offered:

``paper``
    Eq. 1 exactly as printed, ``M = R/3 [[sin a], [-cos a], [-1/L]]``.
``exact``
    the pseudo-inverse of the inverse kinematics of the same geometry. For 120 deg spacing
    its translation rows carry ``2R/3`` instead of ``R/3`` (the rotation row agrees), so
    ``M_paper @ J = diag(0.5, 0.5, 1)`` where ``J`` is the exact inverse kinematics.

Either way the inverse kinematics (Eq. 2) is ``M^-1`` of the chosen forward model, so the
controller and the simulator are always consistent.

:meth:`Kinematics.step` is the one batched code path for N robots. The single-robot env step
uses :meth:`Kinematics.step_one`, the same arithmetic on Python floats (numpy's per-call
overhead dominates at N = 1); a test checks both agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

Variant = Literal["paper", "exact"]

DEFAULT_WHEEL_RADIUS = 0.040  # m, Festo Robotino
DEFAULT_BODY_RADIUS = 0.125  # m, Festo Robotino
DEFAULT_WHEEL_ANGLES_DEG = (0.0, 120.0, 240.0)
DEFAULT_WHEEL_LIMIT = 5.0 * np.pi  # rad/s, paper Table 1 (actor output 5 pi tanh)
DEFAULT_DT = 0.1  # s


def inverse_jacobian(wheel_radius: float, body_radius: float, alphas: np.ndarray) -> np.ndarray:
    """Exact inverse kinematics J, shape (3, 3): wheel speeds = J @ (v_x, v_y, omega).

    Wheel i rolls along its drive direction (cos a_i, sin a_i) with the sign convention of
    Eq. 1: ``R w_i = sin(a_i) v_x - cos(a_i) v_y - L omega``.
    """
    rows = np.stack([np.sin(alphas), -np.cos(alphas), -body_radius * np.ones_like(alphas)], axis=1)
    return rows / wheel_radius


def forward_matrix(
    wheel_radius: float, body_radius: float, alphas: np.ndarray, variant: Variant = "paper"
) -> np.ndarray:
    """Forward matrix M, shape (3, 3): (v_x, v_y, omega) = M @ wheel speeds.

    ``paper`` is Eq. 1 as printed; ``exact`` is ``pinv`` of :func:`inverse_jacobian`.
    """
    if variant == "paper":
        return (wheel_radius / 3.0) * np.stack(
            [np.sin(alphas), -np.cos(alphas), -np.ones_like(alphas) / body_radius], axis=0
        )
    if variant == "exact":
        return np.linalg.pinv(inverse_jacobian(wheel_radius, body_radius, alphas))
    raise ValueError(f"env.kinematics.variant: unknown value {variant!r}; allowed: paper, exact")


@dataclass(frozen=True)
class Kinematics:
    """Forward / inverse kinematics and the world update for one robot geometry.

    Args:
        wheel_radius: R [m], > 0.
        body_radius: L [m], centre to wheel, > 0.
        wheel_angles_deg: placement angles alpha_1..3 [deg].
        variant: ``paper`` (Eq. 1 as printed) or ``exact``.
        wheel_limit: max |wheel speed| [rad/s], > 0.
    """

    wheel_radius: float = DEFAULT_WHEEL_RADIUS
    body_radius: float = DEFAULT_BODY_RADIUS
    wheel_angles_deg: tuple[float, float, float] = DEFAULT_WHEEL_ANGLES_DEG
    variant: Variant = "paper"
    wheel_limit: float = DEFAULT_WHEEL_LIMIT

    def __post_init__(self) -> None:
        for key, value in (
            ("wheel_radius", self.wheel_radius),
            ("body_radius", self.body_radius),
            ("wheel_limit", self.wheel_limit),
        ):
            if not value > 0:
                raise ValueError(f"env.kinematics.{key}: must be > 0, got {value}")
        if len(self.wheel_angles_deg) != 3:
            raise ValueError(
                f"env.kinematics.wheel_angles_deg: need 3 angles, got {list(self.wheel_angles_deg)}"
            )
        object.__setattr__(self, "wheel_angles_deg", tuple(float(a) for a in self.wheel_angles_deg))
        matrix = forward_matrix(self.wheel_radius, self.body_radius, self.alphas, self.variant)
        if abs(np.linalg.det(matrix)) < 1e-12:
            raise ValueError(
                f"env.kinematics.wheel_angles_deg: {list(self.wheel_angles_deg)} gives a "
                "singular forward matrix; place the wheels at distinct angles"
            )
        inverse = np.linalg.inv(matrix)
        object.__setattr__(self, "_m", matrix)
        object.__setattr__(self, "_m_inv", inverse)
        # the same matrices as nested float tuples, for the scalar single-robot path
        object.__setattr__(self, "_m_rows", tuple(tuple(map(float, row)) for row in matrix))
        object.__setattr__(self, "_m_inv_rows", tuple(tuple(map(float, row)) for row in inverse))

    @property
    def alphas(self) -> np.ndarray:
        """Wheel placement angles [rad], shape (3,)."""
        return np.deg2rad(np.asarray(self.wheel_angles_deg, dtype=float))

    @property
    def matrix(self) -> np.ndarray:
        """Forward matrix M, shape (3, 3)."""
        return self._m  # type: ignore[attr-defined]

    @property
    def inverse_matrix(self) -> np.ndarray:
        """Inverse kinematics M^-1 (Eq. 2), shape (3, 3)."""
        return self._m_inv  # type: ignore[attr-defined]

    def forward(self, wheel_speeds: np.ndarray) -> np.ndarray:
        """Body velocity (v_x, v_y, omega), shape (..., 3), from wheel speeds (..., 3) [rad/s]."""
        return np.asarray(wheel_speeds) @ self.matrix.T

    def inverse(self, body_velocity: np.ndarray) -> np.ndarray:
        """Wheel speeds [rad/s], shape (..., 3), from body velocity (..., 3) (Eq. 2)."""
        return np.asarray(body_velocity) @ self.inverse_matrix.T

    def max_step_length(self, dt: float) -> float:
        """Upper bound [m] on the translation in one step of ``dt`` s at the wheel limit."""
        return float(np.abs(self.matrix[:2]).sum(axis=1).max() * self.wheel_limit * dt * np.sqrt(2))

    def step(self, pose: np.ndarray, wheel_speeds: np.ndarray, dt: float) -> np.ndarray:
        """World update of Eq. 7 for a batch: new pose, shape (N, 3) (theta not wrapped).

        Wheel speeds are clipped to the wheel limit. The body velocity is rotated to the
        world frame by the current theta, then x, y and theta advance by ``dt`` seconds.
        """
        clipped = np.clip(wheel_speeds, -self.wheel_limit, self.wheel_limit)
        return integrate_body_velocity(pose, self.forward(clipped), dt)

    def inverse_one(self, vx: float, vy: float, omega: float) -> tuple[float, float, float]:
        """:meth:`inverse` for one robot on floats: wheel speeds [rad/s] for a body velocity."""
        (a, b, c), (d, e, f), (g, h, i) = self._m_inv_rows  # type: ignore[attr-defined]
        return (
            a * vx + b * vy + c * omega,
            d * vx + e * vy + f * omega,
            g * vx + h * vy + i * omega,
        )

    def fraction_within_limit(self, wheels: tuple[float, float, float]) -> np.ndarray:
        """Wheel speeds [rad/s] as fractions of the limit, shape (3,): all three scaled by one
        factor where one exceeds the limit, which keeps the body velocity's direction."""
        limit = self.wheel_limit
        peak = max(abs(w) for w in wheels)
        scale = limit / peak if peak > limit else 1.0
        return np.array([w * scale / limit for w in wheels])

    def step_one(
        self, pose: tuple[float, float, float], wheels: tuple[float, float, float], dt: float
    ) -> tuple[float, float, float]:
        """:meth:`step` for one robot on floats: new (x, y, theta) from wheel speeds [rad/s]."""
        lim = self.wheel_limit
        w1, w2, w3 = wheels
        w1 = lim if w1 > lim else -lim if w1 < -lim else w1
        w2 = lim if w2 > lim else -lim if w2 < -lim else w2
        w3 = lim if w3 > lim else -lim if w3 < -lim else w3
        (a, b, c), (d, e, f), (g, h, i) = self._m_rows  # type: ignore[attr-defined]
        vx = a * w1 + b * w2 + c * w3
        vy = d * w1 + e * w2 + f * w3
        omega = g * w1 + h * w2 + i * w3
        x, y, theta = pose
        cos, sin = math.cos(theta), math.sin(theta)
        return (x + (vx * cos - vy * sin) * dt, y + (vx * sin + vy * cos) * dt, theta + omega * dt)

    def inverse_batch(self, velocity: np.ndarray) -> np.ndarray:
        """:meth:`inverse_one` for N robots: wheel speeds (N, 3) [rad/s] from body velocities
        (N, 3), the same sums in the same order (``@`` may reorder them)."""
        (a, b, c), (d, e, f), (g, h, i) = self._m_inv_rows  # type: ignore[attr-defined]
        vx, vy, omega = velocity[:, 0], velocity[:, 1], velocity[:, 2]
        return np.stack(
            [a * vx + b * vy + c * omega, d * vx + e * vy + f * omega, g * vx + h * vy + i * omega],
            axis=1,
        )

    def step_batch(self, pose: np.ndarray, wheels: np.ndarray, dt: float) -> np.ndarray:
        """:meth:`step_one` for N robots: new poses (N, 3) from poses (N, 3) and wheel speeds
        (N, 3) [rad/s], the float operations of :meth:`step_one` in its order, so each robot's
        pose equals its scalar step's bit for bit (:meth:`step` uses ``@``, which may not)."""
        lim = self.wheel_limit
        w = np.clip(wheels, -lim, lim)
        w1, w2, w3 = w[:, 0], w[:, 1], w[:, 2]
        (a, b, c), (d, e, f), (g, h, i) = self._m_rows  # type: ignore[attr-defined]
        vx = a * w1 + b * w2 + c * w3
        vy = d * w1 + e * w2 + f * w3
        omega = g * w1 + h * w2 + i * w3
        theta = pose[:, 2]
        cos, sin = np.cos(theta), np.sin(theta)
        out = np.empty((len(pose), 3))
        out[:, 0] = pose[:, 0] + (vx * cos - vy * sin) * dt
        out[:, 1] = pose[:, 1] + (vx * sin + vy * cos) * dt
        out[:, 2] = theta + omega * dt
        return out


def integrate_body_velocity(pose: np.ndarray, body_velocity: np.ndarray, dt: float) -> np.ndarray:
    """Eq. 7: advance poses (N, 3) by body-frame velocities (N, 3) for ``dt`` seconds."""
    theta = pose[..., 2]
    cos, sin = np.cos(theta), np.sin(theta)
    vx, vy, omega = body_velocity[..., 0], body_velocity[..., 1], body_velocity[..., 2]
    out = np.empty(np.broadcast_shapes(pose.shape, body_velocity.shape))
    out[..., 0] = pose[..., 0] + (vx * cos - vy * sin) * dt
    out[..., 1] = pose[..., 1] + (vx * sin + vy * cos) * dt
    out[..., 2] = theta + omega * dt
    return out
