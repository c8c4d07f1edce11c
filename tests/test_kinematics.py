"""Kinematics (Eq. 1, 2, 7) on hand-checked cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from omniexp.sim.angles import wrap_angle
from omniexp.sim.kinematics import (
    Kinematics,
    forward_matrix,
    integrate_body_velocity,
    inverse_jacobian,
)

R, L = 0.04, 0.125
ALPHAS = np.deg2rad([0.0, 120.0, 240.0])


def test_paper_matrix_is_eq1_as_printed() -> None:
    m = forward_matrix(R, L, ALPHAS, "paper")
    expected = (R / 3) * np.array(
        [
            [0.0, math.sin(2 * math.pi / 3), math.sin(4 * math.pi / 3)],
            [-1.0, 0.5, 0.5],
            [-1 / L, -1 / L, -1 / L],
        ]
    )
    np.testing.assert_allclose(m, expected, atol=1e-15)


def test_paper_matrix_times_exact_inverse_is_half_translation() -> None:
    m = forward_matrix(R, L, ALPHAS, "paper")
    np.testing.assert_allclose(
        m @ inverse_jacobian(R, L, ALPHAS), np.diag([0.5, 0.5, 1.0]), atol=1e-12
    )


def test_exact_translation_rows_carry_two_r_over_three() -> None:
    m = forward_matrix(R, L, ALPHAS, "exact")
    np.testing.assert_allclose(m[:2], 2 * forward_matrix(R, L, ALPHAS, "paper")[:2], atol=1e-12)
    np.testing.assert_allclose(m[2], forward_matrix(R, L, ALPHAS, "paper")[2], atol=1e-12)


@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_inverse_of_forward_is_identity(variant: str) -> None:
    kin = Kinematics(variant=variant)  # type: ignore[arg-type]
    wheels = np.random.default_rng(0).uniform(-5, 5, size=(100, 3))
    np.testing.assert_allclose(kin.inverse(kin.forward(wheels)), wheels, atol=1e-9)


@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_equal_wheel_speeds_rotate_in_place(variant: str) -> None:
    kin = Kinematics(variant=variant)  # type: ignore[arg-type]
    vx, vy, omega = kin.forward(np.array([1.0, 1.0, 1.0]))
    assert abs(vx) < 1e-12 and abs(vy) < 1e-12
    assert omega == pytest.approx(-R / L)  # (R/3)(-1/L) * 3 wheels


@pytest.mark.parametrize("variant,scale", [("paper", 0.5), ("exact", 1.0)])
def test_translation_along_each_body_axis(variant: str, scale: float) -> None:
    kin = Kinematics(variant=variant)  # type: ignore[arg-type]
    j = inverse_jacobian(R, L, ALPHAS)
    for axis in range(2):
        body = np.zeros(3)
        body[axis] = 0.3
        out = kin.forward(j @ body)  # the exact wheel speeds for that velocity
        expected = np.zeros(3)
        expected[axis] = 0.3 * scale
        np.testing.assert_allclose(out, expected, atol=1e-12)


@pytest.mark.parametrize("theta", [0.0, math.pi / 2, math.pi, -math.pi / 4, 7.0])
def test_eq7_rotates_body_velocity_to_world(theta: float) -> None:
    pose = np.array([[1.0, 2.0, theta]])
    out = integrate_body_velocity(pose, np.array([[0.5, 0.2, 0.3]]), 0.1)[0]
    c, s = math.cos(theta), math.sin(theta)
    assert out[0] == pytest.approx(1.0 + (0.5 * c - 0.2 * s) * 0.1)
    assert out[1] == pytest.approx(2.0 + (0.5 * s + 0.2 * c) * 0.1)
    assert out[2] == pytest.approx(theta + 0.03)
    # Eq. 7 as printed: vx cos(t) + vy cos(t + pi/2), vx sin(t) + vy sin(t + pi/2)
    assert out[0] == pytest.approx(1.0 + 0.05 * c + 0.02 * math.cos(theta + math.pi / 2))
    assert out[1] == pytest.approx(2.0 + 0.05 * s + 0.02 * math.sin(theta + math.pi / 2))


def test_step_is_batched_and_clips_to_wheel_limit() -> None:
    kin = Kinematics()
    poses = np.zeros((1024, 3))
    wheels = np.full((1024, 3), 100.0)
    out = kin.step(poses, wheels, 0.1)
    assert out.shape == (1024, 3)
    np.testing.assert_allclose(out, kin.step(poses, np.full((1024, 3), kin.wheel_limit), 0.1))


def test_wrap_angle() -> None:
    np.testing.assert_allclose(
        wrap_angle(np.array([0.0, 3 * math.pi, -3 * math.pi / 2, 2 * math.pi])),
        [0.0, math.pi, math.pi / 2, 0.0],
        atol=1e-12,
    )


@pytest.mark.parametrize(
    "kwargs,key",
    [
        ({"wheel_radius": 0.0}, "wheel_radius"),
        ({"body_radius": -1.0}, "body_radius"),
        ({"wheel_limit": 0.0}, "wheel_limit"),
        ({"variant": "wrong"}, "variant"),
        ({"wheel_angles_deg": (0.0, 0.0, 0.0)}, "wheel_angles_deg"),
    ],
)
def test_bad_geometry_is_rejected(kwargs: dict, key: str) -> None:
    with pytest.raises(ValueError, match=key):
        Kinematics(**kwargs)
