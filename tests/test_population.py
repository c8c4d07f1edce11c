"""Population training computes, for every member, exactly what its single run computes, and
writes the same run directory; the launcher groups compatible sweep jobs."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from conftest import TINY, run_cli
from omegaconf import DictConfig
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from test_speed_equivalence import make_batch, tensors

from omniexp.agents.ddpg import DDPG, TD3
from omniexp.agents.replay import ReplayBuffer
from omniexp.population.launcher import check_settings, plan, population_key
from omniexp.population.learner import PopulationDDPG, PopulationTD3, _lr_runs
from omniexp.population.member import build_member
from omniexp.population.trainer import PopulationTrainer
from omniexp.run import train as single_run

#: Values that measure time, not what was computed.
TIMING = {"wall_time_s", "steps_per_second"}


def test_stacked_learner_matches_single_agents_bit_for_bit() -> None:
    lrs = [(1e-4, 1e-3), (1e-4, 1e-3), (3e-4, 1e-3), (1e-4, 2e-3)]

    def agent(k: int) -> DDPG:
        torch.manual_seed(k)
        return DDPG(3, 3, actor_lr=lrs[k][0], critic_lr=lrs[k][1])

    singles = [agent(k) for k in range(len(lrs))]
    members = [agent(k) for k in range(len(lrs))]
    population = PopulationDDPG(members)
    rngs = [np.random.default_rng(k) for k in range(len(lrs))]
    for _ in range(6):
        batches = [make_batch(r) for r in rngs]
        assert population.update(batches) == [
            a.update(b) for a, b in zip(singles, batches, strict=True)
        ]
    for single, member in zip(singles, members, strict=True):
        a, b = tensors(single), tensors(member)
        assert all(torch.equal(a[k], b[k]) for k in a), [
            k for k in a if not torch.equal(a[k], b[k])
        ]
        assert member.updates == single.updates == 6
    obs = np.random.default_rng(0).uniform(0, 10, (len(lrs), 3)).astype(np.float32)
    greedy = population.act(obs)
    assert greedy.shape == (len(lrs), 3)
    np.testing.assert_array_equal(
        greedy, np.stack([a.act(o) for a, o in zip(singles, obs, strict=True)])
    )
    assert not torch.equal(members[0].actor.net[0].weight, members[1].actor.net[0].weight)


@pytest.mark.parametrize(
    ("size", "activation"), [(1, "tanh"), (12, "tanh"), (5, "relu"), (5, "elu"), (5, "silu")]
)
def test_stacked_learner_is_exact_for_other_sizes_and_activations(
    size: int, activation: str
) -> None:
    """Updates, targets and greedy actions of populations of 1 to 12 members (act at B = 1
    mixes batched, split and looped products), with in-place and out-of-place activations."""

    def agent(k: int) -> DDPG:
        torch.manual_seed(100 + k)
        return DDPG(3, 3, activation=activation)

    singles = [agent(k) for k in range(size)]
    population = PopulationDDPG([agent(k) for k in range(size)])
    rngs = [np.random.default_rng(k) for k in range(size)]
    for _ in range(3):
        batches = [make_batch(r) for r in rngs]
        y = population.target(batches)
        for k, (a, b) in enumerate(zip(singles, batches, strict=True)):
            assert torch.equal(y[k], a.target(b))
        assert population.update(batches) == [
            a.update(b) for a, b in zip(singles, batches, strict=True)
        ]
        obs = rngs[0].uniform(0, 10, (size, 3)).astype(np.float32)
        np.testing.assert_array_equal(
            population.act(obs), np.stack([a.act(o) for a, o in zip(singles, obs, strict=True)])
        )
    for single, member in zip(singles, population.agents, strict=True):
        a, b = tensors(single), tensors(member)
        assert all(torch.equal(a[k], b[k]) for k in a)


def _seeded_generators(n: int) -> tuple[list[torch.Tensor], list[torch.Generator]]:
    """Member k's torch RNG state (seed 50 + k) as a state for torch's global RNG and as a
    generator holding the same state."""
    states, gens = [], []
    for k in range(n):
        states.append(torch.Generator().manual_seed(50 + k).get_state())
        gens.append(torch.Generator())
        gens[-1].set_state(states[-1])
    return states, gens


@pytest.mark.parametrize(
    ("size", "activation", "batch", "kwargs"),
    [
        (3, "tanh", 64, {"target_update_interval": 2, "grad_clip": 0.5}),
        (2, "relu", 50, {}),  # (K, 50, 3) buffers are padded, not contiguous
        (1, "tanh", 64, {"policy_delay": 3}),
        (2, "elu", 64, {"n_critics": 1, "noise_clip": 0.1}),
        (2, "tanh", 64, {"policy_noise": 0.0}),  # no smoothing: no generator, no draw
    ],
)
def test_td3_population_matches_single_agents_bit_for_bit(
    size: int, activation: str, batch: int, kwargs: dict[str, Any]
) -> None:
    """Twin critics (the min in the target), target-policy smoothing noise, policy delay and
    delayed target updates: every member's statistics, targets, greedy actions, weights, Adam
    moments and torch RNG state equal its single run's (which draws its smoothing noise from
    torch's global RNG); members differ in their learning rates."""
    lrs = [(1e-4, 1e-3), (1e-4, 1e-3), (3e-4, 2e-3)]

    def agent(k: int) -> TD3:
        torch.manual_seed(200 + k)
        a_lr, c_lr = lrs[k]
        return TD3(3, 3, activation=activation, actor_lr=a_lr, critic_lr=c_lr, **kwargs)

    singles = [agent(k) for k in range(size)]
    states, gens = _seeded_generators(size)
    smoothing = kwargs.get("policy_noise", 0.2) > 0
    population = PopulationTD3([agent(k) for k in range(size)], gens if smoothing else None)
    rngs = [np.random.default_rng(k) for k in range(size)]

    def single(k: int, fn: Callable[[], Any]) -> Any:
        """``fn()`` with torch's global RNG in member k's state."""
        torch.set_rng_state(states[k])
        out = fn()
        states[k] = torch.get_rng_state()
        return out

    saw_actor_update = saw_critic_only = False
    for step in range(7):
        batches = [make_batch(r, size=batch) for r in rngs]
        if step % 3 == 0:
            y = population.target(batches)
            for k, (a, b) in enumerate(zip(singles, batches, strict=True)):
                assert torch.equal(y[k], single(k, lambda a=a, b=b: a.target(b))), k
        stats = population.update(batches)
        want = [
            single(k, lambda a=a, b=b: a.update(b))
            for k, (a, b) in enumerate(zip(singles, batches, strict=True))
        ]
        assert stats == want, step
        saw_actor_update |= "actor_loss" in want[0]
        saw_critic_only |= "actor_loss" not in want[0]
        obs = rngs[0].uniform(0, 10, (size, 3)).astype(np.float32)
        np.testing.assert_array_equal(
            population.act(obs), np.stack([a.act(o) for a, o in zip(singles, obs, strict=True)])
        )
    assert saw_actor_update and (saw_critic_only or kwargs.get("policy_delay", 2) == 1)
    for k, (s, member) in enumerate(zip(singles, population.agents, strict=True)):
        a, b = tensors(s), tensors(member)
        assert all(torch.equal(a[key], b[key]) for key in a), [
            key for key in a if not torch.equal(a[key], b[key])
        ]
        assert member.updates == s.updates == 7
        assert member.flat_adam("actor").steps == s.flat_adam("actor").steps
        assert torch.equal(gens[k].get_state(), states[k])  # the same number of draws
    if smoothing:
        assert not torch.equal(states[0], _seeded_generators(1)[0][0])  # it did draw


