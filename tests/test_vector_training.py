"""Training on N robots at once (``env.num_envs``): the trainer's one step core on an
:class:`OmniPoseVectorEnv`.

- one robot gives the numbers of the loop before vector envs (a reference loop written out
  here, and the unchanged tests of test_trainer.py, test_resume.py, test_population.py);
- N robots store what N single envs (robot i reset with seed ``seed + i``) produce for the
  same actions, with per-robot episode ends (the real last observation), truncation and
  termination, and per-robot hindsight relabelling;
- ``updates_per_step`` is a ratio; intervals fire when a vector step crosses a multiple;
- an N = 4 run killed and resumed equals an uninterrupted one bit for bit.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import test_vector_env
import torch
from test_trainer import compose_tiny, run_killed_and_resumed, run_tiny

from omniexp.agents.replay import ReplayBuffer
from omniexp.build import ConfigError, make_env, make_trainer, make_vector_env
from omniexp.config import validate
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.errors import CheckpointError
from omniexp.population.launcher import population_key
from omniexp.train.checkpoint import load_checkpoint
from omniexp.train.hindsight import Hindsight
from omniexp.train.tblog import RunLogger

#: Random tasks and layouts, obstacle sensing, a termination rule: robots differ, episodes
#: end by termination and by truncation.
RANDOM_TASKS = (
    *test_vector_env.RANDOM_TASKS,
    "termination.rules.pose_reached.position_tol=3.0",  # wide: some episodes terminate
    "termination.rules.pose_reached.orientation_tol_deg=120",
    "env.max_episode_steps=15",
)


#: No validation or test sets: the final evaluation is the paper episode only.
QUICK = ("trainer.eval_episodes=0", "trainer.test_episodes=0")


def trainer_of(tmp_path: Path, *overrides: str) -> Any:
    torch.manual_seed(0)
    return make_trainer(compose_tiny(*QUICK, *overrides), tmp_path)


def train(trainer: Any, tmp_path: Path) -> None:
    with RunLogger(tmp_path / "tb") as logger:
        trainer.train(logger)


# -- one robot: the loop before vector envs --------------------------------------------------


def reference_loop(trainer: Any) -> None:
    """The single-env loop as it was before vector envs (scalar action, ``agent.act``,
    ``noise.sample``, ``buffer.add``, ``updates_per_step`` integer updates), no logging."""
    s, env, rng = trainer.s, trainer.env, trainer.rng
    obs, _ = env.reset(seed=trainer.seed)
    trainer.noise.reset()
    step = 0
    while step < s.total_steps:
        if step < s.learning_starts:
            action = rng.uniform(-1.0, 1.0, size=env.action_space.shape).astype(np.float32)
        else:
            action = trainer.agent.act(obs) + trainer.noise.sample(rng)
            action = np.clip(action, -1.0, 1.0).astype(np.float32)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        trainer.buffer.add(obs, action, reward, next_obs, terminated)
        obs = next_obs
        step += 1
        trainer.noise.schedule.on_step()
        if step > s.learning_starts and len(trainer.buffer) >= s.batch_size:
            for _ in range(int(s.updates_per_step)):
                trainer.agent.update(trainer.buffer.sample(s.batch_size, rng))
        if terminated or truncated:
            trainer.noise.schedule.on_episode_end()
            trainer.noise.reset()
            obs, _ = env.reset()


@pytest.mark.parametrize(
    "overrides",
    [
        (),
        ("agent=td3", "agent.noise.kind=ou", "trainer.updates_per_step=2", *RANDOM_TASKS),
    ],
    ids=["paper", "td3_ou_random_tasks"],
)
def test_one_robot_is_the_loop_before_vector_envs(
    tmp_path: Path, overrides: tuple[str, ...]
) -> None:
    settings = ("trainer.total_steps=160", "trainer.eval_interval=0", *overrides)
    got = trainer_of(tmp_path / "core", "env.num_envs=1", *settings)
    train(got, tmp_path / "core")
    want = trainer_of(tmp_path / "ref", *settings)  # torch's RNG where got's loop started
    reference_loop(want)
    assert got.step == 160 and len(got.buffer) == len(want.buffer) == 160
    np.testing.assert_array_equal(got.buffer.rows, want.buffer.rows)
    for key, value in want.agent.actor.state_dict().items():
        assert torch.equal(got.agent.actor.state_dict()[key], value), key
    assert got.rng.bit_generator.state == want.rng.bit_generator.state


# -- N robots: what N single envs produce ----------------------------------------------------


def replay_on_single_envs(trainer: Any, cfg: Any, her: int = 0) -> tuple[ReplayBuffer, dict]:
    """Drive N scalar envs (robot i reset with seed ``seed + i``) with the actions the
    N-robot run stored, in its order (a vector step's N rows, then each ended robot's
    relabelled rows, ``strategy=final``); returns the buffer they give and counts."""
    n, buf = trainer.num_envs, trainer.buffer
    envs = [make_env(cfg) for _ in range(n)]
    hers = [Hindsight(env, her, "final") for env in envs]
    obs = [env.reset(seed=trainer.seed + i)[0] for i, env in enumerate(envs)]
    expected = ReplayBuffer(buf.capacity, buf.obs.shape[1], buf.actions.shape[1])
    counts = {"terminated": 0, "truncated": 0, "real_last_obs": 0}
    rng = np.random.default_rng(0)  # strategy final draws nothing
    last = [0] * n  # each robot's row of its last real transition
    while len(expected) < len(buf):
        actions = buf.actions[len(expected) : len(expected) + n].copy()
        ended = []
        for i, env in enumerate(envs):
            last[i] = len(expected)
            next_obs, reward, terminated, truncated, info = env.step(actions[i])
            expected.add(obs[i], actions[i], reward, next_obs, terminated)
            hers[i].record(actions[i], info)
            obs[i] = next_obs
            if terminated or truncated:
                ended.append(i)
                counts["terminated" if terminated else "truncated"] += 1
        for i in ended:
            hers[i].relabel(expected, rng)
            obs[i], _ = envs[i].reset()
            # the run stored the real last observation, not the reset one
            final = buf.next_obs[last[i]]
            counts["real_last_obs"] += int(not np.allclose(obs[i], final, rtol=0, atol=1e-3))
    return expected, counts


def assert_same_rows(got: ReplayBuffer, want: ReplayBuffer) -> None:
    """Poses are bit-equal; observations and rewards may differ in the last bits of
    numpy's batched atan2 / hypot / tanh against ``math``'s (float32 here)."""
    size = len(want)
    assert len(got) == size
    np.testing.assert_array_equal(got.actions[:size], want.actions[:size])
    np.testing.assert_array_equal(got.terminated[:size], want.terminated[:size])
    for key in ("obs", "next_obs", "rewards"):
        a, b = getattr(got, key)[:size], getattr(want, key)[:size]
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6, err_msg=key)


def test_four_robots_store_what_four_single_envs_produce(tmp_path: Path) -> None:
    overrides = ("env.num_envs=4", "trainer.total_steps=240", "agent.buffer_size=1000")
    overrides += ("trainer.eval_interval=0", *RANDOM_TASKS)
    trainer = trainer_of(tmp_path, *overrides)
    assert trainer.num_envs == 4 and trainer.env.num_envs == 4
    train(trainer, tmp_path)
    assert trainer.step == 240 and len(trainer.buffer) == 240  # 60 vector steps
    expected, counts = replay_on_single_envs(trainer, compose_tiny(*overrides))
    assert_same_rows(trainer.buffer, expected)
    assert counts["terminated"] > 0 and counts["truncated"] > 0, counts
    assert trainer.episode == counts["terminated"] + counts["truncated"]
    # the robots' tasks differ, and each stored final next_obs is not its reset obs
    assert len({tuple(t.target) for t in trainer.env.tasks}) == 4
    assert counts["real_last_obs"] == trainer.episode


def test_each_robot_relabels_its_own_episodes(tmp_path: Path) -> None:
    her = ("agent.her.goals=2", "agent.her.strategy=final")
    overrides = ("env.num_envs=3", "trainer.total_steps=120", "agent.buffer_size=2000")
    overrides += ("trainer.eval_interval=0", *RANDOM_TASKS, *her)
    trainer = trainer_of(tmp_path, *overrides)
    assert [h.env for h in trainer.hindsights] == trainer.env.robots
    train(trainer, tmp_path)
    expected, counts = replay_on_single_envs(trainer, compose_tiny(*overrides), her=2)
    assert len(trainer.buffer) > 120  # relabelled copies
    assert_same_rows(trainer.buffer, expected)
    assert counts["terminated"] + counts["truncated"] == trainer.episode > 3


# -- ratio and intervals ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("ratio", "num_envs", "steps", "updates"),
    [
        *((1, 1, 10, 10), (2, 1, 10, 20), (0.25, 1, 12, 3), (0.25, 4, 3, 3), (2, 3, 4, 24)),
        *((0.1, 1, 30, 3), (0.3, 2, 10, 6), (0, 4, 5, 0)),
    ],
)
def test_updates_per_step_is_a_ratio_of_env_steps(
    tmp_path: Path, ratio: float, num_envs: int, steps: int, updates: int
) -> None:
    trainer = trainer_of(tmp_path, f"env.num_envs={num_envs}", f"trainer.updates_per_step={ratio}")
    assert sum(trainer.updates_due() for _ in range(steps)) == updates


def test_the_learner_updates_at_the_ratio(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    trainer = trainer_of(
        tmp_path, "env.num_envs=4", "trainer.updates_per_step=0.25", "trainer.total_steps=200"
    )
    calls = []
    update = trainer.agent.update
    monkeypatch.setattr(trainer.agent, "update", lambda b: calls.append(1) or update(b))
    train(trainer, tmp_path)
    # learning from step 104 (the first vector step past learning_starts=100): 25 steps x 1
    assert len(calls) == (200 - 100) // 4


def test_intervals_fire_when_a_vector_step_crosses_a_multiple(tmp_path: Path) -> None:
    trainer = trainer_of(tmp_path, "env.num_envs=4")
    fired = []
    for step in range(4, 41, 4):
        trainer.step = step
        if trainer.due(6):
            fired.append(step)
    assert fired == [8, 12, 20, 24, 32, 36]  # 6, 12, 18, 24, 30, 36 crossed
    single = trainer_of(tmp_path, "env.num_envs=1")
    hits = []
    for step in range(1, 19):
        single.step = step
        hits.append(single.due(6))
    assert [s for s, hit in zip(range(1, 19), hits, strict=True) if hit] == [6, 12, 18]


def test_evaluations_and_checkpoints_at_crossed_intervals(tmp_path: Path) -> None:
    run_tiny(tmp_path, *QUICK, "env.num_envs=4", "trainer.eval_interval=70")  # 300 steps
    lines = (tmp_path / "evaluations.jsonl").read_text().splitlines()
    evals = [json.loads(line) for line in lines]
    assert [e["step"] for e in evals] == [72, 140, 212, 280, 300]
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["env_steps"] == 300


# -- checkpoints -----------------------------------------------------------------------------


def test_vector_env_state_round_trips(tmp_path: Path) -> None:
    cfg = compose_tiny(*RANDOM_TASKS)
    vec, other = make_vector_env(cfg, 3), make_vector_env(cfg, 3)
    vec.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(20):
        vec.step(rng.uniform(-1, 1, (3, 3)))
    other.set_state(vec.get_state())
    for _ in range(40):
        actions = rng.uniform(-1, 1, (3, 3))
        a, b = vec.step(actions), other.step(actions)
        for x, y in zip(a[:4], b[:4], strict=True):
            np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError, match=r"env\.num_envs"):
        make_vector_env(cfg, 2).set_state(vec.get_state())


KILLED = [
    "env.num_envs=4",
    "trainer.updates_per_step=0.3",  # 1.2 updates per vector step: a carry to checkpoint
    "trainer.checkpoint_interval=70",  # saves at 72, 140, 212, 280
    "agent.noise.kind=ou",
    "state=goal_relative",
    "agent.her.goals=1",
    "env.max_episode_steps=45",
    *QUICK,
]


def test_four_robots_killed_and_resumed_equal_an_uninterrupted_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def at_kill(trainer: Any) -> None:
        assert trainer.update_carry == 6  # (212 - 100) // 4 learning steps x 12, mod 10
        assert any(h.actions for h in trainer.hindsights)  # mid-episode recorders
        assert trainer.noise.x.shape == (4, 3) and trainer.noise.x.any()

    got, want = run_killed_and_resumed(tmp_path, monkeypatch, KILLED, 212, at_kill)
    assert got == want
    cut = load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")
    whole = load_checkpoint(tmp_path / "whole" / "checkpoints" / "last.pt")
    for key in ("obs", "actions", "rewards", "next_obs", "terminated"):
        np.testing.assert_array_equal(cut["buffer"][key], whole["buffer"][key])
    for key, value in whole["agent"]["actor"].items():
        assert torch.equal(cut["agent"]["actor"][key], value), key
    assert cut["env"]["robots"][2]["np_random"] == whole["env"]["robots"][2]["np_random"]
    assert (tmp_path / "cut" / "evaluations.jsonl").read_text() == (
        tmp_path / "whole" / "evaluations.jsonl"
    ).read_text()


def test_a_checkpoint_of_another_robot_count_is_refused(tmp_path: Path) -> None:
    run_tiny(tmp_path, *QUICK, "env.num_envs=4", "trainer.total_steps=40")
    trainer = make_trainer(compose_tiny("env.num_envs=2"), tmp_path)
    with pytest.raises(CheckpointError, match=r"does not fit.*env\.num_envs"):
        trainer.try_resume()


# -- config ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("env.num_envs=0", "env.num_envs: must be an integer >= 1"),
        ("trainer.updates_per_step=-0.5", "trainer.updates_per_step: must be >= 0"),
        ("trainer.updates_per_step=inf", "trainer.updates_per_step: must be >= 0"),
    ],
)
def test_config_errors_are_one_line(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        validate(compose_tiny(override))
    assert "\n" not in str(info.value)


def test_populations_train_one_robot_per_member() -> None:
    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(compose_tiny("env.num_envs=4"))
    assert population_key(OmegaConf.create(cfg)) is None  # runs alone, as a trainer of N
    assert population_key(OmegaConf.create(OmegaConf.to_container(compose_tiny()))) is not None


def test_a_vector_trainer_exposes_its_robots_scalar_envs(tmp_path: Path) -> None:
    trainer = trainer_of(tmp_path, "env.num_envs=3")
    assert isinstance(trainer.robot_env(2), OmniPoseEnv)
    assert trainer.robot_env(2) is trainer.env.robots[2]
    assert trainer.obs.shape[0] == 3


def test_the_trainer_refuses_same_step_autoreset(tmp_path: Path) -> None:
    from omniexp.env.vector_env import OmniPoseVectorEnv
    from omniexp.train.trainer import Trainer

    t = trainer_of(tmp_path)
    vec = OmniPoseVectorEnv(2, env=make_env(compose_tiny()), autoreset_mode="SameStep")
    with pytest.raises(ValueError, match="NEXT_STEP"):
        Trainer(vec, t.eval_env, t.agent, t.buffer, t.noise, t.s, tmp_path, 0)
