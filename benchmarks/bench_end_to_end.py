"""End to end: the speed a user sees, omniexp's default run against SB3 DDPG ``learn()``.

``python benchmarks/bench_end_to_end.py [--rounds R] [--steps S] [--out FILE]`` (part of
``nox -s bench``).

Each round runs, one after the other and in alternating order, in fresh processes:

* ``omniexp``: ``python -m omniexp.run reward=paper trainer.total_steps=S`` — the README's
  first command with every default (greedy evaluation every 5000 steps with its validation
  episodes, the 100 test episodes at the end, TensorBoard scalars and trajectory images,
  checkpoints with the replay buffer); the rate is ``steps_per_second`` of its
  ``metrics.json`` (all S env steps over the training wall time, evaluations included), and
  the process's whole wall time is kept beside it;
* ``sb3``: SB3 DDPG with the same networks and hyperparameters (``bench_train.sb3_model``)
  ``learn(S)``, no evaluation; the rate is S over the wall time of ``learn``.

The ratio is taken per round (the two runs side by side in time), the summary gives the
medians. S defaults to the default run's 50000 steps; a smaller S weighs the fixed cost of
the 100 test episodes more.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent
SB3_SNIPPET = """
import sys, time, warnings
import torch
warnings.filterwarnings("ignore")
torch.set_num_threads(1)
sys.path.insert(0, {root!r})
from bench_train import sb3_model
steps, seed = {steps}, {seed}
model = sb3_model(seed)
start = time.perf_counter()
model.learn(steps)
print(steps / (time.perf_counter() - start))
"""


def omniexp_run(steps: int, seed: int) -> dict[str, float]:
    """One default ``python -m omniexp.run reward=paper`` run of ``steps`` env steps."""
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        cmd = [
            sys.executable,
            "-m",
            "omniexp.run",
            "reward=paper",
            f"trainer.total_steps={steps}",
            f"seed={seed}",
            "trainer.progress=false",
            f"hydra.run.dir={run_dir}",
        ]
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        process = time.perf_counter() - start
        metrics = json.loads((run_dir / "metrics.json").read_text())
    return {"steps_per_s": float(metrics["steps_per_second"]), "process_s": process}


def sb3_run(steps: int, seed: int) -> dict[str, float]:
    """SB3 DDPG ``learn(steps)`` in a fresh process."""
    code = SB3_SNIPPET.format(root=str(ROOT), steps=steps, seed=seed)
    start = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout
    return {
        "steps_per_s": float(out.strip().splitlines()[-1]),
        "process_s": time.perf_counter() - start,
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds (3)")
    parser.add_argument("--steps", type=int, default=50_000, help="env steps per run (50000)")
    parser.add_argument("--out", default="benchmarks/results/end_to_end.json", help="JSON path")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.steps < 1000:
        parser.error("--rounds: must be >= 1; --steps: must be >= 1000")
    sys.path.insert(0, str(ROOT))
    from bench_vector_env import cpu_name

    runs: dict[str, list[dict[str, float]]] = {"omniexp": [], "sb3": []}
    variants = {"omniexp": omniexp_run, "sb3": sb3_run}
    for r in range(args.rounds):
        order = ["omniexp", "sb3"] if r % 2 == 0 else ["sb3", "omniexp"]
        for name in order:
            runs[name].append(variants[name](args.steps, r))
            print(
                f"round {r + 1}/{args.rounds}  {name:<8} {runs[name][-1]['steps_per_s']:7.0f} "
                f"env steps/s ({runs[name][-1]['process_s']:.0f} s in all)",
                flush=True,
            )
    ratios = [
        o["steps_per_s"] / s["steps_per_s"]
        for o, s in zip(runs["omniexp"], runs["sb3"], strict=True)
    ]
    result = {
        "command": " ".join(["bench_end_to_end.py", *(argv if argv is not None else sys.argv[1:])]),
        "cpu": cpu_name(),
        "steps": args.steps,
        "runs": runs,
        "ratio_per_round": ratios,
        "median": {n: statistics.median(r["steps_per_s"] for r in v) for n, v in runs.items()},
        "median_ratio": statistics.median(ratios),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(
        f"CPU: {result['cpu']}; median env steps/s: omniexp {result['median']['omniexp']:.0f}, "
        f"SB3 {result['median']['sb3']:.0f}; omniexp / SB3 per round: "
        + ", ".join(f"{x:.2f}" for x in ratios)
        + f" (median {result['median_ratio']:.2f})"
    )
    print(f"written: {out}")
    return result


if __name__ == "__main__":
    main()
