"""nox sessions: tests, lint, typecheck, smoke, ray, bench, peer, reproduce.

Every session installs the project into its own virtualenv with pinned torch (see
pyproject.toml); ``nox -s tests`` is the test command CI runs.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import nox

nox.options.sessions = ["lint", "tests"]
nox.options.reuse_existing_virtualenvs = True
PYTHON = "3.11"


def install(session: nox.Session, extras: str = "dev") -> None:
    session.install("-e", f".[{extras}]")


@nox.session(python=PYTHON)
def tests(session: nox.Session) -> None:
    """The fast test suite (a few minutes on 2 cores)."""
    install(session)
    session.run("pytest", "-n", "2", "--durations=15", *session.posargs)


@nox.session(python=PYTHON)
def lint(session: nox.Session) -> None:
    """ruff check and ruff format --check."""
    session.install("ruff==0.17.7")  # pinned: formatting rules change between releases
    session.run("ruff", "check", ".")
    session.run("ruff", "format", "--check", ".")


@nox.session(python=PYTHON)
def typecheck(session: nox.Session) -> None:
    """mypy on the package."""
    install(session)
    session.run("mypy", "omniexp")


@nox.session(python=PYTHON)
def smoke(session: nox.Session) -> None:
    """A tiny single run, a 2x2 sweep (reward.k3 x seed) and the report over it.

    Outputs go to .nox/smoke/tmp/smoke/; extra arguments are overrides for both runs,
    e.g. ``nox -s smoke -- hydra/launcher=parallel``. The budgets are conf/experiment/smoke.yaml's
    (``experiment=smoke``).
    """
    install(session)
    out = Path(session.create_tmp()).resolve() / "smoke"
    shutil.rmtree(out, ignore_errors=True)
    run = ["python", "-m", "omniexp.run"]
    overrides = ["experiment=smoke", *session.posargs]
    session.run(*run, *overrides, f"hydra.run.dir={out / 'run'}")
    sweep = ["reward.k3=5,20", "seed=0,1", f"hydra.sweep.dir={out / 'sweep'}"]
    session.run(*run, "-m", *overrides, *sweep)
    session.run("python", "-m", "omniexp.report", str(out / "sweep"), "--out", str(out / "report"))


def objectives(sweep: Path) -> dict[str, float]:
    """Job folder (relative to ``sweep``) -> the objective its status.json recorded."""
    return {
        str(p.parent.relative_to(sweep)): json.loads(p.read_text())["objective"]
        for p in sorted(sweep.rglob("status.json"))
    }


@contextlib.contextmanager
def ray_head(session: nox.Session, env: dict[str, str]) -> Iterator[str]:
    """A Ray cluster started as an operator would (``ray start --head``) on this machine;
    yields its address and stops it (SIGTERM to ``ray start --block`` stops its processes)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    ray_bin, full_env = str(Path(session.bin) / "ray"), {**os.environ, **env}
    args = ["start", "--head", "--block", f"--port={port}", "--node-ip-address=127.0.0.1"]
    head = subprocess.Popen(
        [ray_bin, *args, "--num-cpus=2", "--include-dashboard=false"], env=full_env
    )
    try:
        deadline = time.monotonic() + 120
        status = [ray_bin, "status", f"--address=127.0.0.1:{port}"]
        while subprocess.call(status, env=full_env, stdout=subprocess.DEVNULL) != 0:
            if head.poll() is not None or time.monotonic() > deadline:
                session.error("ray start --head did not come up")
            time.sleep(1)
        yield f"127.0.0.1:{port}"
    finally:
        head.terminate()
        head.wait(timeout=120)


