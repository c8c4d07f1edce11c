"""n-step returns (omniexp/train/nstep.py, ``agent.n_step``): the returns and bootstrap
discounts of hand-made episodes, the buffer's discount column, the agent's target with it,
relabelled n-step transitions, and runs with it that resume exactly."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from test_agent import _batch
from test_hindsight import ANY_POSE
from test_trainer import compose_tiny, run_killed_and_resumed, run_tiny

from omniexp.agents.ddpg import TD3
from omniexp.agents.replay import ReplayBuffer
from omniexp.build import ConfigError, make_env, make_trainer
from omniexp.config import validate
from omniexp.population.launcher import population_key
from omniexp.train.hindsight import Hindsight
from omniexp.train.nstep import NStepReturns

G = 0.9


def _push(returns: NStepReturns, t: int, reward: float, end: str = "") -> Any:
    """Step ``t`` of robot 0 of 1: obs = [t], action = [t], next_obs = [t + 1]."""
    return returns.push(
        np.array([[float(t)]], dtype=np.float32),
        np.array([[float(t)]], dtype=np.float32),
        np.array([reward]),
        np.array([[float(t + 1)]], dtype=np.float32),
        np.array([end == "terminated"]),
        np.array([end != ""]),
    )


@pytest.mark.parametrize("end", ["terminated", "truncated"])
def test_three_step_returns_of_a_five_step_episode(end: str) -> None:
    returns = NStepReturns(3, G)
    assert _push(returns, 0, 1.0) is None and _push(returns, 1, 2.0) is None
    first = _push(returns, 2, 3.0)  # s0: r0 + G r1 + G^2 r2, bootstrapping from s3
    np.testing.assert_allclose(first.returns, [1 + 2 * G + 3 * G**2], rtol=1e-6)
    assert first.obs[:, 0].tolist() == [0.0] and first.next_obs[:, 0].tolist() == [3.0]
    np.testing.assert_allclose(first.discount, [G**3], rtol=1e-6)
    assert first.terminated.tolist() == [0.0]
    second = _push(returns, 3, 4.0)
    assert second.obs[:, 0].tolist() == [1.0] and second.next_obs[:, 0].tolist() == [4.0]
    last = _push(returns, 4, 5.0, end)  # the end: s2, s3, s4 all bootstrap from s5 (or not)
    assert last.obs[:, 0].tolist() == [2.0, 3.0, 4.0] == last.actions[:, 0].tolist()
    assert last.next_obs[:, 0].tolist() == [5.0, 5.0, 5.0]
    np.testing.assert_allclose(last.returns, [3 + 4 * G + 5 * G**2, 4 + 5 * G, 5], rtol=1e-6)
    np.testing.assert_allclose(last.discount, [G**3, G**2, G], rtol=1e-6)
    assert last.terminated.tolist() == [float(end == "terminated")] * 3
    assert returns.pending == [[]]
    assert _push(returns, 0, 1.0) is None  # the next episode starts a new queue


def test_each_robot_keeps_its_own_queue_and_ends_on_its_own() -> None:
    returns = NStepReturns(2, G, num_envs=2)
    obs = np.array([[0.0], [10.0]], dtype=np.float32)
    no = np.zeros(2, dtype=bool)
    assert returns.push(obs, obs, np.array([1.0, 10.0]), obs + 1, no, no) is None
    ended = np.array([False, True])  # robot 1 terminates after two steps, robot 0 goes on
    out = returns.push(obs + 1, obs + 1, np.array([2.0, 20.0]), obs + 2, ended, ended)
    # robot order, then time: robot 0's full return, robot 1's two flushed transitions
    assert out.obs[:, 0].tolist() == [0.0, 10.0, 11.0]
    np.testing.assert_allclose(out.returns, [1 + 2 * G, 10 + 20 * G, 20], rtol=1e-6)
    np.testing.assert_allclose(out.discount, [G**2, G**2, G], rtol=1e-6)
    assert out.terminated.tolist() == [0.0, 1.0, 1.0]
    assert [len(q) for q in returns.pending] == [1, 0]


def test_one_step_returns_pass_every_transition_through() -> None:
    returns = NStepReturns(1, G)
    out = _push(returns, 0, 4.5)
    assert out.returns.tolist() == [4.5] and out.next_obs[:, 0].tolist() == [1.0]
    np.testing.assert_allclose(out.discount, [G])


def test_state_round_trips_and_checks_the_robot_count() -> None:
    returns = NStepReturns(3, G)
    _push(returns, 0, 1.0)
    _push(returns, 1, 2.0)
    other = NStepReturns(3, G)
    other.load_state_dict(returns.state_dict())
    a, b = _push(returns, 2, 3.0), _push(other, 2, 3.0)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError, match=r"agent\.n_step"):
        NStepReturns(3, G, num_envs=2).load_state_dict(returns.state_dict())


# -- the buffer and the target ------------------------------------------------------------


def test_the_buffer_stores_samples_and_checkpoints_the_discounts() -> None:
    buffer = ReplayBuffer(10, 2, 1, discounts=True)
    buffer.add(np.ones(2), np.ones(1), 1.0, np.ones(2), False, 0.81)
    buffer.add_batch(
        np.zeros((3, 2)),
        np.zeros((3, 1)),
        np.arange(3.0) + 10,
        np.zeros((3, 2)),
        np.zeros(3),
        np.array([0.9, 0.729, 0.729]),
    )
    batch = buffer.sample(50, np.random.default_rng(0))
    assert batch.discount is not None
    by_reward = dict(zip(batch.rewards.tolist(), batch.discount.tolist(), strict=True))
    np.testing.assert_allclose(
        [by_reward[r] for r in (1.0, 10.0, 11.0, 12.0)], [0.81, 0.9, 0.729, 0.729], rtol=1e-6
    )
    copy = ReplayBuffer(10, 2, 1, discounts=True)
    copy.load_state_dict(buffer.state_dict())
    np.testing.assert_array_equal(copy.rows, buffer.rows)
    with pytest.raises(ValueError, match="n_step"):
        ReplayBuffer(10, 2, 1).load_state_dict(buffer.state_dict())
    with pytest.raises(ValueError, match="n_step"):
        buffer.add(np.ones(2), np.ones(1), 1.0, np.ones(2), False)  # no discount given
    plain = ReplayBuffer(10, 2, 1)
    plain.add(np.ones(2), np.ones(1), 1.0, np.ones(2), False)
    assert plain.sample(1, np.random.default_rng(0)).discount is None  # one-step: no column
    assert plain.rows.shape[1] == buffer.rows.shape[1] - 1


@pytest.mark.parametrize("backend", ["manual", "autograd"])
def test_the_target_bootstraps_with_each_transitions_discount(backend: str) -> None:
    torch.manual_seed(0)
    agent = TD3(3, 3, gamma=G, backend=backend, policy_noise=0.0)
    one_step = _batch([1.0, 0.0, 0.0])
    plain = agent.target(one_step).numpy()[:, 0]
    # a stored discount of gamma for every transition is the one-step target
    same = _batch([1.0, 0.0, 0.0])
    same.discount = np.full(3, G, dtype=np.float32)
    got = agent.target(same).numpy()[:, 0]
    if backend == "manual":
        np.testing.assert_array_equal(got, plain)  # the same float32 operations
    np.testing.assert_allclose(got, plain, rtol=1e-6)
    # gamma^k per transition: y = R + gamma^k (1 - terminated) Q'
    multi = _batch([1.0, 0.0, 0.0])
    multi.discount = np.array([G**3, G**2, G**3], dtype=np.float32)
    y = agent.target(multi).numpy()[:, 0]
    q_next = (plain - one_step.rewards) / G  # Q'(s', mu'(s')) from the one-step target
    assert y[0] == pytest.approx(-3.0)  # terminated: no bootstrap
    np.testing.assert_allclose(
        y[1:], one_step.rewards[1:] + multi.discount[1:] * q_next[1:], rtol=1e-5, atol=1e-5
    )
    assert abs(q_next[1]) > 1e-3


# -- relabelling --------------------------------------------------------------------------


def test_relabelled_transitions_carry_their_n_step_return_under_the_new_target() -> None:
    env = make_env(compose_tiny(*ANY_POSE))
    rng = np.random.default_rng(4)
    her = Hindsight(env, 2, n_step=3, gamma=G)
    env.reset(seed=4)
    for _ in range(40):
        action = rng.uniform(-1, 1, 3).astype(np.float32)
        *_, terminated, truncated, info = env.step(action)
        her.record(action, info)
        if terminated or truncated:
            break
    steps, path = len(her.actions), env.path.copy()
    buffer = ReplayBuffer(1000, env.observation_space.shape[0], 3, discounts=True)
    recorded = list(her.actions), list(her.flags), list(her.wheels), list(her.interventions)
    assert her.relabel(buffer, np.random.default_rng(0)) == 2 * steps
    # cleared by relabel: restored to check
    her.actions, her.flags, her.wheels, her.interventions = recorded
    observe = env.state_def.observe
    lengths = set()
    for i in range(2 * steps):
        t = i // 2
        assert buffer.discount is not None
        k = round(float(np.log(buffer.discount[i]) / np.log(G)))
        lengths.add(k)
        # the target the copy was relabelled with: the one whose observation of path[t] it holds
        goal = next(
            path[j + 1]
            for j in range(t, steps)
            if np.array_equal(observe(path[t], path[j + 1]), buffer.obs[i])
        )
        np.testing.assert_array_equal(buffer.next_obs[i], observe(path[t + k], goal))
        outcomes = [her._step_outcome(path, t + m, goal) for m in range(k)]
        want = sum(G**m * r for m, (r, _) in enumerate(outcomes))
        assert buffer.rewards[i] == pytest.approx(want, rel=1e-5, abs=1e-4)
        assert bool(buffer.terminated[i]) == outcomes[-1][1]
        assert not any(done for _, done in outcomes[:-1])  # a rule's end cuts the return short
        assert k == 3 or outcomes[-1][1] or t + k == steps
    assert 3 in lengths and len(lengths) > 1


# -- runs -----------------------------------------------------------------------------------


def test_a_run_with_n_step_returns_resumes_bit_for_bit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    overrides = [
        *ANY_POSE,
        "agent.n_step=3",
        "agent.her.goals=1",
        "env.num_envs=2",
        "trainer.checkpoint_interval=50",
    ]

    def mid_episode(trainer: Any) -> None:  # pending steps are in the checkpoint
        assert trainer.nstep is not None and any(trainer.nstep.pending)

    got, want = run_killed_and_resumed(tmp_path, monkeypatch, overrides, 250, mid_episode)
    assert got == want
    for name in ("evaluations.jsonl", "test_episodes.jsonl"):
        assert (tmp_path / "cut" / name).read_text() == (tmp_path / "whole" / name).read_text()
    one = run_tiny(tmp_path / "one", *[o for o in overrides if o != "agent.n_step=3"])
    one = {k: v for k, v in one.items() if k in want}
    assert json.dumps(one, sort_keys=True) != json.dumps(want, sort_keys=True)


def test_a_checkpoint_of_another_n_step_is_refused(tmp_path: Path) -> None:
    from omniexp.errors import CheckpointError

    run_tiny(
        tmp_path, "trainer.total_steps=40", "trainer.eval_episodes=0", "trainer.test_episodes=0"
    )
    trainer = make_trainer(compose_tiny("agent.n_step=2"), tmp_path)
    with pytest.raises(CheckpointError, match="does not fit"):
        trainer.try_resume()


def test_bad_n_step_is_one_line_and_populations_leave_it_to_the_trainer() -> None:
    with pytest.raises(ConfigError, match=r"agent\.n_step: must be an integer >= 1") as err:
        validate(compose_tiny("agent.n_step=0"))
    assert "\n" not in str(err.value)
    container = OmegaConf.to_container(compose_tiny("agent.n_step=3"))
    assert population_key(OmegaConf.create(container)) is None  # runs alone
