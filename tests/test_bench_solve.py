"""benchmarks/bench_solve.py and the peer's validation: the first crossing of the target
rate, the ratio's kind, the peer's stops, and one tiny run of both sides."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from omegaconf import DictConfig

ROOT = Path(__file__).resolve().parents[1]
TINY_TASK = [
    "trainer.total_steps=1600",
    "trainer.eval_interval=800",
    "env.max_episode_steps=60",
    "trainer.eval_episodes=3",
    "trainer.test_episodes=2",
    "agent.learning_starts=200",
]


def _load(name: str) -> Any:
    sys.path.insert(0, str(ROOT / "benchmarks"))  # as when run as a script
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def bench() -> Any:
    return _load("bench_solve")


def _rows(*pairs: tuple[float, float]) -> list[dict[str, float]]:
    return [{"step": 1000 * (i + 1), "wall_time_s": t, "rate": r} for i, (t, r) in enumerate(pairs)]


def test_omniexp_rows_read_exact_rates_so_18_of_20_reaches_90_percent(
    bench: Any, tmp_path: Path
) -> None:
    """TensorBoard stores 18/20 as float32 0.89999998: the rates come from
    evaluations.jsonl, the seconds from the events, the best candidate per evaluation."""
    from torch.utils.tensorboard import SummaryWriter

    (tmp_path / "resolved_config.yaml").write_text(
        "trainer:\n  candidate_actors: [online, target]\n"
    )
    rows = [(1000, 0.85, 0.8), (2000, 0.8, 0.9)]
    with SummaryWriter(str(tmp_path / "tb")) as writer:
        for step, online, target in rows:
            writer.add_scalar("eval/val_within_goal_rate", online, step)
            writer.add_scalar("eval/target_val_within_goal_rate", target, step)
    lines = [
        {"step": s, "val_within_goal_rate": o, "target_val_within_goal_rate": t} for s, o, t in rows
    ]
    (tmp_path / "evaluations.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    got = bench.omniexp_rows(tmp_path)
    assert [(r["step"], r["rate"]) for r in got] == [(1000, 0.85), (2000, 0.9)]
    assert 0 <= got[0]["wall_time_s"] <= got[1]["wall_time_s"]
    assert bench.first_crossing(got, 0.9)["step"] == 2000


def test_the_first_crossing_is_the_first_row_at_the_target(bench: Any) -> None:
    rows = _rows((10, 0.5), (20, 0.9), (30, 0.95))
    assert bench.first_crossing(rows, 0.9)["step"] == 2000
    assert bench.first_crossing(rows, 0.96) is None


def test_the_ratio_says_whether_it_is_a_bound(bench: Any) -> None:
    fast = {"rows": _rows((10, 0.2), (20, 0.9)), "wall_time_s": 40.0}
    slow = {"rows": _rows((100, 0.5), (300, 0.92)), "wall_time_s": 300.0}
    never = {"rows": _rows((100, 0.1), (200, 0.2)), "wall_time_s": 250.0}
    both = bench.compare(fast, slow, 0.9)
    assert both["ratio_kind"] == "=" and both["sb3_over_omniexp_seconds"] == 15.0
    only_omniexp = bench.compare(fast, never, 0.9)
    assert only_omniexp["ratio_kind"] == ">"
    assert only_omniexp["sb3_over_omniexp_seconds"] == 250.0 / 20.0  # the peer's whole run
    only_peer = bench.compare(never, slow, 0.9)
    assert only_peer["ratio_kind"] == "<" and only_peer["sb3_over_omniexp_seconds"] == 1.2
    neither = bench.compare(never, never, 0.9)
    assert neither["ratio_kind"] == "none" and math.isnan(neither["sb3_over_omniexp_seconds"])


class _Model:
    num_timesteps = 0


@pytest.mark.parametrize(
    ("plan", "rates", "stopped", "calls"),
    [
        ({"interval": 2, "stop_at": 0.5}, [0.0, 0.6, 0.9], "rate", 4),
        ({"interval": 2, "stop_at": None}, [0.0, 0.6, 0.9], "budget", 6),
        ({"interval": 0, "max_minutes": 1e-9}, [], "time", 1),
    ],
)
def test_the_peer_validates_on_schedule_and_stops_as_told(
    compose_cfg: Callable[..., DictConfig],
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    plan: dict[str, Any],
    rates: list[float],
    stopped: str,
    calls: int,
) -> None:
    from omniexp.train import protocol

    peer = _load("peer_sb3")
    seen: list[int] = []

    def fake_run_set(env: Any, policy: Any, tasks: list, tol: Any) -> tuple[dict, list]:
        seen.append(len(tasks))
        rate = rates[len(seen) - 1]
        return {k: 0.0 for k in protocol.SUMMARY_KEYS} | {"within_goal_rate": rate}, []

    monkeypatch.setattr(protocol, "run_set", fake_run_set)
    cfg = compose_cfg("experiment=any_pose", "trainer.eval_episodes=5")
    callback = peer.validation_callback(cfg, tmp_path, peer.Validation(**plan))
    callback.model = _Model()
    callback._on_training_start()
    steps = 0
    for _ in range(6):
        steps += 1
        callback.model.num_timesteps = steps
        callback.num_timesteps = steps
        if not callback._on_step():
            break
    assert callback.stopped == stopped and steps == calls
    assert seen == [5] * (calls // 2)  # the run's 5 validation episodes, every 2 steps
    log = tmp_path / "evaluations.jsonl"
    rows = [json.loads(line) for line in log.read_text().splitlines()] if seen else []
    assert [r["step"] for r in rows] == list(range(2, calls + 1, 2))
    assert [r["val_within_goal_rate"] for r in rows] == rates[: len(rows)]


@pytest.mark.slow
def test_a_tiny_benchmark_runs_both_sides_on_the_same_schedule(bench: Any, tmp_path: Path) -> None:
    out = tmp_path / "solve.json"
    args = ["--tasks", "any_pose", "--target", "0.5", "--peer-max-minutes", "5"]
    args += ["--peer-net", "16,16", "--peer-batch", "16", "--keep", str(tmp_path / "runs")]
    result = bench.main([*args, "--out", str(out), *TINY_TASK])
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    task = result["tasks"]["any_pose"]
    for side in ("omniexp", "sb3"):
        assert [r["step"] for r in task[side]["rows"]] == [800, 1600], side
        times = [r["wall_time_s"] for r in task[side]["rows"]]
        assert 0 < times[0] < times[1] <= task[side]["wall_time_s"] + 1.0, side
        assert task[side]["env_steps"] == 1600
    assert task["sb3"]["stopped"] in ("budget", "rate")
    assert task["ratio_kind"] in ("=", ">", "<", "none")
    assert (tmp_path / "runs" / "any_pose_seed0" / "sb3" / "evaluations.jsonl").exists()


@pytest.mark.slow
def test_a_benchmark_left_unfinished_goes_on_where_it_stopped(bench: Any, tmp_path: Path) -> None:
    runs, out = tmp_path / "runs", tmp_path / "solve.json"
    args = ["--tasks", "any_pose", "--target", "1.0", "--peer-net", "16,16"]
    args += ["--peer-batch", "16", "--keep", str(runs), "--out", str(out)]
    # the peer stops by time at once, leaving a checkpoint short of its budget
    first = bench.main([*args, "--peer-max-minutes", "0.0001", *TINY_TASK])
    sb3 = first["tasks"]["any_pose"]["sb3"]
    assert sb3["stopped"] == "time" and sb3["env_steps"] < 1600 and sb3["parts"] == 1
    omniexp_metrics = runs / "any_pose_seed0" / "omniexp" / "metrics.json"
    written = omniexp_metrics.stat().st_mtime_ns
    again = bench.main([*args, "--peer-max-minutes", "5", "--resume", *TINY_TASK])
    task = again["tasks"]["any_pose"]
    # omniexp's finished run is read, not trained again; the peer ends its budget
    assert omniexp_metrics.stat().st_mtime_ns == written
    assert task["omniexp"] == first["tasks"]["any_pose"]["omniexp"]
    assert task["sb3"]["env_steps"] == 1600 and task["sb3"]["parts"] == 2
    assert task["sb3"]["wall_time_s"] > sb3["wall_time_s"]
    assert [r["step"] for r in task["sb3"]["rows"]] == [800, 1600]
    # a finished peer is read as it is
    third = bench.main([*args, "--peer-max-minutes", "5", "--resume", *TINY_TASK])
    assert third["tasks"]["any_pose"]["sb3"] == task["sb3"]


def test_resume_needs_the_kept_folder(bench: Any) -> None:
    with pytest.raises(SystemExit):
        bench.main(["--resume"])