@nox.session(python=PYTHON)
def ray(session: nox.Session) -> None:
    """A 2-job smoke sweep on Ray (``hydra/launcher=ray``, the ``[ray]`` extra): on the local
    cluster the preset starts, and on a running cluster (``ray start --head``) through
    ``hydra.launcher.ray.init.address``; both must give the basic launcher's objectives.

    Outputs go to .nox/ray/tmp/ray/; extra arguments are overrides for all sweeps.
    """
    install(session, "ray")
    out = Path(session.create_tmp()).resolve() / "ray"
    shutil.rmtree(out, ignore_errors=True)
    sweep = ["python", "-m", "omniexp.run", "-m", "experiment=smoke", "seed=0,1", *session.posargs]
    session.run(*sweep, f"hydra.sweep.dir={out / 'basic'}")
    # Ray refuses a temp dir inside a virtualenv (nox's TMPDIR is); its sockets need a short path
    env = {"RAY_TMPDIR": tempfile.mkdtemp(prefix="omniexp-ray-")}
    on_ray = [*sweep, "hydra/launcher=ray"]
    try:
        no_dashboard = "+hydra.launcher.ray.init.include_dashboard=false"
        session.run(*on_ray, no_dashboard, f"hydra.sweep.dir={out / 'local'}", env=env)
        with ray_head(session, env) as address:
            session.run(
                *on_ray,
                f"hydra.launcher.ray.init.address={address}",
                f"hydra.sweep.dir={out / 'cluster'}",
                env=env,
            )
    finally:
        shutil.rmtree(env["RAY_TMPDIR"], ignore_errors=True)
    basic = objectives(out / "basic")
    session.log(f"basic:   {basic}")
    for name in ("local", "cluster"):
        found = objectives(out / name)
        session.log(f"{name + ':':8s} {found}")
        if len(basic) != 2 or found != basic:
            session.error(f"the Ray sweep ({name}) objectives differ from the basic launcher's")


@nox.session(python=PYTHON)
def bench(session: nox.Session) -> None:
    """Training speed vs Stable-Baselines3 DDPG, same work (benchmarks/README.md): the loop
    and its parts, the FLOP bounds, and end to end (three rounds of full default runs).

    ``nox -s bench -- solve [options]``: only the time to solve against the SB3 peer
    (benchmarks/bench_solve.py; hours)."""
    install(session)
    if session.posargs[:1] == ["solve"]:
        session.run("python", "benchmarks/bench_solve.py", *session.posargs[1:])
        return
    session.run("python", "benchmarks/bench_env.py")
    session.run("python", "benchmarks/bench_train.py", *session.posargs)
    session.run("python", "benchmarks/bench_bounds.py")
    session.run("python", "benchmarks/bench_end_to_end.py")


@nox.session(python=PYTHON)
def peer(session: nox.Session) -> None:
    """The SB3 peer of experiment=any_pose (benchmarks/peer_sb3.py): SAC + HER trained on the
    same randomized task, then judged by ``python -m omniexp.evaluate`` on the same test set.

    ``nox -s peer -- --steps 2000 --seed 0``; arguments go to the script (``--steps``
    defaults to any_pose's budget, 1M env steps: hours). The run folder is
    multirun/peer/seed_<S>/ unless ``--out`` says. A budget longer than a machine session:
    ``-- --seed 0 --max-minutes 150 --checkpoint-minutes 30``, then ``-- --seed 0 --resume``
    (with ``--max-minutes`` again) in the next one.
    """
    install(session)
    args = list(session.posargs)
    if "--out" not in args:
        seed = args[args.index("--seed") + 1] if "--seed" in args[:-1] else "0"
        args += ["--out", f"multirun/peer/seed_{seed}"]
    session.run("python", "benchmarks/peer_sb3.py", *args)


