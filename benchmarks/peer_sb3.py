"""The SB3 peer of ``experiment=any_pose``: SAC + ``HerReplayBuffer`` on the same randomized
task and env-step budget, judged by ``python -m omniexp.evaluate`` on the same test episodes.

    python benchmarks/peer_sb3.py --steps 500000 --seed 0 --out peers/sac_her_s0
    nox -s peer -- --steps 2000 --seed 0
    python benchmarks/peer_sb3.py --steps 300 --out /tmp/peer env.max_episode_steps=100

What it trains: ``omniexp/OmniPoseGoal-v0`` (omniexp/env/goal_env.py; dict observation, sparse
reward at ``trainer.goal_position_tol`` / ``goal_orientation_tol_deg``, episodes ending on
collision, leaving the map or ``env.max_episode_steps``) built by ``omniexp.build.make_goal_env``
from the config composed from conf/ with ``experiment=any_pose`` (plus any Hydra overrides given
after the options): a random start, target and layout every episode, the same world,
kinematics, action and episode length as the omniexp runs, training layouts only.

Hyperparameters: RL Zoo (DLR-RM/rl-baselines3-zoo at 22e3ff2, hyperparams/tqc.yml) ``parking-v0``,
the zoo's closest goal-reaching task: a planar vehicle driven to a goal *pose* (position and
heading, goal given as cos/sin of the heading as here) with HER. FetchReach-v1 (sac.yml, the
zoo's only SAC + HER entry) reaches a 3-D point with no orientation and no obstacles in
50-step episodes, which [64, 64] nets and gamma 0.95 suit; PandaReach-v1 is the same task.
Taken from parking-v0: gamma 0.98, learning rate 1.5e-3, tau 0.005, batch 512, buffer 1e6
(capped at ``--steps``: the same buffer, it never fills), nets [512, 512, 512] (its
``her-defaults``), entropy ``auto``, one gradient step per env step. Changed: the algorithm is
SAC (parking-v0's TQC is SAC with distributional critics, in sb3-contrib, not installed here);
``goal_selection_strategy="future"`` (parking-v0 has ``episode``), ``n_sampled_goal=4``;
``learning_starts`` = ``env.max_episode_steps`` (parking-v0 leaves SB3's 100, its episode
length: HerReplayBuffer samples only after an episode has ended). No ``VecNormalize`` (parking-v0
has none; the observation is already scaled). ``--net-arch`` / ``--batch-size`` override
the zoo values, ``--train-freq N --gradient-steps G`` its one update per env step (G updates
every N env steps; ``--train-freq 4`` is experiment=any_pose's 0.25 updates per robot-step),
all recorded in ``peer.json``; the zoo nets cost about 7 env steps/s on one thread of this
machine, [256, 256] with batch 256 about 35-60.

``--experiment`` picks another preset's task (e.g. ``paper_map_any_start``: the paper's map
and target from random starts). ``--eval-interval N`` runs the run's *validation* set (the
``trainer.eval_episodes`` episodes an omniexp run of that config validates on, from
``trainer.eval_seed``) greedily every N env steps into ``evaluations.jsonl`` (``step``,
``wall_time_s`` since training began, counting the validations, and the ``val_*`` rates);
``--stop-at RATE`` ends training at the first validation within goal at >= RATE,
``--max-minutes M`` after M minutes of wall time (``metrics.json`` ``stopped``: ``rate``,
``time`` or ``budget``). benchmarks/bench_solve.py reads them.

``--checkpoint-minutes M`` saves the model, its replay buffer (with HER's episodes) and the
env steps and training wall time so far into ``--out``/checkpoint/ every M minutes of wall time
(written to a new folder, then swapped in); ``--resume`` continues from there to the budget of
the folder's ``resolved_config.yaml``, so a peer whose budget is longer than one machine session
is trained over several. SB3 restores the networks, optimisers, entropy coefficient and replay
buffer but not the random generators' states nor the interrupted episode (its steps stay in
the buffer as a truncated episode, ``truncate_last_trajectory``): a resumed peer is a valid
run of the same budget, not the one an uninterrupted run would have been. ``metrics.json``
counts the wall time of every part (``wall_time_s``), ``resumed``, how many parts followed
the first, and ``replay_at_resume``, the transitions the last part's replay buffer began with
(one fewer than its steps where a callback stopped the part before SB3 stored that step).
A part that was killed leaves validations past its last checkpoint; the resumed part drops
them from ``evaluations.jsonl`` and validates those steps again.

The run folder ``--out``: ``resolved_config.yaml`` (the episodes' config: ``omniexp.evaluate``
rebuilds the test set from it, ``trainer.test_episodes`` episodes from ``trainer.test_seed``),
``model.zip``, ``peer.json`` (algorithm, hyperparameters, their source), ``metrics.json``
(``env_steps``, ``wall_time_s``, ``steps_per_s``, then the evaluation's ``test_*`` figures)
and ``evaluation.json`` (``python -m omniexp.evaluate OUT``). Torch runs on one thread.
"""

