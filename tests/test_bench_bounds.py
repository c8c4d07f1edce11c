"""benchmarks/bench_bounds.py: the FLOP counts behind its bound rows, and one short run."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

from omniexp.agents.ddpg import DDPG, TD3

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(ROOT / "benchmarks"))  # as when run as a script
    spec = importlib.util.spec_from_file_location(
        "bench_bounds", ROOT / "benchmarks/bench_bounds.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_bounds"] = module
    spec.loader.exec_module(module)
    return module


def test_ddpg_update_flops_are_the_papers_21_mflop(bench) -> None:
    # actor 3-32-256-32-3: A = 16576, a1 = 96; critic 6-32-256-32-1: C = 16608, c1 = 192
    agent = DDPG(3, 3)
    assert bench.mlp_sizes(agent, "actor") == [3, 32, 256, 32, 3]
    assert bench.mlp_sizes(agent, "critic") == [6, 32, 256, 32, 1]
    assert bench.update_flops(agent, 64) == 2 * 64 * (4 * 16576 + 6 * 16608 - 96 - 192)


def test_td3_update_flops_count_twin_critics_and_the_policy_delay(bench) -> None:
    a, a1, c, c1 = 16576, 96, 16608, 192
    agent = TD3(3, 3, policy_delay=2)
    per_sample = a + 2 * c + 2 * (3 * c - c1) + (3 * a + 2 * c - a1) / 2
    assert bench.update_flops(agent, 128) == 2 * 128 * per_sample
    # the products timed for the bound are the ones counted: forward, weight and input grads
    shapes = bench.product_shapes([3, 32, 256, 32, 3], 64, backward=True)
    assert sum(m * k * n for m, k, n in shapes) == 64 * (3 * a - a1)


def test_a_short_run_writes_every_row(bench, tmp_path: Path) -> None:
    out = tmp_path / "bounds.json"
    result = bench.main(["--seconds", "0.01", "--out", str(out)])
    assert json.loads(out.read_text()) == result
    names = [row["workload"] for row in result["rows"]]
    assert len(names) == 10 and names[0] == "update, paper DDPG, B=64"
    assert names[-1] == "act, any_pose actor, N=1024"
    for row in result["rows"]:
        assert math.isfinite(row["share_of_bound"]) and row["share_of_bound"] > 0
