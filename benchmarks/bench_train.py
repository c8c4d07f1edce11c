"""Training speed, side by side: omniexp's trainer vs Stable-Baselines3 DDPG, same work.

Both learn on ``OmniPoseEnv()`` (the paper's world) with the paper's networks
(3-32-256-32-3 actor, 6-32-256-32-1 critic, tanh), Adam 1e-4 / 1e-3, gamma 0.9, tau 0.001,
batch 64, buffer 10000, 500 random steps first, one update per env step, torch on 1 thread.
Variants run in one process, in alternating order, round after round; the medians over the
rounds are reported. Also measured: the env step alone, the update alone, action selection
alone, peak memory, and the FLOP-bound limit (this machine's matmul GFLOP/s divided by the
FLOPs of one update).

    python benchmarks/bench_train.py                       # ~3 min on 2 cores
    python benchmarks/bench_train.py --rounds 3 --steps 1000 --out /tmp/train.json

Writes JSON (default ``benchmarks/results/train.json``) and prints a summary.
"""

from __future__ import annotations

import argparse
import itertools
import json
import multiprocessing
import platform
import resource
import statistics
import sys
import tempfile
import time
import tracemalloc
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf

from omniexp.agents.ddpg import DDPG, TD3
from omniexp.agents.noise import make_noise
from omniexp.agents.replay import ReplayBuffer
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.population.member import Member
from omniexp.population.trainer import PopulationTrainer
from omniexp.train.tblog import RunLogger
from omniexp.train.trainer import Trainer, TrainerSettings

#: The paper's hyperparameters (Tables 1-3).
PAPER: dict[str, Any] = {
    "hidden": [32, 256, 32],
    "activation": "tanh",
    "actor_lr": 1e-4,
    "critic_lr": 1e-3,
    "gamma": 0.9,
    "tau": 0.001,
    "batch_size": 64,
    "buffer_size": 10_000,
    "learning_starts": 500,
    "noise_sigma": 0.5,
}
OBS_DIM = ACT_DIM = 3

# -- the variants: each returns env steps/s over ``steps`` learning steps ---------------------


class Timer:
    """Wall-clock and process CPU time of a block. On a shared machine the CPU-time rate is
    the steadier one (other processes steal wall time, not CPU time)."""

    def __enter__(self) -> Timer:
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall = time.perf_counter() - self.wall
        self.cpu = time.process_time() - self.cpu

    def rates(self, n: int) -> dict[str, float]:
        """``n`` events per wall second and per CPU second."""
        return {"wall": n / self.wall, "cpu": n / max(self.cpu, 1e-9)}


def make_agent(backend: str, agent: str = "ddpg") -> TD3:
    """The paper's DDPG, or TD3 (``agent="td3"``: its defaults, twin critics, smoothing noise
    0.2 clipped at 0.5, policy delay 2) with the same networks and hyperparameters."""
    p = PAPER
    return (DDPG if agent == "ddpg" else TD3)(
        OBS_DIM,
        ACT_DIM,
        actor_hidden=p["hidden"],
        critic_hidden=p["hidden"],
        activation=p["activation"],
        actor_lr=p["actor_lr"],
        critic_lr=p["critic_lr"],
        gamma=p["gamma"],
        tau=p["tau"],
        backend=backend,
    )


Rates = dict[str, float]


def make_trainer(backend: str, seed: int, run_dir: str, agent: str = "ddpg") -> Trainer:
    """omniexp's Trainer on the paper's setup, ``learning_starts`` steps budgeted (the
    warm-up); raise ``trainer.s.total_steps`` to go on. Its greedy evaluation runs on a 1-step
    eval env (SB3 does no such work), TensorBoard logging stays on (log_interval 250)."""
    torch.manual_seed(seed)
    warm = PAPER["learning_starts"]
    settings = TrainerSettings(
        total_steps=warm,
        learning_starts=warm,
        batch_size=PAPER["batch_size"],
        updates_per_step=1,
        eval_interval=0,
        checkpoint_interval=0,
        log_interval=250,
        progress=False,
        eval_images=False,
    )
    return Trainer(
        env=OmniPoseEnv(),
        eval_env=OmniPoseEnv(max_episode_steps=1),
        agent=make_agent(backend, agent),
        buffer=ReplayBuffer(PAPER["buffer_size"], OBS_DIM, ACT_DIM),
        noise=make_noise("gaussian", ACT_DIM, PAPER["noise_sigma"], 0.995, "episode", 0.0),
        settings=settings,
        run_dir=run_dir,
        seed=seed,
    )