from __future__ import annotations

import argparse
import copy
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.errors import HydraException
from omegaconf import DictConfig

from omniexp.atomic import read_jsonl, write_json, write_jsonl
from omniexp.build import make_goal_env
from omniexp.config import error_line, register_resolvers, validate
from omniexp.errors import USER_ERRORS, ConfigError
from omniexp.paths import code_version, config_dir
from omniexp.runfiles import write_resolved_config
from omniexp.train.protocol import SUMMARY_KEYS

ZOO = "DLR-RM/rl-baselines3-zoo@22e3ff2 hyperparams/tqc.yml parking-v0"
#: parking-v0's values that SAC takes as they are.
ZOO_PARKING: dict[str, Any] = {
    "gamma": 0.98,
    "learning_rate": 1.5e-3,
    "tau": 0.005,
    "batch_size": 512,
    "buffer_size": 1_000_000,
    "ent_coef": "auto",
    "net_arch": [512, 512, 512],
}
HER = {"n_sampled_goal": 4, "goal_selection_strategy": "future"}


def compose_config(
    seed: int, steps: int | None, overrides: list[str], experiment: str = "any_pose"
) -> DictConfig:
    """``experiment`` (any_pose) with ``seed`` and the budget (``trainer.total_steps``)."""
    register_resolvers()
    budget = [] if steps is None else [f"trainer.total_steps={steps}"]
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        cfg = compose(
            config_name="config",
            overrides=[f"experiment={experiment}", f"seed={seed}", *budget, *overrides],
        )
    validate(cfg)
    return cfg


def hyperparameters(
    cfg: DictConfig,
    net_arch: list[int] | None,
    batch: int | None,
    train_freq: int = 1,
    gradient_steps: int = 1,
) -> dict:
    """SAC's arguments: parking-v0's, HER, ``learning_starts`` one episode; ``gradient_steps``
    updates every ``train_freq`` env steps (zoo: 1 and 1)."""
    steps = int(cfg.trainer.total_steps)
    return {
        "gamma": ZOO_PARKING["gamma"],
        "learning_rate": ZOO_PARKING["learning_rate"],
        "tau": ZOO_PARKING["tau"],
        "batch_size": batch or ZOO_PARKING["batch_size"],
        "buffer_size": min(ZOO_PARKING["buffer_size"], steps),
        "ent_coef": ZOO_PARKING["ent_coef"],
        "learning_starts": int(cfg.env.max_episode_steps),
        "train_freq": train_freq,
        "gradient_steps": gradient_steps,
        "policy_kwargs": {"net_arch": net_arch or ZOO_PARKING["net_arch"]},
        "replay_buffer_kwargs": dict(HER),
    }


@dataclass
class Validation:
    """When to validate and when to stop (see the module docstring); 0 / None: never."""

    interval: int = 0
    stop_at: float | None = None
    max_minutes: float | None = None
    checkpoint_minutes: float | None = None


CHECKPOINT = "checkpoint"  # the folder in --out: model.zip, replay.pkl, progress.json


