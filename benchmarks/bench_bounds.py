"""The FLOP-bound limit of each training workload, next to its measured rate.

``python benchmarks/bench_bounds.py [--seconds S] [--out FILE]`` (part of ``nox -s bench``).

Workloads (torch on one thread, the default ``manual`` learner):

* ``update``: one learner update at batch B — the paper's DDPG (B = 64, its batch; 256,
  1024) and ``experiment=any_pose``'s TD3 (B = 128, row a24's batch; 256, its batch since
  row a27; 1024);
* ``act``: the any-pose actor's greedy forward pass on N robots' observations at once
  (``act_batch``, N = 1, 16, 64, 1024: what training on ``env.num_envs=N`` robots asks for
  each vector step).

Per workload: its matmul FLOPs (2 per multiply-add; elementwise work not counted), the
measured rate (calls per CPU second), this machine's float32 matmul rate at the workload's
own product shapes (each product timed alone, back to back), the FLOP-bound rate (that
matmul rate / the FLOPs) and the measured share of it. The bound ignores everything but the
matrix products, so a share well below 1 says where the time goes instead: per-call
overhead at small shapes, elementwise work (Adam, activations) at large ones.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from bench_vector_env import cpu_name  # the script's folder is on sys.path
from hydra import compose, initialize_config_dir

from omniexp.agents.ddpg import DDPG, TD3
from omniexp.agents.replay import Batch
from omniexp.build import make_agent, make_env
from omniexp.config import register_resolvers

CONF = str(Path(__file__).resolve().parents[1] / "conf")
PAPER_HIDDEN = [32, 256, 32]
UPDATE_BATCHES = {"paper DDPG": (64, 256, 1024), "any_pose TD3": (128, 256, 1024)}
ACT_ROBOTS = (1, 16, 64, 1024)


def layer_macs(sizes: list[int]) -> tuple[int, int]:
    """Multiply-adds of one sample's forward through layers ``sizes`` (all, first layer)."""
    pairs = list(itertools.pairwise(sizes))
    return sum(i * o for i, o in pairs), pairs[0][0] * pairs[0][1]


def mlp_sizes(agent: TD3, name: str) -> list[int]:
    """Layer widths, input to output, of ``agent``'s network ``name`` (a critic: the first)."""
    layers = agent.kernel(name).layers
    return [int(layer.weight.shape[1]) for layer in layers] + [int(layers[-1].weight.shape[0])]


def update_flops(agent: TD3, batch: int) -> float:
    """Matmul FLOPs of one update, averaged over ``policy_delay`` updates.

    Per sample, with A / C the multiply-adds of one actor / critic forward and a1 / c1 those
    of their first layers, n critics and an actor update every d-th update: the target
    (mu'(s') and n Q': A + nC), each critic's forward and backward (C + C weights + C - c1
    inputs), and every d-th update the actor loss (A + C forward, C critic input gradient,
    A + A - a1 actor backward). DDPG (n = d = 1): 4A + 6C - a1 - c1.
    """
    a, a1 = layer_macs(mlp_sizes(agent, "actor"))
    c, c1 = layer_macs(mlp_sizes(agent, "critic"))
    n, d = agent.n_critics, agent.policy_delay
    per_sample = a + n * c + n * (3 * c - c1) + (3 * a + 2 * c - a1) / d
    return 2.0 * batch * per_sample


def product_shapes(sizes: list[int], batch: int, backward: bool) -> list[tuple[int, int, int]]:
    """(m, k, n) of every matrix product of one forward (and backward: weight and input
    gradients but the first layer's) of an MLP ``sizes`` at batch ``batch``."""
    shapes = []
    for j, (i, o) in enumerate(itertools.pairwise(sizes)):
        shapes.append((batch, i, o))  # x (B, in) @ W.T
        if backward:
            shapes.append((o, batch, i))  # grad.T (out, B) @ x (B, in)
            if j > 0:
                shapes.append((batch, o, i))  # grad (B, out) @ W
    return shapes


def matmul_gflops(shapes: list[tuple[int, int, int]], seconds: float) -> float:
    """float32 GFLOP/s of torch.mm over ``shapes`` back to back (fresh operands)."""
    ops = [(torch.rand(m, k), torch.rand(k, n), torch.empty(m, n)) for m, k, n in shapes]
    flops = sum(2 * m * k * n for m, k, n in shapes)

    def run() -> None:
        for x, w, out in ops:
            torch.mm(x, w, out=out)

    return per_cpu_second(run, seconds) * flops / 1e9