def omniexp_variant(backend: str, agent: str = "ddpg") -> Callable[[int, int], Rates]:
    """omniexp's Trainer with the ``backend`` learner (DDPG, or ``agent="td3"``); the
    learning phase is timed around ``Trainer.train``."""

    def run(steps: int, seed: int) -> Rates:
        with tempfile.TemporaryDirectory() as tmp:
            trainer = make_trainer(backend, seed, tmp, agent)
            logger = RunLogger(Path(tmp) / "tb")
            try:
                trainer.train(logger)  # the random-action warm-up, not timed
                trainer.s.total_steps += steps
                with Timer() as t:
                    trainer.train(logger)
            finally:
                logger.close()
        return t.rates(steps)

    return run


def _population_worker(args: tuple[int, int, int, str]) -> dict[str, float]:
    """One process: a population of ``size`` members (seeds ``seed``..; ``agent`` ddpg or
    td3) for ``steps`` learning steps after the untimed warm-up; returns its wall and CPU
    seconds."""
    size, steps, seed, agent = args
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        members = []
        for k in range(size):
            run_dir = Path(tmp) / str(k)
            trainer = make_trainer("manual", seed + k, str(run_dir), agent)
            members.append(
                Member(
                    cfg=OmegaConf.create({}),
                    container={},
                    run_dir=run_dir,
                    trainer=trainer,
                    logger=RunLogger(run_dir / "tb"),
                    started=time.time(),
                    rng_states=(torch.get_rng_state(), None),
                )
            )
        population = PopulationTrainer(members)
        try:
            population.train()  # warm-up
            for m in members:
                m.trainer.s.total_steps += steps
            with Timer() as t:
                population.train()
        finally:
            for m in members:
                m.logger.close()
    return {"wall": t.wall, "cpu": t.cpu}


def population_variant(
    size: int, processes: int, agent: str = "ddpg"
) -> Callable[[int, int], Rates]:
    """``processes`` forked processes, each training a population of ``size`` agents (DDPG,
    or ``agent="td3"``; one batched update per step for all, each agent its own env, noise
    and buffer), started together; agent-steps per wall second (slowest process) and per CPU
    second."""

    def run(steps: int, seed: int) -> Rates:
        args = [(size, steps, 1000 * seed + size * p, agent) for p in range(processes)]
        with multiprocessing.get_context("fork").Pool(processes) as pool:
            times = pool.map(_population_worker, args)
        n = size * processes * steps
        return {
            "wall": n / max(t["wall"] for t in times),
            "cpu": n / sum(t["cpu"] for t in times),
        }

    return run


def sb3_model(seed: int) -> Any:
    """SB3 DDPG configured like the paper (SB3 has one learning rate: the actor's optimiser
    is reset to ``actor_lr`` at every ``train`` call)."""
    from stable_baselines3 import DDPG as SB3DDPG
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.utils import update_learning_rate

    class PaperDDPG(SB3DDPG):  # type: ignore[misc]
        def _update_learning_rate(self, optimizers: Any) -> None:
            super()._update_learning_rate(optimizers)
            update_learning_rate(self.actor.optimizer, PAPER["actor_lr"])

    hidden = list(PAPER["hidden"])
    return PaperDDPG(
        "MlpPolicy",
        OmniPoseEnv(),
        learning_rate=PAPER["critic_lr"],
        buffer_size=PAPER["buffer_size"],
        learning_starts=PAPER["learning_starts"],
        batch_size=PAPER["batch_size"],
        tau=PAPER["tau"],
        gamma=PAPER["gamma"],
        train_freq=1,
        gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(ACT_DIM), PAPER["noise_sigma"] * np.ones(ACT_DIM)),
        policy_kwargs={"net_arch": {"pi": hidden, "qf": hidden}, "activation_fn": torch.nn.Tanh},
        seed=seed,
        device="cpu",
        verbose=0,
    )