def test_population_samples_what_the_replay_buffer_samples() -> None:
    population = PopulationDDPG([DDPG(3, 3) for _ in range(3)])
    buffers = []
    for k in range(3):
        buf = ReplayBuffer(50, 3, 3)
        batch = make_batch(np.random.default_rng(k), size=40 + k)
        for i in range(40 + k):
            buf.add(batch.obs[i], batch.actions[i], batch.rewards[i], batch.next_obs[i], True)
        buffers.append(buf)
    rngs = [np.random.default_rng(10 + k) for k in range(3)]
    expected = [b.sample(16, np.random.default_rng(10 + k)) for k, b in enumerate(buffers)]
    population.sample([buffers[0], None, buffers[2]], rngs, 16)
    rows = population._buffers(16).rows
    for k in (0, 2):
        e = expected[k]
        want = np.concatenate(
            [e.obs, e.actions, e.rewards[:, None], e.next_obs, e.terminated[:, None]], axis=1
        )
        np.testing.assert_array_equal(rows[k], want)
    np.testing.assert_array_equal(rows[1], rows[2])  # a failed member learns on another's rows
    assert rngs[1].integers(1000) == np.random.default_rng(11).integers(1000)  # not drawn from


def test_population_refuses_incompatible_agents() -> None:
    with pytest.raises(ValueError, match=r"agent\.gamma"):
        PopulationDDPG([DDPG(3, 3), DDPG(3, 3, gamma=0.99)])
    with pytest.raises(ValueError, match="backend must be manual"):
        PopulationDDPG([DDPG(3, 3, backend="autograd")])
    with pytest.raises(ValueError, match="network shape"):
        PopulationDDPG([DDPG(3, 3), DDPG(3, 3, actor_hidden=(16,))])
    gens = _seeded_generators(2)[1]
    with pytest.raises(ValueError, match=r"agent\.policy_delay"):
        PopulationTD3([TD3(3, 3), TD3(3, 3, policy_delay=3)], gens)
    with pytest.raises(ValueError, match=r"agent\.n_critics"):
        PopulationTD3([TD3(3, 3), DDPG(3, 3)], gens)
    with pytest.raises(ValueError, match=r"one torch\.Generator per member"):
        PopulationTD3([TD3(3, 3), TD3(3, 3)])
    with pytest.raises(ValueError, match="caps_temporal"):
        PopulationTD3([TD3(3, 3, caps_temporal=0.1)], gens[:1])
    with pytest.raises(ValueError, match=r"agent\.preactivation_penalty must be 0"):
        PopulationTD3([TD3(3, 3, preactivation_penalty=0.1)], gens[:1])
    with pytest.raises(ValueError, match=r"agent\.search_samples must be 0"):
        PopulationTD3([TD3(3, 3, search_samples=8)], gens[:1])