def per_cpu_second(fn: Callable[[], object], seconds: float) -> float:
    """Calls of ``fn`` per CPU second, over about ``seconds`` of CPU time after a warm-up."""
    for _ in range(5):
        fn()
    calls, start = 0, time.process_time()
    while (spent := time.process_time() - start) < seconds or calls < 5:
        fn()
        calls += 1
    return calls / spent


def random_batch(rng: np.random.Generator, batch: int, obs_dim: int, act_dim: int) -> Batch:
    f32 = np.float32
    return Batch(
        rng.standard_normal((batch, obs_dim)).astype(f32),
        rng.uniform(-1, 1, (batch, act_dim)).astype(f32),
        rng.standard_normal(batch).astype(f32),
        rng.standard_normal((batch, obs_dim)).astype(f32),
        (rng.uniform(size=batch) < 0.01).astype(f32),
    )


def paper_ddpg() -> TD3:
    torch.manual_seed(0)
    return DDPG(3, 3, actor_hidden=PAPER_HIDDEN, critic_hidden=PAPER_HIDDEN, activation="tanh")


def any_pose_td3() -> TD3:
    """``experiment=any_pose``'s learner, built from its composed config."""
    register_resolvers()  # also the schemas the presets extend
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["experiment=any_pose"])
    env = make_env(cfg)
    obs, act = env.observation_space.shape, env.action_space.shape
    assert obs is not None and act is not None
    torch.manual_seed(0)
    return make_agent(cfg, obs[0], act[0])


def bound_row(name: str, flops: float, measured: float, gflops: float) -> dict[str, Any]:
    bound = gflops * 1e9 / flops
    return {
        "workload": name,
        "mflops": flops / 1e6,
        "measured_per_cpu_s": measured,
        "matmul_gflops_at_shape": gflops,
        "flop_bound_per_s": bound,
        "share_of_bound": measured / bound,
    }


def update_rows(name: str, agent: TD3, seconds: float) -> list[dict[str, Any]]:
    rng = np.random.default_rng(0)
    obs_dim, act_dim = mlp_sizes(agent, "actor")[0], mlp_sizes(agent, "actor")[-1]
    rows = []
    for batch in UPDATE_BATCHES[name]:
        batches = [random_batch(rng, batch, obs_dim, act_dim) for _ in range(8)]
        it = itertools.cycle(batches)
        measured = per_cpu_second(lambda it=it: agent.update(next(it)), seconds)
        shapes = product_shapes(mlp_sizes(agent, "actor"), batch, True)
        shapes += product_shapes(mlp_sizes(agent, "critic"), batch, True)
        gflops = matmul_gflops(shapes, seconds)
        rows.append(
            bound_row(f"update, {name}, B={batch}", update_flops(agent, batch), measured, gflops)
        )
    return rows


def act_rows(agent: TD3, seconds: float) -> list[dict[str, Any]]:
    rng = np.random.default_rng(0)
    rows = []
    a, _ = layer_macs(mlp_sizes(agent, "actor"))
    for n in ACT_ROBOTS:
        obs = rng.standard_normal((n, mlp_sizes(agent, "actor")[0])).astype(np.float32)
        measured = per_cpu_second(lambda obs=obs: agent.act_batch(obs), seconds)
        gflops = matmul_gflops(product_shapes(mlp_sizes(agent, "actor"), n, False), seconds)
        rows.append(bound_row(f"act, any_pose actor, N={n}", 2.0 * n * a, measured, gflops))
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| workload | MFLOP | measured /CPU s | matmul GFLOP/s at its shapes | FLOP bound /s "
        "| share |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['workload']} | {r['mflops']:.3f} | {r['measured_per_cpu_s']:.0f} | "
            f"{r['matmul_gflops_at_shape']:.1f} | {r['flop_bound_per_s']:.0f} | "
            f"{100 * r['share_of_bound']:.0f}% |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="CPU seconds per timing (1)")
    parser.add_argument("--out", default="benchmarks/results/bounds.json", help="JSON path")
    args = parser.parse_args(argv)
    if not args.seconds > 0:
        parser.error(f"--seconds: must be > 0, got {args.seconds}")
    torch.set_num_threads(1)
    any_pose = any_pose_td3()
    rows = update_rows("paper DDPG", paper_ddpg(), args.seconds)
    rows += update_rows("any_pose TD3", any_pose, args.seconds)
    rows += act_rows(any_pose, args.seconds)
    result = {
        "command": " ".join(["bench_bounds.py", *(argv if argv is not None else sys.argv[1:])]),
        "machine": {
            "cpu": cpu_name(),
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(),
        },
        "rows": rows,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"CPU: {result['machine']['cpu']}")
    print(markdown(rows))
    print(f"written: {out}")
    return result


if __name__ == "__main__":
    main()