def sb3_run(steps: int, seed: int) -> Rates:
    model = sb3_model(seed)
    model.learn(PAPER["learning_starts"])  # random-action warm-up, not timed
    with Timer() as t:
        model.learn(steps, reset_num_timesteps=False)
    return t.rates(steps)


VARIANTS: dict[str, Callable[[int, int], Rates]] = {
    "omniexp": omniexp_variant("manual"),
    "omniexp_autograd": omniexp_variant("autograd"),
    "sb3": sb3_run,
    "population": population_variant(8, 2),
    "omniexp_td3": omniexp_variant("manual", "td3"),
    "population_td3": population_variant(8, 2, "td3"),
}
#: The population variants, by the agent they train.
POPULATION_AGENTS = {"population": "ddpg", "population_td3": "td3"}

# -- components ----------------------------------------------------------------------------


def rate(fn: Callable[[], object], n: int) -> Rates:
    """Calls per wall / CPU second of ``fn`` over ``n`` calls (after 10 warm-up calls)."""
    for _ in range(10):
        fn()
    with Timer() as t:
        for _ in range(n):
            fn()
    return t.rates(n)


def env_step_rate(n: int) -> Rates:
    env = OmniPoseEnv()
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (n + 10, ACT_DIM)).astype(np.float32)
    it = iter(actions)

    def step() -> None:
        _, _, terminated, truncated, _ = env.step(next(it))
        if terminated or truncated:
            env.reset()

    return rate(step, n)


def filled_buffer(rng: np.random.Generator) -> ReplayBuffer:
    """A full buffer of transitions from random driving in the paper's env."""
    env = OmniPoseEnv()
    buf = ReplayBuffer(PAPER["buffer_size"], OBS_DIM, ACT_DIM)
    obs, _ = env.reset(seed=0)
    for _ in range(PAPER["buffer_size"]):
        a = rng.uniform(-1, 1, ACT_DIM).astype(np.float32)
        nxt, r, term, trunc, _ = env.step(a)
        buf.add(obs, a, r, nxt, term)
        obs = env.reset()[0] if term or trunc else nxt
    return buf


def update_rate(backend: str, buf: ReplayBuffer, n: int) -> Rates:
    torch.manual_seed(0)
    agent = make_agent(backend)
    rng = np.random.default_rng(0)
    return rate(lambda: agent.update(buf.sample(PAPER["batch_size"], rng)), n)


def act_rate(backend: str, n: int) -> Rates:
    agent = make_agent(backend)
    obs = np.array([2.0, 2.0, 0.0], dtype=np.float32)
    return rate(lambda: agent.act(obs), n)


def sb3_update_rate(n: int) -> Rates:
    """SB3's ``train(gradient_steps=1)``, what its loop calls once per env step."""
    model = sb3_model(0)
    model.learn(PAPER["learning_starts"] + 10)
    return rate(lambda: model.train(gradient_steps=1, batch_size=PAPER["batch_size"]), n)


def sb3_act_rate(n: int) -> Rates:
    model = sb3_model(0)
    obs = np.array([2.0, 2.0, 0.0], dtype=np.float32)
    return rate(lambda: model.predict(obs, deterministic=True), n)


def flops_per_update(obs_dim: int, act_dim: int, hidden: list[int], batch: int) -> int:
    """Matmul FLOPs of one DDPG update (2 per multiply-add), elementwise ops not counted.

    Per sample, with A / C the multiply-adds of one actor / critic forward and a1 / c1 those
    of their first layers: target mu'(s') and Q' (A + C), critic forward and backward
    (C + C weights + C - c1 inputs), actor forward, critic forward, critic input-gradient,
    actor backward (A + C + C + A weights + A - a1 inputs): 4A + 6C - a1 - c1.
    """

    def macs(sizes: list[int]) -> tuple[int, int]:
        pairs = list(itertools.pairwise(sizes))
        return sum(i * o for i, o in pairs), pairs[0][0] * pairs[0][1]

    a, a1 = macs([obs_dim, *hidden, act_dim])
    c, c1 = macs([obs_dim + act_dim, *hidden, 1])
    return 2 * batch * (4 * a + 6 * c - a1 - c1)