def save_checkpoint(model: Any, out: Path, wall_time_s: float, parts: int) -> None:
    """The model, its replay buffer and the progress so far into ``out``/checkpoint/, built
    beside it and swapped in, so an interruption leaves the previous checkpoint whole."""
    new, old = out / f"{CHECKPOINT}.new", out / f"{CHECKPOINT}.old"
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir()
    model.save(new / "model.zip")
    model.save_replay_buffer(new / "replay.pkl")
    progress = {"env_steps": int(model.num_timesteps), "wall_time_s": wall_time_s, "parts": parts}
    write_json(new / "progress.json", progress)
    if (out / CHECKPOINT).exists():
        (out / CHECKPOINT).rename(old)
    new.rename(out / CHECKPOINT)
    shutil.rmtree(old, ignore_errors=True)


def drop_validations_after(log: Path, env_steps: int) -> None:
    """Keep the rows of ``log`` (evaluations.jsonl) up to ``env_steps``, the checkpoint's:
    a part killed after its last checkpoint validated steps the next part trains again."""
    rows = read_jsonl(log)
    kept = [row for row in rows if row["step"] <= env_steps]
    if len(kept) < len(rows):
        write_jsonl(log, kept)


def validation_callback(
    cfg: DictConfig, out: Path, plan: Validation, wall_before: float = 0.0, parts: int = 0
) -> Any:
    """An SB3 callback that runs ``cfg``'s validation episodes (omniexp's protocol: the same
    episodes, rules and tolerance as an omniexp run's ``val_*``) every ``plan.interval`` env
    steps, appends them to ``out/evaluations.jsonl``, saves a checkpoint every
    ``plan.checkpoint_minutes`` and stops training as ``plan`` says; its ``stopped`` is
    ``rate``, ``time`` or ``budget``. ``wall_before``: training wall time [s] of the parts
    before this one (a resumed peer); ``parts``: how many there were."""
    from stable_baselines3.common.callbacks import BaseCallback

    from omniexp.build import goal_observer, make_env
    from omniexp.env.tasks import episode_set
    from omniexp.evaluate import GoalPolicy
    from omniexp.train.protocol import Tolerance, run_set

    t = cfg.trainer
    env = make_env(cfg, evaluation=True)
    tasks = episode_set(
        env.task_distribution,
        env.configured_task,
        int(t.eval_seed),
        int(t.eval_episodes),
        "validation",
    )
    tol = Tolerance(float(t.goal_position_tol), float(t.goal_orientation_tol_deg))
    observer = goal_observer(cfg)
    log = out / "evaluations.jsonl"

    class ValidationCallback(BaseCallback):
        stopped = "budget"

        def _on_training_start(self) -> None:
            self.started = self.saved = time.perf_counter()

        def _on_step(self) -> bool:
            if plan.interval and self.num_timesteps % plan.interval == 0:
                policy = GoalPolicy(self.model, env, observer)
                summary, _ = run_set(env, policy, tasks, tol)
                row = {"step": int(self.num_timesteps)}
                row["wall_time_s"] = wall_before + time.perf_counter() - self.started
                row |= {f"val_{k}": v for k, v in summary.items()}
                with log.open("a") as f:
                    f.write(json.dumps(row) + "\n")
                if plan.stop_at is not None and summary["within_goal_rate"] >= plan.stop_at:
                    self.stopped = "rate"
                    return False
            every = plan.checkpoint_minutes
            if every is not None and time.perf_counter() - self.saved >= 60.0 * every:
                wall = wall_before + time.perf_counter() - self.started
                save_checkpoint(self.model, out, wall, parts)
                self.saved = time.perf_counter()
            limit = None if plan.max_minutes is None else 60.0 * plan.max_minutes
            if limit is not None and time.perf_counter() - self.started >= limit:
                self.stopped = "time"
                return False
            return True

    return ValidationCallback()


