"""omniexp.export: the exported policy (TorchScript, ONNX) acts as the run's actor on raw states."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_trainer import compose_tiny, run_tiny

from omniexp.build import make_env
from omniexp.evaluate import load_actor
from omniexp.export import main, sidecar_path

#: (overrides, policies) of the two tiny runs: a normalised state with a best policy, and an
#: unnormalised obstacle-sensing state (final_policy=last).
RUNS = {
    "normalized": ("state.normalize=true", "trainer.final_policy=best"),
    "raw": ("state=goal_obstacles", "state.normalize=false"),
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = {}
    for name, overrides in RUNS.items():
        out[name] = tmp_path_factory.mktemp(name)
        run_tiny(out[name], *overrides)
    return out


def recorded(run_dir: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Raw states (T, dim) [world units] and the env's observations (T, dim) of an evaluation
    episode of the run's last actor, then of random poses and targets on and off the map
    (off-map entries are clipped)."""
    cfg = compose_tiny(*RUNS[name])
    env = make_env(cfg, evaluation=True)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    actor = load_actor(run_dir, cfg, obs_dim, act_dim, "last")
    states, observations = [], []
    obs, _ = env.reset(seed=0)
    for _ in range(int(cfg.env.max_episode_steps)):
        states.append(env.state_def.raw(env.pose, env.target))
        observations.append(obs)
        with torch.no_grad():
            action = actor(torch.as_tensor(obs)[None])[0].numpy()
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    rng = np.random.default_rng(0)
    for _ in range(50):
        pose = rng.uniform([-4, -4, -10], [14, 14, 10])
        target = rng.uniform([0, 0, -4], [10, 10, 4])
        states.append(env.state_def.raw(pose, target))
        observations.append(env.state_def.observe(pose, target))
    return np.array(states), np.array(observations, dtype=np.float32)


def actions(run_dir: Path, name: str, which: str, observations: np.ndarray) -> np.ndarray:
    cfg = compose_tiny(*RUNS[name])
    env = make_env(cfg, evaluation=True)
    dims = env.observation_space.shape[0], env.action_space.shape[0]
    with torch.no_grad():
        return load_actor(run_dir, cfg, *dims, which)(torch.as_tensor(observations)).numpy()


def test_the_raw_state_maps_to_the_observation(runs: dict[str, Path]) -> None:
    for name, run_dir in runs.items():
        cfg = compose_tiny(*RUNS[name])
        offset, scale, low, high = make_env(cfg, evaluation=True).state_def.affine()
        states, observations = recorded(run_dir, name)
        mapped = np.clip((states - offset) / scale, low, high).astype(np.float32)
        np.testing.assert_array_equal(mapped, observations)


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
@pytest.mark.parametrize(
    ("name", "which"), [("normalized", "best"), ("normalized", "last"), ("raw", "last")]
)
def test_torchscript_gives_the_actors_actions(
    runs: dict[str, Path], name: str, which: str, tmp_path: Path
) -> None:
    out = tmp_path / "policy.pt"
    assert (
        main([str(runs[name]), "--policy", which, "--format", "torchscript", "--out", str(out)])
        == 0
    )
    states, observations = recorded(runs[name], name)
    module = torch.jit.load(str(out))
    with torch.no_grad():
        got = module(torch.as_tensor(states)).numpy()
        got32 = module(torch.as_tensor(states, dtype=torch.float32)).numpy()
    want = actions(runs[name], name, which, observations)
    assert got.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    assert np.abs(got32 - want).max() < 1e-3  # float32 states: rounding of positions only
    meta = json.loads(sidecar_path(out).read_text())
    cfg = compose_tiny(*RUNS[name])
    state_def = make_env(cfg, evaluation=True).state_def
    assert meta["policy"] == which and meta["format"] == "torchscript"
    assert meta["state"]["names"] == list(state_def.names)
    assert [e["name"] for e in meta["input"]["entries"]] == list(state_def.names)
    assert all(e["unit"] != "?" for e in meta["input"]["entries"])
    assert meta["state"]["normalize"] is (name == "normalized")
    assert meta["wheel_limit_rad_s"] == pytest.approx(5 * np.pi)
    assert meta["action"]["scale_to_wheel_speeds"] == pytest.approx(5 * np.pi)
    assert meta["dt_s"] == pytest.approx(float(cfg.env.dt))
    assert meta["run"]["code_version"]
    assert Path(meta["run"]["config"]).is_file()


@pytest.mark.parametrize(("name", "which"), [("normalized", "best"), ("raw", "last")])
def test_onnx_gives_the_actors_actions(
    runs: dict[str, Path], name: str, which: str, tmp_path: Path
) -> None:
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    out = tmp_path / "policy.onnx"
    assert main([str(runs[name]), "--policy", which, "--format", "onnx", "--out", str(out)]) == 0
    states, observations = recorded(runs[name], name)
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    (got,) = session.run(["action"], {"state": states})
    want = actions(runs[name], name, which, observations)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    assert json.loads(sidecar_path(out).read_text())["format"] == "onnx"


def test_the_default_output_is_in_the_run_folder(runs: dict[str, Path]) -> None:
    assert main([str(runs["normalized"]), "--format", "torchscript"]) == 0
    out = runs["normalized"] / "export" / "policy_best.pt"  # the run's shipped policy
    assert out.is_file() and sidecar_path(out).is_file()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{missing}", "--format", "torchscript"], "no such run folder"),
        (["{raw}", "--policy", "best", "--format", "torchscript"], "no best policy"),
        (["{raw}", "--format", "savedmodel"], "--format: must be one of torchscript, onnx"),
        (["{raw}", "--policy", "worst", "--format", "onnx"], "--policy: must be one of"),
        (["{raw}", "--policy", "last", "--format", "actors"], "--policy: not used with"),
    ],
)
def test_bad_requests_fail_with_one_line(
    runs: dict[str, Path],
    args: list[str],
    message: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    paths = {"missing": str(tmp_path / "nope"), "raw": str(runs["raw"])}
    argv = [a.format(**paths) for a in args] + ["--out", str(tmp_path / "p")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err
    assert not (tmp_path / "p").exists()