def matmul_gflops() -> dict[str, float]:
    """This machine's float32 matmul rate on 1 torch thread: a large square product (peak)
    and the update's own layer shapes (B = 64, 3-32-256-32-3)."""
    big = torch.rand(1024, 1024)
    n = 10
    big @ big
    start = time.perf_counter()
    for _ in range(n):
        big @ big
    peak = 2 * 1024**3 * n / (time.perf_counter() - start) / 1e9
    b = PAPER["batch_size"]
    sizes = [OBS_DIM + ACT_DIM, *PAPER["hidden"], 1]
    xs = [torch.rand(b, i) for i in sizes[:-1]]
    ws = [torch.rand(o, i) for i, o in itertools.pairwise(sizes)]
    flops = sum(2 * b * w.shape[0] * w.shape[1] for w in ws)
    reps = 2000
    start = time.perf_counter()
    for _ in range(reps):
        for x, w in zip(xs, ws, strict=True):
            torch.mm(x, w.t())
    at_shape = flops * reps / (time.perf_counter() - start) / 1e9
    return {"peak_1024": peak, "update_shapes": at_shape}


def _memory_probe(args: tuple[str, int]) -> dict[str, float]:
    """In a fresh (spawned) process: 300 learning steps of variant ``name``; its peak RSS
    [MB] (for a population: one worker, ``size`` agents) and the peak Python + numpy heap
    traced by tracemalloc [MB] (torch's allocator is not traced)."""
    name, size = args
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore")
    tracemalloc.start()
    if name in POPULATION_AGENTS:
        _population_worker((size, 300, 0, POPULATION_AGENTS[name]))
    else:
        VARIANTS[name](300, 0)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"peak_rss_mb": rss, "traced_peak_mb": tracemalloc.get_traced_memory()[1] / 1e6}


def peak_memory(name: str, size: int) -> dict[str, float]:
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.map(_memory_probe, [(name, size)])[0]