def test_lr_runs_and_plan() -> None:
    assert _lr_runs([1.0, 1.0, 2.0, 1.0]) == [(0, 2, 1.0), (2, 3, 2.0), (3, 4, 1.0)]
    lr = [(1e-4, 1e-3)] * 7
    keys = ["a", "a", None, "a", "b", "a", "a"]
    tasks = plan(keys, lr, size=2, processes=2)
    assert sorted(i for t in tasks for i in t) == list(range(7))
    assert [2] in tasks and [4] in tasks  # the incompatible job and the group of one
    assert sorted(len(t) for t in tasks) == [1, 1, 1, 2, 2]  # five 'a' jobs in at most 2 each
    # a small group is still split over the processes
    assert sorted(len(t) for t in plan(["a"] * 4, lr[:4], size=16, processes=2)) == [2, 2]
    # equal learning rates end up next to each other
    lrs = [(1e-4, 1e-3), (1e-4, 2e-3), (1e-4, 1e-3), (1e-4, 2e-3)]
    assert plan(["a"] * 4, lrs, size=4, processes=1) == [[0, 2, 1, 3]]


def test_population_key(compose_cfg: Callable[..., DictConfig]) -> None:
    base = population_key(compose_cfg("seed=0"))
    assert base is not None
    for varied in ("seed=3", "reward.k3=20", "agent.critic_lr=0.002", "agent.noise.sigma0=0.3"):
        assert population_key(compose_cfg(varied)) == base, varied
    assert population_key(compose_cfg("trainer.total_steps=10")) != base
    td3 = population_key(compose_cfg("agent=td3"))
    assert td3 is not None and td3 != base  # TD3 jobs group, apart from DDPG jobs
    best = population_key(compose_cfg("experiment=best", "seed=0"))
    assert best is not None
    assert population_key(compose_cfg("experiment=best", "seed=7", "agent.critic_lr=0.002")) == best
    assert population_key(compose_cfg("experiment=best", "agent.policy_delay=3")) != best
    # what a population cannot do runs as single jobs
    assert population_key(compose_cfg("trainer.resume=true")) is None
    assert population_key(compose_cfg("agent=td3", "agent.backend=autograd")) is None
    assert population_key(compose_cfg("experiment=best", "agent.caps_temporal=0.1")) is None
    assert population_key(compose_cfg("agent.caps_spatial=0.1")) is None
    assert population_key(compose_cfg("experiment=best", "agent.preactivation_penalty=0.1")) is None
    assert population_key(compose_cfg("experiment=best", "agent.search_samples=8")) is None
    assert population_key(compose_cfg("experiment=best", "network.critic_layer_norm=true")) is None