#: The obstacle layouts (besides the paper's, layout 0) experiment=best and the floor run on.
BEST_LAYOUTS = "env.obstacles.layout_seed=" + ",".join(
    str(n) for n in (*range(100, 120), *range(126, 136))
)
#: experiment=any_pose is row a27 (a8 with a critic LayerNorm, gamma = 0.98, 3-step returns,
#: a [256, 256] critic and a batch of 256); each earlier row is the preset without what the
#: later rows add (docs/results.md, "One policy for any pose"): a8 = 16 robots, 1M
#: robot-steps, the last target actor (the preset from 5cdefef), a9 = a8 at twice the
#: budget, a10-a13 = a8 plus one option each, a14-a19 = a12 plus one option each, a21-a26 =
#: a20 plus one option each, a28 on = a27 plus one option each; a7 = one robot with one
#: update per step, 500k steps (the preset from f2d22d7 to a8), a4 = a7 with the
#: validation-selected online actor instead of the last target actor, a2 = HER without the
#: finer goal features and the selection, a1 the curriculum without HER, a0 neither.
ANY_POSE_A27: list[str] = []  # the preset itself
#: the batch of 128 every row before a27 has
BATCH_128 = "agent.batch_size=128"
#: a27 without its larger batch: row a24
ANY_POSE_A24 = [BATCH_128]
#: the paper's critic, [32, 256, 32], which every row before a24 has
NARROW_CRITIC = "network.critic_hidden=[32,256,32]"
#: a24 without its wider critic: row a20
ANY_POSE_A20 = [BATCH_128, NARROW_CRITIC]
#: a20 without its three options: row a8
ANY_POSE_A8 = [
    BATCH_128,
    NARROW_CRITIC,
    "network.critic_layer_norm=false",
    "agent.gamma=0.99",
    "agent.n_step=1",
]
ANY_POSE_A9 = [
    *ANY_POSE_A8,
    "trainer.total_steps=2000000",
    "trainer.eval_interval=200000",
    "trainer.checkpoint_interval=1000000",
]
#: Rows a10-a13: a8 plus one option each (a10 stopped after seeds 0-1; a13 run on seeds 0-1
#: as a screen). Rows a14 on: a12 plus one option each, screens on seeds 0-1.
ANY_POSE_A10 = [*ANY_POSE_A8, "state.n_obstacles=4", "state.sensing_range=4.0"]
ANY_POSE_A11 = [
    BATCH_128,
    NARROW_CRITIC,
    "network.critic_layer_norm=false",
    "agent.gamma=0.995",
    "agent.n_step=1",
]
ANY_POSE_A12 = [BATCH_128, NARROW_CRITIC, "agent.gamma=0.99", "agent.n_step=1"]
ANY_POSE_A13 = [*ANY_POSE_A8, "state.sense_walls=true"]
ANY_POSE_A14 = [*ANY_POSE_A12, "agent.policy_noise=0.05"]
#: the goal's band, 0.02 m and 1 deg, for the bonus and the stop (termination follows reward)
ANY_POSE_A15 = [*ANY_POSE_A12, "reward.position_tol=0.02", "reward.orientation_tol_deg=1"]
ANY_POSE_A16 = [BATCH_128, "agent.gamma=0.99", "agent.n_step=1"]  # a12, [256, 256] critic
ANY_POSE_A17 = [BATCH_128, NARROW_CRITIC, "agent.n_step=1"]  # a12 with gamma = 0.98
#: a17 at twice the budget (its validation collisions still fell at 1M robot-steps)
ANY_POSE_A19 = [*ANY_POSE_A17, "trainer.total_steps=2000000"]
#: Rows a21-a26: a20 plus one option each, screens on seeds 0-1.
ANY_POSE_A21 = [*ANY_POSE_A20, "agent.n_step=5"]
#: the nearest edge of the map sensed as well (a13's option, on a20)
ANY_POSE_A22 = [*ANY_POSE_A20, "state.sense_walls=true"]
#: a replay buffer twice as long (the last 600k robot-steps, each with its 4 relabelled goals)
ANY_POSE_A23 = [*ANY_POSE_A20, "agent.buffer_size=3000000"]
#: one update per 2 robot-steps instead of 4
ANY_POSE_A25 = [*ANY_POSE_A20, "trainer.updates_per_step=0.5"]
#: wheel speed = limit * sign(a) |a|^3: the small corrections at the target a wider window
ANY_POSE_A26 = [*ANY_POSE_A20, "action.power=3"]
#: Rows a27 on: a24 plus one option each (a27, a batch of 256, is the preset since it met its
#: rule); rows a28 on: a27 plus one option each, screens on seeds 0-1.
#: a27 sensing the map's nearest edge (a22's option; a27's unsafe episodes mostly leave the map)
ANY_POSE_A28 = [*ANY_POSE_A27, "state.sense_walls=true"]
#: a27 paid for progress along the shortest path around the obstacles instead of the straight
#: line (a27's stalls sit in front of passages too narrow for it on the straight line); HER
#: keeps only the copies whose target is in sight, where the two distances are the same
ANY_POSE_A29 = [
    *ANY_POSE_A27,
    "reward.terms.progress.distance=path",
    "agent.her.line_of_sight=true",
]
#: a29 whose collision steps pay no progress, so HER keeps the copies whose return reads a
#: collision pose (a29 drops them all: that pose sees no target)
ANY_POSE_A30 = [*ANY_POSE_A29, "reward.terms.progress.crash_progress=false"]
#: a30 observing a planner's way round: the body-frame direction in which the shortest
#: collision-free path to the target leaves the robot and its detour (a27's stalls face
#: obstacles whose way round the two nearest-obstacle readings do not show)
ANY_POSE_A31 = [*ANY_POSE_A30, "state.path_direction=true"]
#: a30 whose path keeps 0.1 m from obstacles and the map's edge (a30's collisions skim
#: obstacles along the zero-clearance path; passages under 0.45 m count as closed)
ANY_POSE_A32 = [*ANY_POSE_A30, "reward.terms.progress.clearance=0.1"]
#: a27 learned by SAC (omniexp/agents/sac.py: a squashed Gaussian actor, entropy tuned toward
#: -3 nats) instead of TD3, the rest a27's: its learning rates (1e-3 both; the temperature's
#: is the actor's), gamma, tau, 3-step returns, HER, batch, buffer, nets, updates per step. It
#: explores by sampling its policy (a27: Gaussian noise of std 0.5 decaying to 0.05), and
#: ships the last Polyak-averaged actor as a27 does
ANY_POSE_A33 = [
    *ANY_POSE_A27,
    "agent=sac",
    "agent.critic_lr=1.0e-3",
    "agent.noise.sigma0=0",
    "agent.noise.sigma_min=0",
]
#: a27 whose HER keeps only the copies with the target in straight sight (a29-a32's filter,
#: alone, with a27's Euclidean progress): does the filter bring a29-a32's blocked-line
#: collisions? (it halves the buffer's transitions with the target behind an obstacle)
ANY_POSE_A34 = [*ANY_POSE_A27, "agent.her.line_of_sight=true"]
#: a27 at twice the budget (the issue's "longer budget" on the preset; a9 and a19 measured it
#: on older presets, without the critic LayerNorm, the [256, 256] critic or batch 256). The
#: committed runs continue a27's 1M-step checkpoints (extensions.json); nothing in training
#: reads total_steps but the stop
ANY_POSE_A35 = [*ANY_POSE_A27, "trainer.total_steps=2000000"]
#: a27 with lambda = 0.01 * mean(u^2) in the actor loss, u its pre-tanh output: a27's actor
#: holds 67% of its outputs at |u| > 3, where the tanh passes < 1% of the critic's gradient
#: (report.saturation); with a27's |dQ/da| ~ 1 the penalty balances the critic near |u| ~ 2.7
ANY_POSE_A36 = [*ANY_POSE_A27, "agent.preactivation_penalty=0.01"]
#: a36 sensing the map's nearest edge (a28's state): a27's critic cannot see the edge (no
#: heading), a28's sees it but its saturated actor does not follow; both fixed together
ANY_POSE_A37 = [*ANY_POSE_A36, "state.sense_walls=true"]
#: a27 with SB3 TD3's [256, 256] actor instead of the paper's [32, 256, 32]: before a27's
#: collisions and exits its critic rates some action 1-2.8 above the actor's, where it rates
#: one 0.1-0.2 above it along successful episodes (report.foresight): the actor falls short
#: of its critic in those rare states
ANY_POSE_A39 = [*ANY_POSE_A27, "network.actor_hidden=[256,256]"]
ANY_POSE_A40 = [*ANY_POSE_A27, "agent.search_samples=32", "agent.search_states=32"]
#: a27 whose collision and leaving the map cost 300 instead of the paper's 100 (the bonus's
#: size): its unsafe rate, not its within-goal rate, is what keeps it from the goal
ANY_POSE_A41 = [*ANY_POSE_A27, "reward.r1=-300", "reward.r2=-300"]
#: a41 sensing the map's nearest edge: a41's price halved the collisions (obstacles are
#: sensed) and doubled the exits (the edge is not)
ANY_POSE_A42 = [*ANY_POSE_A41, "state.sense_walls=true"]
#: a27 sensing the clearance along the line to the target: 17 of a27's 21 colliding
#: squeezes were between two sensed obstacles, whose sizes (so the gap) the state lacks
ANY_POSE_A43 = [*ANY_POSE_A27, "state.sense_ahead=true"]
#: a27 trained inside the safety filter (omniexp/env/safety.py): behind the filter a27's
#: policies never crash but stall in 4.1% of the episodes; inside it a policy can learn
#: where the filter lets it slide past an obstacle
ANY_POSE_A44 = [*ANY_POSE_A27, "env.safety_filter.enabled=true"]
ANY_POSE_A45 = [
    *ANY_POSE_A44,
    "+reward.terms.safety={_target_:omniexp.env.rewards.SafetyInterventionPenalty,c:10.0}",
]
#: a27 with an actor update at every critic update instead of every second (the targets still
#: follow every second critic update, as a27's): before a27's unsafe ends its critic rates
#: some action 1-2.8 above the actor's (report.foresight), and neither a wider actor (a39)
#: nor an unsaturated one (a36, a33) closed that gap; twice the actor's steps at the same data
ANY_POSE_A46 = [*ANY_POSE_A27, "agent.policy_delay=1", "agent.target_update_interval=2"]
#: a27 with a target-distance curriculum (the issue's "a curriculum on target distance", the one
#: named option without a row): each robot's first 100 training episodes have start and
#: target at most 2 m apart, the bound growing linearly to the map's diagonal (evaluation
#: episodes are never bounded); near targets pay the pose bonus from the first episodes
ANY_POSE_A47 = [
    *ANY_POSE_A27,
    "env.task.distance_curriculum_episodes=100",
    "env.task.curriculum_start_distance=2.0",
]
#: a27 with tight tasks oversampled: 30% of the training tasks have their start or target
#: within 0.25 m of an obstacle or edge (about 37% of the training tasks then have less than
#: 0.25 m of room, against a tenth of the plain distribution, where a27 ends unsafe in 5.4%)
ANY_POSE_A51 = [*ANY_POSE_A27, "env.task.tight_fraction=0.3", "env.task.tight_margin=0.25"]
ANY_POSE_A18 = [
    *ANY_POSE_A12,
    "+reward.terms.near_target={_target_:omniexp.env.rewards.NearTargetPenalty,c:2.0,radius:0.1}",
]
ANY_POSE_A7 = [
    *ANY_POSE_A8,
    "env.num_envs=1",
    "trainer.updates_per_step=1",
    "env.task.obstacle_curriculum_episodes=500",
    "trainer.total_steps=500000",
    "trainer.eval_interval=25000",
    "trainer.checkpoint_interval=50000",
]
ANY_POSE_A4 = [*ANY_POSE_A7, "trainer.final_policy=best", "trainer.candidate_actors=[online]"]
ANY_POSE_A2 = [
    *ANY_POSE_A7,
    "state.fine_position_scale=0.2",
    "state.fine_orientation_scale_deg=10",
    "trainer.final_policy=last",
    "trainer.candidate_actors=[online]",
]
ANY_POSE_A1 = [*ANY_POSE_A2, "agent.her.goals=0", "agent.buffer_size=300000"]
ANY_POSE_A0 = [*ANY_POSE_A1, "env.task.obstacle_curriculum_episodes=0"]
#: The sweeps behind docs/results.md: (folder under multirun/reproduce, entry module, overrides).
REPRODUCE = [
    ("table5", "omniexp.run", ["experiment=table5"]),
    (
        "table5_scaled",
        "omniexp.run",
        ["experiment=table5", "state.normalize=true", "reward.scale=0.01"],
    ),
    ("table6", "omniexp.run", ["experiment=table6", "seed=0"]),
    # experiment=best as its ablation row (ablation=a11_long_episodes is experiment=best plus
    # the row's metadata; tests/test_report_ablation.py checks it): 10 seeds on layout 0; seed
    # 0 on layouts 100-119 (100-109 set the step budget, 110-119 the episode length) and on
    # layouts 126-135 that nothing was tuned on
    ("best", "omniexp.run", ["ablation=a11_long_episodes", "seed=range(0,10)"]),
    ("best_layouts", "omniexp.run", ["ablation=a11_long_episodes", "seed=0", BEST_LAYOUTS]),
    # experiment=best on the Table 6 targets, one seed per target as the paper has
    (
        "table6_best",
        "omniexp.run",
        ["ablation=a11_long_episodes", "env.target.2=range(30,301,30)", "seed=0"],
    ),
    (
        "floor",
        "omniexp.floor",
        [BEST_LAYOUTS.replace("=", "=0,", 1)],
    ),
    ("floor_table6", "omniexp.floor", ["env.target.2=range(30,301,30)"]),
    # the ablation table: conf/ablation/ a0_paper ... a8_fine_state on seeds 2-4 (the three
    # of the planned 0-4 that fit in the session; docs/results.md), a9_select_best on seeds
    # 0-9 and a10_budget on seeds 0-9, next to the 10 seeds of a11_long_episodes ("best"
    # above), reported with --format ablation
    ("ablation", "omniexp.run", ["ablation=glob(a*,exclude=[a9*,a10*,a11*])", "seed=range(2,5)"]),
    ("select_best", "omniexp.run", ["ablation=a9_select_best", "seed=range(0,10)"]),
    ("budget", "omniexp.run", ["ablation=a10_budget", "seed=range(0,10)"]),
    # step 10 (500-step episodes) on layouts 100-119, seed 0: the "step 10" comparisons of the
    # layout tables and of the random-start table
    (
        "budget_layouts",
        "omniexp.run",
        ["ablation=a10_budget", "seed=0", "env.obstacles.layout_seed=range(100,120)"],
    ),
    # "The first (2026-12-14) configuration without obstacles": ablation step 6 on the empty map
    (
        "empty_first",
        "omniexp.run",
        ["ablation=a6_td3", "env=empty", "trainer.total_steps=50000", "seed=range(0,10)"],
    ),
    # under the evaluation protocol (test episodes from random starts, held-out layouts):
    # experiment=best and its any-start variant on the paper's map, the any-pose policy with
    # and without the obstacle curriculum
    ("protocol_best", "omniexp.run", ["experiment=best", "seed=range(0,2)"]),
    ("protocol_any_start", "omniexp.run", ["experiment=paper_map_any_start", "seed=range(0,4)"]),
    (
        "protocol_any_start_300k",
        "omniexp.run",
        ["experiment=paper_map_any_start", "trainer.total_steps=300000", "seed=range(0,4)"],
    ),
    # experiment=any_pose (row a24), row a20 (the preset before it), row a8 and the rows on
    # a8, a12 and a20, rows a3 / a4 (the last and the selected online actor of one-robot
    # runs that train exactly as a7's) and the earlier rows a0-a2, each the preset minus what
    # the later rows add, or plus one option
    ("any_pose", "omniexp.run", ["experiment=any_pose", "seed=range(0,5)"]),
    ("any_pose_a20", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A20, "seed=range(0,5)"]),
    ("any_pose_a8", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A8, "seed=range(0,5)"]),
    ("any_pose_a9", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A9, "seed=range(0,5)"]),
    ("any_pose_a10", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A10, "seed=range(0,2)"]),
    ("any_pose_a11", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A11, "seed=range(0,5)"]),
    ("any_pose_a12", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A12, "seed=range(0,5)"]),
    ("any_pose_a13", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A13, "seed=range(0,2)"]),
    ("any_pose_a14", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A14, "seed=range(0,2)"]),
    ("any_pose_a15", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A15, "seed=range(0,5)"]),
    ("any_pose_a16", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A16, "seed=range(0,2)"]),
    ("any_pose_a17", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A17, "seed=range(0,5)"]),
    ("any_pose_a19", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A19, "seed=range(0,5)"]),
    ("any_pose_a21", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A21, "seed=range(0,5)"]),
    ("any_pose_a22", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A22, "seed=range(0,2)"]),
    ("any_pose_a23", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A23, "seed=range(0,2)"]),
    ("any_pose_a25", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A25, "seed=range(0,2)"]),
    ("any_pose_a26", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A26, "seed=range(0,2)"]),
    ("any_pose_a24", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A24, "seed=range(0,5)"]),
    ("any_pose_a28", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A28, "seed=range(0,2)"]),
    ("any_pose_a29", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A29, "seed=range(0,2)"]),
    ("any_pose_a30", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A30, "seed=range(0,2)"]),
    ("any_pose_a31", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A31, "seed=range(0,2)"]),
    ("any_pose_a32", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A32, "seed=range(0,2)"]),
    ("any_pose_a33", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A33, "seed=range(0,2)"]),
    ("any_pose_a34", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A34, "seed=range(0,2)"]),
    ("any_pose_a35", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A35, "seed=range(0,2)"]),
    ("any_pose_a36", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A36, "seed=range(0,2)"]),
    ("any_pose_a37", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A37, "seed=range(0,2)"]),
    ("any_pose_a39", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A39, "seed=range(0,2)"]),
    ("any_pose_a40", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A40, "seed=range(0,2)"]),
    ("any_pose_a41", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A41, "seed=range(0,2)"]),
    ("any_pose_a42", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A42, "seed=range(0,2)"]),
    ("any_pose_a43", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A43, "seed=range(0,2)"]),
    ("any_pose_a44", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A44, "seed=range(0,2)"]),
    ("any_pose_a45", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A45, "seed=range(0,2)"]),
    ("any_pose_a46", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A46, "seed=range(0,2)"]),
    ("any_pose_a47", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A47, "seed=range(0,2)"]),
    ("any_pose_a51", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A51, "seed=range(0,2)"]),
    # row a49: a28's configuration at five seeds, for the critics' vote (python -m omniexp.ensemble)
    ("any_pose_a49", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A28, "seed=range(0,5)"]),
    # row a50: the preset at seeds 5-9, a second five-seed vote disjoint from a48's (seeds 0-4)
    ("any_pose_a50", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A27, "seed=range(5,10)"]),
    ("any_pose_a18", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A18, "seed=range(0,2)"]),
    ("any_pose_a4", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A4, "seed=range(0,5)"]),
    ("any_pose_a2_her", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A2, "seed=range(0,2)"]),
    (
        "any_pose_a1_curriculum",
        "omniexp.run",
        ["experiment=any_pose", *ANY_POSE_A1, "seed=range(0,2)"],
    ),
    ("any_pose_a0", "omniexp.run", ["experiment=any_pose", *ANY_POSE_A0, "seed=range(0,2)"]),
]
#: Sweeps that share a folder with another one (name -> folder under multirun/reproduce).
SWEEP_FOLDER = {"best": "ablation", "select_best": "ablation", "budget": "ablation"}
#: docs/results.md "The selected policies from random start poses", one row each: (row, folder
#: under multirun/reproduce, glob of its run folders), run as ``nox -s reproduce -- robustness``
#: after the sweeps (``python -m omniexp.robustness <runs> --starts 20``).
ROBUSTNESS = [
    ("best, layout 0, seeds 0-9", "ablation", "ablation=a11_long_episodes/seed=*"),
    ("best, layouts 126-135", "best_layouts", "*layout_seed=1[23][0-9]/seed=0"),
    ("best, layouts 100-109", "best_layouts", "*layout_seed=10[0-9]/seed=0"),
    ("best, layouts 110-119", "best_layouts", "*layout_seed=11[0-9]/seed=0"),
    ("step 10, layout 0, seeds 0-9", "ablation", "ablation=a10_budget/seed=*"),
    ("step 10, layouts 100-109", "budget_layouts", "*layout_seed=10[0-9]/seed=0"),
    ("step 10, layouts 110-119", "budget_layouts", "*layout_seed=11[0-9]/seed=0"),
]