def train_peer(
    cfg: DictConfig,
    out: Path,
    hp: dict[str, Any],
    plan: Validation | None = None,
    resume: bool = False,
) -> dict[str, Any]:
    """Train SAC + HER for ``trainer.total_steps`` env steps (or until ``plan`` stops it),
    from ``out``/checkpoint/ if ``resume``; write the model, peer.json and metrics.json into
    ``out``; return the metrics."""
    import torch
    from stable_baselines3 import SAC, HerReplayBuffer

    torch.set_num_threads(1)
    seed, steps = int(cfg.seed), int(cfg.trainer.total_steps)
    env = make_goal_env(cfg)
    wall_before, parts, resumed_with = 0.0, 0, 0
    if resume:
        checkpoint = out / CHECKPOINT
        progress = json.loads((checkpoint / "progress.json").read_text())
        model = SAC.load(checkpoint / "model.zip", env=env, device="cpu")
        model.load_replay_buffer(checkpoint / "replay.pkl")
        wall_before, parts = float(progress["wall_time_s"]), int(progress["parts"]) + 1
        resumed_with = int(model.replay_buffer.size())  # transitions (one env: = steps)
        drop_validations_after(out / "evaluations.jsonl", int(progress["env_steps"]))
    else:
        record = {"algorithm": "SAC", "replay_buffer": "HerReplayBuffer", "hyperparameters": hp}
        code = {"source": ZOO, "seed": seed, "code": code_version()}
        write_json(out / "peer.json", record | code)
        model = SAC(
            "MultiInputPolicy",
            env,
            replay_buffer_class=HerReplayBuffer,
            seed=seed,
            device="cpu",
            verbose=0,
            **copy.deepcopy(hp),  # SB3 adds its defaults to policy_kwargs
        )
    plan = plan or Validation()
    callback = validation_callback(cfg, out, plan, wall_before, parts)
    started = time.perf_counter()
    model.learn(
        total_timesteps=steps - int(model.num_timesteps),
        callback=callback,
        reset_num_timesteps=not resume,
    )
    wall = wall_before + time.perf_counter() - started
    model.save(out / "model.zip")
    if plan.checkpoint_minutes is not None and model.num_timesteps < steps:
        save_checkpoint(model, out, wall, parts)  # stopped early: the next part starts here
    metrics = {
        "env_steps": int(model.num_timesteps),
        "wall_time_s": wall,
        "steps_per_s": model.num_timesteps / wall if wall > 0 else float("nan"),
        "seed": seed,
        "stopped": callback.stopped,
        "resumed": parts,
        "replay_at_resume": resumed_with,
    }
    write_json(out / "metrics.json", metrics)
    return metrics


def resumed_config(args: argparse.Namespace) -> tuple[DictConfig, dict[str, Any]]:
    """The config and hyperparameters of the peer in ``args.out`` to resume; a one-line error
    if there is no checkpoint or the options would change the run."""
    from omegaconf import OmegaConf

    if not (args.out / CHECKPOINT / "progress.json").is_file():
        raise ConfigError(f"--resume: {args.out} has no {CHECKPOINT}/ to continue")
    changes = args.overwrite or args.overrides or args.steps is not None
    schedule = (args.train_freq, args.gradient_steps) != (1, 1)
    if changes or schedule or args.net_arch is not None or args.batch_size is not None:
        raise ConfigError(
            "--resume: continues the folder's own run; drop --overwrite, --steps, --net-arch, "
            "--batch-size, --train-freq, --gradient-steps and overrides"
        )
    cfg = OmegaConf.load(args.out / "resolved_config.yaml")
    assert isinstance(cfg, DictConfig)
    hp = json.loads((args.out / "peer.json").read_text())["hyperparameters"]
    return cfg, hp