# -- main ----------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds (5)")
    parser.add_argument("--steps", type=int, default=2000, help="timed learning steps (2000)")
    parser.add_argument(
        "--variants", default=",".join(VARIANTS), help=f"comma list of {', '.join(VARIANTS)}"
    )
    parser.add_argument("--population-size", type=int, default=8, help="agents per process (8)")
    parser.add_argument("--processes", type=int, default=2, help="population processes (2)")
    parser.add_argument("--out", default="benchmarks/results/train.json", help="JSON path")
    args = parser.parse_args(argv)
    if args.population_size < 1 or args.processes < 1:
        parser.error("--population-size and --processes: must be >= 1")
    for name, agent in POPULATION_AGENTS.items():
        VARIANTS[name] = population_variant(args.population_size, args.processes, agent)
    names = [v for v in args.variants.split(",") if v]
    unknown = sorted(set(names) - set(VARIANTS))
    if unknown or args.rounds < 1 or args.steps < 1:
        parser.error(
            f"--variants: must be of {', '.join(VARIANTS)}, got {unknown}"
            if unknown
            else "--rounds and --steps: must be >= 1"
        )
    warnings.filterwarnings("ignore")
    torch.set_num_threads(1)

    per_round: dict[str, dict[str, list[float]]] = {n: {"wall": [], "cpu": []} for n in names}
    for r in range(args.rounds):
        order = names[r % len(names) :] + names[: r % len(names)]
        for name in order:
            sps = VARIANTS[name](args.steps, r)
            for clock in ("wall", "cpu"):
                per_round[name][clock].append(sps[clock])
            print(
                f"round {r + 1}/{args.rounds}  {name:<17} {sps['wall']:8.0f} env steps/s "
                f"({sps['cpu']:.0f} per CPU second)",
                flush=True,
            )
    median = {
        n: {clock: statistics.median(v) for clock, v in clocks.items()}
        for n, clocks in per_round.items()
    }

    buf = filled_buffer(np.random.default_rng(0))
    components = {
        "env_step_per_s": env_step_rate(5000),
        "update_per_s": {b: update_rate(b, buf, 300) for b in ("manual", "autograd")},
        "act_per_s": {b: act_rate(b, 2000) for b in ("manual", "autograd")},
    }
    if "sb3" in names:
        components["update_per_s"]["sb3"] = sb3_update_rate(200)
        components["act_per_s"]["sb3"] = sb3_act_rate(1000)
    flops = flops_per_update(OBS_DIM, ACT_DIM, PAPER["hidden"], PAPER["batch_size"])
    gflops = matmul_gflops()
    limit = {k: v * 1e9 / flops for k, v in gflops.items()}
    memory = {n: peak_memory(n, args.population_size) for n in names}

    result: dict[str, Any] = {
        "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])]),
        "machine": {
            "cpu": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            "torch": torch.__version__,
            "numpy": np.__version__,
            "torch_threads": torch.get_num_threads(),
        },
        "setup": {
            **PAPER,
            "timed_steps": args.steps,
            "rounds": args.rounds,
            "population_size": args.population_size,
            "population_processes": args.processes,
        },
        "env_steps_per_s": {"median": median, "per_round": per_round},
        "components": components,
        "flops_per_update": flops,
        "matmul_gflops": gflops,
        "flop_bound_updates_per_s": limit,
        "memory": memory,
    }
    if "sb3" in names:
        import stable_baselines3

        result["machine"]["stable_baselines3"] = stable_baselines3.__version__
        others = [n for n in names if n != "sb3"]
        result["ratio_vs_sb3"] = {
            n: {c: median[n][c] / median["sb3"][c] for c in ("wall", "cpu")} for n in others
        }
        result["ratio_vs_sb3_per_round"] = {
            n: [a / b for a, b in zip(per_round[n]["wall"], per_round["sb3"]["wall"], strict=True)]
            for n in others
        }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    summarise(result)
    print(f"written: {out}")
    return result


def summarise(res: dict[str, Any]) -> None:
    med = res["env_steps_per_s"]["median"]
    print(
        "\nenv steps/s (population: agent-steps/s, all processes), median over rounds, one "
        "update per step (wall clock | per CPU second):"
    )
    for name, v in med.items():
        line = f"  {name:<17} {v['wall']:8.0f} | {v['cpu']:8.0f}"
        ratio = res.get("ratio_vs_sb3", {}).get(name)
        if ratio:
            line += f"   {ratio['wall']:5.2f}x | {ratio['cpu']:5.2f}x SB3"
        print(line)
    c = res["components"]
    e = c["env_step_per_s"]
    print(f"env step alone:      {e['wall']:.0f}/s | {e['cpu']:.0f}/s")
    for key, label in (("update_per_s", "update alone:"), ("act_per_s", "act alone:")):
        print(
            f"{label:<20} "
            + "  ".join(f"{k} {v['wall']:.0f}/s | {v['cpu']:.0f}/s" for k, v in c[key].items())
        )
    g, lim = res["matmul_gflops"], res["flop_bound_updates_per_s"]
    print(
        f"FLOPs/update {res['flops_per_update'] / 1e6:.1f} M; matmul {g['peak_1024']:.0f} GFLOP/s "
        f"peak, {g['update_shapes']:.0f} at the update's shapes -> FLOP-bound limit "
        f"{lim['peak_1024']:.0f} / {lim['update_shapes']:.0f} updates/s"
    )
    print(
        "peak memory of one process (RSS | traced Python+numpy heap) [MB]: "
        + ", ".join(
            f"{k} {v['peak_rss_mb']:.0f} | {v['traced_peak_mb']:.1f}"
            for k, v in res["memory"].items()
        )
    )


if __name__ == "__main__":
    main()