@nox.session(python=PYTHON)
def reproduce(session: nox.Session) -> None:
    """docs/results.md at full budget: Tables 5 and 6, the best configuration on the paper's
    layout and on 30 other layouts, the ablation, the reference-controller floor, and their
    reports.

    Long (about five hours on 2 cores, measured when only the DDPG sweeps trained as
    populations; DDPG and TD3 sweeps now both do). ``nox -s reproduce -- table5 best`` runs
    only the named sweeps (``robustness``: the random-start rows over the sweeps' folders);
    finished jobs are skipped on a re-run.
    """
    install(session)
    wanted = set(session.posargs)
    root = Path("multirun/reproduce")
    for name, module, overrides in REPRODUCE:
        if wanted and name not in wanted:
            continue
        launcher = (
            []
            if module == "omniexp.floor"
            else [
                "hydra/launcher=population",
                "hydra.launcher.population_size=10",
                "trainer.skip_done=true",
                "trainer.progress=false",
            ]
        )
        sweep_dir = root / SWEEP_FOLDER.get(name, name)
        session.run(
            "python", "-m", module, "-m", *overrides, *launcher, f"hydra.sweep.dir={sweep_dir}"
        )
        fmt = ["--format", "paper"] if name.startswith("table") else []
        fmt = ["--format", "ablation"] if sweep_dir.name == "ablation" else fmt
        session.run("python", "-m", "omniexp.report", str(sweep_dir), *fmt)
    if wanted and "robustness" not in wanted:
        return
    for row, folder, pattern in ROBUSTNESS:
        runs = sorted(str(p) for p in (root / folder).glob(pattern))
        if not runs:
            session.warn(f"robustness, {row}: no runs under {root / folder}/{pattern}; skipped")
            continue
        session.log(f"robustness, {row}")
        session.run("python", "-m", "omniexp.robustness", *runs, "--starts", "20")