def _net_arch(text: str) -> list[int]:
    try:
        layers = [int(v) for v in text.split(",")]
    except ValueError:
        layers = []
    if not layers or min(layers) < 1:
        raise argparse.ArgumentTypeError(f"need widths like 256,256, got {text!r}")
    return layers


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python benchmarks/peer_sb3.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--steps", type=int, help="env steps (default: any_pose's budget)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True, help="the run folder to write")
    parser.add_argument("--net-arch", type=_net_arch, help="e.g. 256,256 (zoo: 512,512,512)")
    parser.add_argument("--batch-size", type=int, help="(zoo: 512)")
    parser.add_argument("--train-freq", type=int, default=1, help="update every N env steps")
    parser.add_argument("--gradient-steps", type=int, default=1, help="updates each time")
    parser.add_argument("--overwrite", action="store_true", help="replace a peer in --out")
    parser.add_argument("--experiment", default="any_pose", help="the task's preset (any_pose)")
    parser.add_argument("--eval-interval", type=int, default=0, help="validate every N steps")
    parser.add_argument("--stop-at", type=float, help="stop at this validation within-goal rate")
    parser.add_argument("--max-minutes", type=float, help="stop after this much wall time")
    parser.add_argument(
        "--checkpoint-minutes", type=float, help="save a checkpoint every M minutes"
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue --out's checkpoint to its budget"
    )
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of the episodes' config")
    args = parser.parse_args(argv)
    try:
        if args.steps is not None and args.steps < 1:
            raise ConfigError(f"--steps: must be >= 1, got {args.steps}")
        if args.batch_size is not None and args.batch_size < 1:
            raise ConfigError(f"--batch-size: must be >= 1, got {args.batch_size}")
        for option, value in (
            ("--train-freq", args.train_freq),
            ("--gradient-steps", args.gradient_steps),
        ):
            if value < 1:
                raise ConfigError(f"{option}: must be >= 1, got {value}")
        if args.eval_interval < 0:
            raise ConfigError(f"--eval-interval: must be >= 0, got {args.eval_interval}")
        if args.stop_at is not None and not (0 < args.stop_at <= 1 and args.eval_interval):
            raise ConfigError(
                f"--stop-at: must be in (0, 1] with --eval-interval > 0, got {args.stop_at}"
            )
        if args.max_minutes is not None and not args.max_minutes > 0:
            raise ConfigError(f"--max-minutes: must be > 0, got {args.max_minutes}")
        if args.checkpoint_minutes is not None and not args.checkpoint_minutes > 0:
            raise ConfigError(f"--checkpoint-minutes: must be > 0, got {args.checkpoint_minutes}")
        if args.resume:
            cfg, hp = resumed_config(args)
        else:
            if (args.out / "model.zip").exists() or (args.out / CHECKPOINT).exists():
                if not args.overwrite:
                    raise ConfigError(
                        f"--out: {args.out} holds a peer; pass --resume or --overwrite"
                    )
                shutil.rmtree(args.out)
            cfg = compose_config(args.seed, args.steps, args.overrides, args.experiment)
            hp = hyperparameters(
                cfg, args.net_arch, args.batch_size, args.train_freq, args.gradient_steps
            )
            args.out.mkdir(parents=True, exist_ok=True)
            write_resolved_config(args.out, cfg)
    except (*USER_ERRORS, HydraException, OSError, ValueError) as exc:  # one line
        print(f"error: {error_line(exc)}", file=sys.stderr)
        return 2
    print(f"peer: SAC + HER, {cfg.trainer.total_steps} env steps, seed {cfg.seed} -> {args.out}")
    plan = Validation(args.eval_interval, args.stop_at, args.max_minutes, args.checkpoint_minutes)
    metrics = train_peer(cfg, args.out, hp, plan, resume=args.resume)
    rate = f"{metrics['wall_time_s']:.1f} s ({metrics['steps_per_s']:.1f} steps/s)"
    print(f"trained: {metrics['env_steps']} env steps in {rate}; evaluating")
    from omniexp.evaluate import main as evaluate

    started = time.perf_counter()
    code = evaluate([str(args.out)])
    if code != 0:
        return code
    summary = json.loads((args.out / "evaluation.json").read_text())["summary"]
    metrics |= {f"test_{k}": summary[k] for k in SUMMARY_KEYS}
    metrics["evaluation_wall_time_s"] = time.perf_counter() - started
    write_json(args.out / "metrics.json", metrics)
    return 0


if __name__ == "__main__":
    sys.exit(main())
