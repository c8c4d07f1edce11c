"""Time to solve: wall time and env steps until the validation within-goal rate reaches a
target, omniexp's configuration against the SB3 peer, one after the other on one machine.

``python benchmarks/bench_solve.py [--tasks any_pose paper_map_any_start] [--seed S]
[--target 0.9] [--peer-max-minutes M] [--peer-net 256,256] [--peer-batch 256] [--keep DIR]
[--peer-checkpoint-minutes 20] [--resume] [--out FILE] [OVERRIDES...]`` (``nox -s bench --
solve [...]``). Hours: each peer runs up to ``--peer-max-minutes`` (240) per task and per
call.

``--keep DIR --resume`` continues a benchmark that ``--keep DIR`` left unfinished, for a
peer that needs longer than one machine session: a finished omniexp run in DIR is read, not
run again (one that did not finish is trained afresh, ``trainer.overwrite=true``: its time
to solve must be one uninterrupted run's); a peer that stopped by time, or was killed, goes
on from its last checkpoint (benchmarks/peer_sb3.py ``--resume``; saved every
``--peer-checkpoint-minutes``), its wall time and validations counting every part; a peer
that stopped at the target rate or its budget is read.

Per task (an ``experiment=`` preset), in fresh processes:

* ``omniexp``: ``python -m omniexp.run experiment=TASK seed=S`` with the preset's budget and
  evaluation schedule. Its validation rate (``evaluations.jsonl``) is the shipped
  candidate's (``target_val_*`` for a run that ships the target actor, ``val_*`` for the
  online actor, the better of the two when both are candidates); its time is the
  TensorBoard event of that evaluation less the run's first event (training and every
  evaluation before it counted).
* ``sb3``: benchmarks/peer_sb3.py (SAC + HER, the RL Zoo's parking-v0 values) on the same
  task, validated on the same episodes at omniexp's ``trainer.eval_interval``, stopped at
  the target rate, at omniexp's budget or after ``--peer-max-minutes``.

The result per task: the first (env steps, seconds) at which each reached the target, and
the ratio of the seconds; a side that never reached it is reported with the steps and
seconds it ran, and the ratio then is a bound (``>`` when only the peer failed). One seed
per task: a time to solve is one run's, not a statistic over seeds.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from omniexp.atomic import read_jsonl
from omniexp.rundir import finished

ROOT = Path(__file__).resolve().parent


def first_crossing(rows: list[dict[str, Any]], target: float) -> dict[str, Any] | None:
    """The first row (``step``, ``wall_time_s``, ``rate``) whose rate is >= ``target``."""
    return next((r for r in rows if r["rate"] >= target), None)


def omniexp_rows(run_dir: Path) -> list[dict[str, Any]]:
    """A finished omniexp run's evaluations: step, seconds since its first TensorBoard
    event, and the within-goal rate of its shipped candidate on the validation set. The
    rates come from ``evaluations.jsonl``: TensorBoard keeps float32, where 18 of 20 is
    0.8999999762 and would miss a target of 0.9."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = OmegaConf.load(run_dir / "resolved_config.yaml")
    candidates = list(cfg.trainer.get("candidate_actors", ["online"]))
    prefix = {"online": "", "target": "target_"}
    (events,) = sorted((run_dir / "tb").glob("events.*"))
    acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
    acc.Reload()
    start = acc.FirstEventTimestamp()
    seconds: dict[int, float] = {}  # an evaluation's time: its first candidate's event
    for c in candidates:
        for e in acc.Scalars(f"eval/{prefix[c]}val_within_goal_rate"):
            seconds.setdefault(e.step, e.wall_time - start)
    rows = []
    for row in read_jsonl(run_dir / "evaluations.jsonl"):
        rates = [row[f"{prefix[c]}val_within_goal_rate"] for c in candidates]
        step = int(row["step"])
        rows.append({"step": step, "wall_time_s": seconds[step], "rate": max(rates)})
    return rows


def run_omniexp(
    task: str, seed: int, out: Path, overrides: list[str], resume: bool = False
) -> dict[str, Any]:
    """``python -m omniexp.run experiment=TASK seed=S [overrides]`` into ``out``; its rows
    and totals. ``resume``: read a finished run in ``out`` instead, and train afresh over
    an unfinished one."""
    if not (resume and finished(out)):
        fresh = ["trainer.overwrite=true"] if resume and out.exists() else []
        cmd = [
            sys.executable, "-m", "omniexp.run", f"experiment={task}", f"seed={seed}",
            *overrides, *fresh, "trainer.progress=false", f"hydra.run.dir={out}",
        ]  # fmt: skip
        subprocess.run(cmd, check=True, capture_output=True, text=True)
    metrics = json.loads((out / "metrics.json").read_text())
    cfg = OmegaConf.load(out / "resolved_config.yaml")
    return {
        "rows": omniexp_rows(out),
        "env_steps": int(metrics["env_steps"]),
        "wall_time_s": float(metrics["wall_time_s"]),
        "eval_interval": int(cfg.trainer.eval_interval),
    }


