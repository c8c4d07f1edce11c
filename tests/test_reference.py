"""The classical reference controller reaches the target pose on the paper's maps."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import omniexp  # noqa: F401  (registers the env id)
from omniexp.controllers.reference import ReferenceController, reference_terminations, run_reference
from omniexp.env.actions import Heading
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.terminations import OnCollision, OnOutOfMap
from omniexp.sim.kinematics import Kinematics

VARIANTS = ["paper", "exact"]


def safety_rules() -> dict:
    return {"collision": OnCollision(), "out_of_map": OnOutOfMap()}


@pytest.mark.parametrize("variant", VARIANTS)
def test_reaches_pose_on_obstacle_free_map(variant: str) -> None:
    env = OmniPoseEnv(
        kinematics=Kinematics(variant=variant),  # type: ignore[arg-type]
        obstacles=[],
        terminations=reference_terminations(),
    )
    m = run_reference(env).metrics
    assert m["termination"] == "pose_reached"
    assert m["final_position_error"] < 0.01
    assert m["orientation_error_deg"] < 1.0
    assert not m["collision"] and not m["out_of_map"]


@pytest.mark.parametrize("variant", VARIANTS)
def test_error_vanishes_with_the_step_limit_only(variant: str) -> None:
    env = OmniPoseEnv(
        kinematics=Kinematics(variant=variant),  # type: ignore[arg-type]
        obstacle_count=0,
        terminations=safety_rules(),
    )
    m = run_reference(env).metrics
    assert m["termination"] == "truncated"
    assert m["final_position_error"] < 1e-6
    assert m["orientation_error_deg"] < 1e-4


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("layout_seed", range(5))
def test_reaches_pose_around_default_obstacles(variant: str, layout_seed: int) -> None:
    env = OmniPoseEnv(
        kinematics=Kinematics(variant=variant),  # type: ignore[arg-type]
        layout_seed=layout_seed,
        terminations=safety_rules(),
    )
    assert len(env.world.obstacles) == 4
    result = run_reference(env)
    m = result.metrics
    assert not m["collision"] and not m["out_of_map"]
    assert m["final_position_error"] < 0.01
    assert m["orientation_error_deg"] < 1.0
    clearance = env.world.obstacle_clearance(result.path[:, :2])
    assert clearance.min() > 0.05  # kept a margin, did not graze


def test_actions_are_normalised_and_saturate_uniformly() -> None:
    env = OmniPoseEnv(obstacles=[])
    env.reset()
    controller = ReferenceController(env)
    action = controller(env.observe())
    assert action.shape == (3,) and action.dtype == np.float32
    # far from the target the wheels saturate: the largest is at the limit exactly
    assert np.abs(action).max() == pytest.approx(1.0, abs=1e-6)
    # uniform scaling keeps the direction of the desired body velocity
    vx, vy = controller.velocity()
    theta = env.pose[2]
    c, s = np.cos(theta), np.sin(theta)
    desired = np.array(
        [c * vx + s * vy, -s * vx + c * vy, controller.k_orientation * (env.target[2] - theta)]
    )
    body = env.kinematics.forward(action * env.kinematics.wheel_limit)
    np.testing.assert_allclose(body / np.linalg.norm(body), desired / np.linalg.norm(desired))


def test_reads_the_pose_through_a_wrapper() -> None:
    env = gym.make("omniexp/OmniPose-v0", obstacles=[], terminations=reference_terminations())
    m = run_reference(env).metrics
    assert m["final_position_error"] < 0.01


def test_repulsion_pushes_away_from_a_close_obstacle() -> None:
    env = OmniPoseEnv(obstacles=[[3.0, 2.0, 0.5]], start=(2.3, 2.0, 0.0), target=(2.0, 8.0, 0.0))
    env.reset()
    vx, _ = ReferenceController(env).velocity()
    free = OmniPoseEnv(obstacles=[], start=(2.3, 2.0, 0.0), target=(2.0, 8.0, 0.0))
    free.reset()
    vx_free, _ = ReferenceController(free).velocity()
    assert vx < vx_free - 0.1  # the obstacle on the +x side pushes toward -x


@pytest.mark.parametrize(
    "kwargs,key",
    [({"k_position": 0.0}, "k_position"), ({"influence": -1.0}, "influence")],
)
def test_bad_gains_are_rejected(kwargs: dict, key: str) -> None:
    with pytest.raises(ValueError, match=f"reference.{key}"):
        ReferenceController(OmniPoseEnv(obstacles=[]), **kwargs)


def test_needs_the_wheel_speed_action() -> None:
    with pytest.raises(ValueError, match="action"):
        ReferenceController(OmniPoseEnv(obstacles=[], action=Heading()))


def test_with_the_paper_rules_it_runs_to_the_step_limit() -> None:
    # documented in the module: inside d0 its distance only falls, so distance_increase
    # never fires and the episode is truncated (the in-region bonus accrues until then)
    m = run_reference(OmniPoseEnv(layout_seed=0)).metrics
    assert m["termination"] == "truncated" and m["episode_length"] == 500
    assert m["final_position_error"] < 0.01 and m["orientation_error_deg"] < 1.0


def test_drives_the_same_path_through_a_power_wheel_map() -> None:
    """With ``action.power=3`` the controller inverts the map: the wheels, and so the path,
    are those of the paper's linear map (to rounding)."""
    from omniexp.env.actions import WheelSpeeds

    paths = []
    for power in (1.0, 3.0):
        env = OmniPoseEnv(
            layout_seed=2, action=WheelSpeeds(power=power), terminations=safety_rules()
        )
        paths.append(run_reference(env).path)
    assert paths[0].shape == paths[1].shape
    np.testing.assert_allclose(paths[1], paths[0], atol=1e-5)