def test_a_td3_sweep_is_planned_as_populations(compose_cfg: Callable[..., DictConfig]) -> None:
    """``-m experiment=best seed=0..5`` (TD3): populations; a CAPS job beside them runs alone."""
    cfgs = [compose_cfg("experiment=best", f"seed={s}") for s in range(6)]
    cfgs.append(compose_cfg("experiment=best", "seed=0", "agent.caps_temporal=0.1"))
    keys = [population_key(c) for c in cfgs]
    tasks = plan(keys, [(1e-4, 1e-3)] * len(cfgs), size=16, processes=2)
    assert sorted(tasks) == [[0, 1, 2], [3, 4, 5], [6]]


def test_launcher_settings_are_checked() -> None:
    assert check_settings(4, 2) == (4, 2)
    with pytest.raises(ValueError, match=r"hydra\.launcher\.population_size: must be an integer"):
        check_settings(0, 2)
    with pytest.raises(ValueError, match=r"hydra\.launcher\.processes"):
        check_settings(2, "two")


def scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(run_dir / "tb"), size_guidance={"scalars": 0}).Reload()
    return {
        tag: [(e.step, e.value) for e in acc.Scalars(tag)]
        for tag in acc.Tags()["scalars"]
        if tag != "charts/sps" and not tag.endswith(tuple(TIMING))
    }