def run_peer(
    task: str,
    seed: int,
    out: Path,
    interval: int,
    target: float,
    minutes: float,
    extra: list[str],
    checkpoint_minutes: float = 20.0,
    resume: bool = False,
) -> dict[str, Any]:
    """benchmarks/peer_sb3.py on ``task``, validated every ``interval`` steps, stopped at
    ``target`` or after ``minutes``, checkpointed every ``checkpoint_minutes``; ``extra``:
    its further arguments (options, then Hydra overrides); its rows and totals.
    ``resume``: a peer in ``out`` that stopped at the rate or its budget is read; one that
    stopped by time or was killed continues from its checkpoint (``extra`` then unused: the
    folder keeps its own options)."""
    metrics_file = out / "metrics.json"
    stopped = json.loads(metrics_file.read_text())["stopped"] if metrics_file.is_file() else None
    can_continue = (out / "checkpoint" / "progress.json").is_file()
    common = [
        sys.executable, str(ROOT / "peer_sb3.py"), "--out", str(out),
        "--eval-interval", str(interval), "--stop-at", str(target), "--max-minutes",
        str(minutes), "--checkpoint-minutes", str(checkpoint_minutes),
    ]  # fmt: skip
    if resume and stopped in ("rate", "budget"):
        cmd = None
    elif resume and can_continue:
        cmd = [*common, "--resume"]
    else:
        cmd = [*common, "--experiment", task, "--seed", str(seed), *extra]
        cmd += ["--overwrite"] if resume and out.exists() else []  # a part with no checkpoint
    if cmd is not None:
        subprocess.run(cmd, check=True, capture_output=True, text=True)
    metrics = json.loads((out / "metrics.json").read_text())
    rows = read_jsonl(out / "evaluations.jsonl")
    return {
        "rows": [
            {"step": r["step"], "wall_time_s": r["wall_time_s"], "rate": r["val_within_goal_rate"]}
            for r in rows
        ],
        "env_steps": int(metrics["env_steps"]),
        "wall_time_s": float(metrics["wall_time_s"]),
        "stopped": metrics["stopped"],
        "parts": 1 + int(metrics.get("resumed", 0)),
    }


def compare(omniexp: dict[str, Any], sb3: dict[str, Any], target: float) -> dict[str, Any]:
    """Each side's first crossing and the ratio of their seconds (``ratio_kind``: ``=``
    both reached the target, ``>`` only omniexp did, ``<`` only the peer, ``none``)."""
    hit = {name: first_crossing(side["rows"], target) for name, side in (
        ("omniexp", omniexp), ("sb3", sb3))}  # fmt: skip
    o, s = hit["omniexp"], hit["sb3"]
    if o and s:
        kind, ratio = "=", s["wall_time_s"] / o["wall_time_s"]
    elif o:
        kind, ratio = ">", sb3["wall_time_s"] / o["wall_time_s"]
    elif s:
        kind, ratio = "<", s["wall_time_s"] / omniexp["wall_time_s"]
    else:
        kind, ratio = "none", float("nan")
    return {"first_crossing": hit, "ratio_kind": kind, "sb3_over_omniexp_seconds": ratio}


def _cell(side: dict[str, Any], hit: dict[str, Any] | None) -> str:
    if hit is None:
        return f"not reached ({side['env_steps']} steps, {side['wall_time_s'] / 60:.1f} min)"
    return f"{hit['step']} steps, {hit['wall_time_s'] / 60:.1f} min"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["paper_map_any_start", "any_pose"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--target", type=float, default=0.9, help="validation rate (0.9)")
    parser.add_argument("--peer-max-minutes", type=float, default=240.0, help="(240)")
    parser.add_argument("--peer-net", default="256,256", help="peer nets (zoo: 512,512,512)")
    parser.add_argument("--peer-batch", type=int, default=256, help="peer batch (zoo: 512)")
    parser.add_argument("--keep", type=Path, help="keep the run folders under this folder")
    parser.add_argument(
        "--peer-checkpoint-minutes", type=float, default=20.0, help="peer checkpoints (20)"
    )
    parser.add_argument("--resume", action="store_true", help="continue what --keep DIR left")
    parser.add_argument("--out", default="benchmarks/results/solve.json", help="JSON path")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of both sides' config")
    args = parser.parse_args(argv)
    if not 0 < args.target <= 1 or args.peer_max_minutes <= 0:
        parser.error("--target: must be in (0, 1]; --peer-max-minutes: must be > 0")
    if args.resume and args.keep is None:
        parser.error("--resume: needs --keep DIR, the folder of the benchmark to continue")
    if not args.peer_checkpoint_minutes > 0:
        parser.error("--peer-checkpoint-minutes: must be > 0")
    sys.path.insert(0, str(ROOT))
    from bench_vector_env import cpu_name

    peer_extra = ["--net-arch", args.peer_net, "--batch-size", str(args.peer_batch)]
    result: dict[str, Any] = {
        "command": " ".join(["bench_solve.py", *(argv if argv is not None else sys.argv[1:])]),
        "cpu": cpu_name(),
        "target": args.target,
        "seed": args.seed,
        "tasks": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        for task in args.tasks:
            folder = base / f"{task}_seed{args.seed}"
            omniexp = run_omniexp(
                task, args.seed, folder / "omniexp", args.overrides, resume=args.resume
            )
            sb3 = run_peer(
                task, args.seed, folder / "sb3", omniexp["eval_interval"], args.target,
                args.peer_max_minutes, [*peer_extra, *args.overrides],
                args.peer_checkpoint_minutes, resume=args.resume,
            )  # fmt: skip
            row = {"omniexp": omniexp, "sb3": sb3, **compare(omniexp, sb3, args.target)}
            result["tasks"][task] = row
            hit = row["first_crossing"]
            print(
                f"{task}: omniexp {_cell(omniexp, hit['omniexp'])}; "
                f"SB3 SAC+HER {_cell(sb3, hit['sb3'])}; SB3 / omniexp seconds "
                f"{row['ratio_kind']} {row['sb3_over_omniexp_seconds']:.1f}",
                flush=True,
            )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"CPU: {result['cpu']}; written: {out}")
    return result


if __name__ == "__main__":
    main()