def assert_same_state(a: Any, b: Any, path: str = "") -> None:
    """Nested checkpoint states are equal (tensors and arrays bit for bit)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            if key not in ("wall_time", *TIMING):
                assert_same_state(a[key], b[key], f"{path}.{key}")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), path
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=path)
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_state(x, y, f"{path}[{i}]")
    else:
        assert a == b, path


#: Per agent: the preset and, per member, what differs (seeds, reward coefficients, learning
#: rates, exploration noise). ``experiment=best`` is TD3 (twin critics, smoothing noise from
#: torch's RNG, policy delay 2, final_policy=best), with tiny budgets.
POPULATIONS = {
    "ddpg": (
        ["trainer.eval_images=true"],
        [
            ["seed=0"],
            ["seed=1", "reward.k3=20"],
            ["seed=2", "agent.critic_lr=0.002", "agent.noise.sigma0=0.3"],
        ],
    ),
    "td3_best": (
        ["experiment=best", "trainer.eval_episodes=2", "trainer.test_episodes=2"],
        [
            ["seed=0"],
            ["seed=1", "agent.actor_lr=0.0003"],
            ["seed=2", "agent.critic_lr=0.002", "agent.noise.sigma0=0.3"],
        ],
    ),
    "td3_her": (  # hindsight relabelling: each member its own relabelled transitions
        [
            "experiment=best",
            "agent.her.goals=2",
            "trainer.eval_episodes=2",
            "trainer.test_episodes=2",
        ],
        [["seed=0"], ["seed=1", "agent.critic_lr=0.002"]],
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("agent", list(POPULATIONS))
def test_members_write_what_their_single_runs_write(
    compose_cfg: Callable[..., DictConfig], tmp_path: Path, agent: str
) -> None:
    """Seeds, reward coefficients and learning rates differ; every member's directory holds the
    same numbers as the single run of its config (timings aside): metrics, evaluations, TensorBoard
    scalars and the last checkpoint bit for bit (its torch RNG state too: a TD3 member drew its
    smoothing noise exactly as its single run did)."""
    preset, variants = POPULATIONS[agent]
    cfgs = [compose_cfg(*preset, *TINY, *v) for v in variants]
    members = []
    for i, cfg in enumerate(cfgs):
        (tmp_path / f"single{i}").mkdir()
        single_run(cfg, tmp_path / f"single{i}")
        (tmp_path / f"member{i}").mkdir()
        members.append(build_member(cfg, tmp_path / f"member{i}"))
    finals = PopulationTrainer(members).train()
    for m, final in zip(members, finals, strict=True):
        assert final is not None
        m.finish(final)
    for i in range(len(cfgs)):
        single, member = tmp_path / f"single{i}", tmp_path / f"member{i}"
        a, b = (json.loads((d / "metrics.json").read_text()) for d in (single, member))
        assert {k: v for k, v in a.items() if k not in TIMING} == {
            k: v for k, v in b.items() if k not in TIMING
        }
        assert json.loads((member / "status.json").read_text())["status"] == "ok"
        for name in ("evaluations.jsonl", "layout.json", "resolved_config.yaml"):
            assert (single / name).read_text() == (member / name).read_text(), name
        np.testing.assert_array_equal(
            np.load(single / "final_path.npy"), np.load(member / "final_path.npy")
        )
        assert_same_state(
            torch.load(single / "checkpoints/last.pt", weights_only=False),
            torch.load(member / "checkpoints/last.pt", weights_only=False),
        )
        sa, sb = scalars(single), scalars(member)
        assert sa == sb
        assert {"losses/critic_loss", "eval/final_position_error", "train/return"} <= sa.keys()
    # the members really differ from one another
    m0, m1 = (json.loads((tmp_path / f"member{i}/metrics.json").read_text()) for i in (0, 1))
    assert m0["return"] != m1["return"]


def test_a_diverging_member_fails_alone(
    compose_cfg: Callable[..., DictConfig], tmp_path: Path
) -> None:
    cfgs = [
        compose_cfg(*TINY, "seed=0"),
        compose_cfg(*TINY, "seed=1", "agent.critic_lr=1e30", "agent.actor_lr=1e30"),
    ]
    members = []
    for i, cfg in enumerate(cfgs):
        (tmp_path / f"m{i}").mkdir()
        members.append(build_member(cfg, tmp_path / f"m{i}"))
    finals = PopulationTrainer(members).train()
    assert finals[0] is not None and finals[1] is None
    members[0].finish(finals[0])
    assert json.loads((tmp_path / "m0/status.json").read_text())["status"] == "ok"
    status = json.loads((tmp_path / "m1/status.json").read_text())
    assert status["status"] == "failed"
    assert "non-finite" in status["error"]
    assert members[0].trainer.step == 300


def test_a_member_records_the_code_that_started_it(
    compose_cfg: Callable[..., DictConfig], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """metrics.json names the code version read when the member was built (as a single run
    reads it when it starts), not whatever is checked out when training ends."""
    import omniexp.population.member as member_module

    monkeypatch.setattr(member_module, "code_version", lambda: "0.1.0+git.start")
    members = []
    for i in range(2):
        (tmp_path / f"m{i}").mkdir()
        members.append(build_member(compose_cfg(*TINY, f"seed={i}"), tmp_path / f"m{i}"))
    monkeypatch.setattr(member_module, "code_version", lambda: "0.1.0+git.end")
    finals = PopulationTrainer(members).train()
    for m, final in zip(members, finals, strict=True):
        assert final is not None
        m.finish(final)
        metrics = json.loads((m.run_dir / "metrics.json").read_text())
        assert metrics["code_version"] == "0.1.0+git.start"


@pytest.mark.slow
def test_sweep_with_population_launcher(tmp_path: Path) -> None:
    """An ordinary -m sweep: the DDPG jobs and the TD3 jobs train as populations (in worker
    processes; DDPG and TD3 never in one); a job with a bad value fails alone, recorded in its
    status.json; every other job directory is complete."""
    sweep = tmp_path / "sweep"
    proc = run_cli(
        "-m",
        "hydra/launcher=population",
        "hydra.launcher.processes=2",
        *TINY,
        "seed=0,1",
        "agent=ddpg,td3",
        "reward.k3=10,-1",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert proc.returncode != 0  # failed jobs make the sweep fail at the end
    log = proc.stdout + proc.stderr
    assert "8 jobs as 4 populations and 0 single jobs" in log
    planned = [line for line in log.splitlines() if "(population of 2)" in line]
    for agent in ("ddpg", "td3"):  # two populations of two per agent
        assert sum(f"agent={agent}" in line for line in planned) == 4, log
    statuses = {p.parent: json.loads(p.read_text()) for p in sorted(sweep.glob("**/status.json"))}
    assert len(statuses) == 8
    failed = {d for d, s in statuses.items() if s["status"] == "failed"}
    assert {d for d in statuses if "reward.k3=-1" in str(d)} == failed
    assert all("reward.k3" in statuses[d]["error"] for d in failed)
    for d in set(statuses) - failed:
        assert statuses[d]["status"] == "ok", d
        for name in ("layout.json", "metrics.json", "evaluations.jsonl", "final_path.npy"):
            assert (d / name).exists(), (d, name)
        assert (d / ".hydra" / "config.yaml").exists()
        assert (d / "checkpoints" / "last.pt").exists()
        assert list((d / "tb").glob("events.out.tfevents.*"))
