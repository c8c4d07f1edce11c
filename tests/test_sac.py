"""SAC (omniexp/agents/sac.py): the squashed Gaussian's density, the soft target, the
temperature's tuning, learning a one-step task, the config rules, and a resumed run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from test_trainer import compose_tiny, events, run_killed_and_resumed

from omniexp.agents.networks import GaussianActor
from omniexp.agents.replay import Batch
from omniexp.agents.sac import SAC
from omniexp.build import ConfigError, make_agent
from omniexp.config import validate
from omniexp.population.launcher import population_key

OBS, ACT = 4, 3


def _batch(n: int = 3, seed: int = 1) -> Batch:
    rng = np.random.default_rng(seed)
    return Batch(
        obs=rng.normal(size=(n, OBS)).astype(np.float32),
        actions=rng.uniform(-1, 1, size=(n, ACT)).astype(np.float32),
        rewards=rng.normal(size=n).astype(np.float32),
        next_obs=rng.normal(size=(n, OBS)).astype(np.float32),
        terminated=(np.arange(n) == 0).astype(np.float32),  # the first one terminated
    )


def _agent(**kwargs: Any) -> SAC:
    torch.manual_seed(0)
    return SAC(OBS, ACT, actor_hidden=(16,), critic_hidden=(16,), **kwargs)


def test_squashed_gaussian_log_density_is_the_change_of_variables() -> None:
    torch.manual_seed(0)
    actor = GaussianActor(OBS, ACT, (16,), "tanh")
    obs = torch.randn(64, OBS)
    torch.manual_seed(3)
    action, log_prob = actor.sample(obs)
    torch.manual_seed(3)
    mean, std = (t.double() for t in actor.distribution(obs))
    u = mean + std * torch.randn_like(mean.float()).double()
    want = torch.distributions.Normal(mean, std).log_prob(u) - torch.log1p(-(torch.tanh(u) ** 2))
    assert action.shape == (64, ACT) and log_prob.shape == (64, 1)
    torch.testing.assert_close(action.double(), torch.tanh(u), atol=1e-6, rtol=0)
    torch.testing.assert_close(log_prob.double(), want.sum(-1, keepdim=True), atol=1e-4, rtol=0)
    # the greedy action is the squashed mean, the same at every call
    greedy = actor(obs)
    torch.testing.assert_close(greedy, torch.tanh(actor.distribution(obs)[0]))
    assert torch.equal(greedy, actor(obs)) and not torch.equal(greedy, action)


@pytest.mark.parametrize("n_step", [False, True], ids=["one_step", "n_step"])
def test_target_is_the_soft_min_of_the_target_critics_and_stops_at_termination(
    n_step: bool,
) -> None:
    agent = _agent(ent_coef=0.3, gamma=0.9)
    batch = _batch()
    if n_step:  # each transition's own gamma^k: 0.9, 0.81, 0.729
        batch = Batch(**{**batch.__dict__, "discount": np.float32([0.9, 0.81, 0.729])})
    torch.manual_seed(5)
    y = agent.target(batch)
    torch.manual_seed(5)
    next_obs = torch.from_numpy(batch.next_obs)
    with torch.no_grad():
        action, log_prob = agent.actor.sample(next_obs)
        q1, q2 = agent.critic_target.both(next_obs, action)
        soft = torch.min(q1, q2) - 0.3 * log_prob
    gamma = torch.from_numpy(batch.discount[:, None]) if n_step else 0.9
    want = (
        torch.from_numpy(batch.rewards[:, None])
        + gamma * (1 - torch.from_numpy(batch.terminated[:, None])) * soft
    )
    torch.testing.assert_close(y, want, atol=1e-6, rtol=1e-6)
    assert float(y[0, 0]) == pytest.approx(float(batch.rewards[0]))  # terminated: no bootstrap


@pytest.mark.parametrize(("target_entropy", "rises"), [(10.0, True), (-30.0, False)])
def test_the_temperature_moves_toward_the_target_entropy(
    target_entropy: float, rises: bool
) -> None:
    agent = _agent(target_entropy=target_entropy)
    batch = _batch(32)
    before = float(agent.alpha)
    for _ in range(20):
        stats = agent.update(batch)
    assert {"critic_loss", "actor_loss", "entropy", "alpha"} <= set(stats)
    assert (float(agent.alpha) > before) is rises
    fixed = _agent(auto_entropy=False, ent_coef=0.2)
    for _ in range(5):
        fixed.update(batch)
    assert float(fixed.alpha) == pytest.approx(0.2)


def test_the_target_actor_is_a_polyak_average_of_the_actor() -> None:
    agent = _agent(tau=0.5)
    before = [p.clone() for p in agent.actor_target.parameters()]
    agent.update(_batch(8))
    for old, new, online in zip(
        before, agent.actor_target.parameters(), agent.actor.parameters(), strict=True
    ):
        torch.testing.assert_close(new, 0.5 * old + 0.5 * online)


def test_sac_learns_a_one_step_task() -> None:
    """Reward -|a - a*|^2 at a* = (0.5, -0.3, 0.2), one observation, every transition
    terminal: the greedy action comes near a* (TD3 with the same nets and budget: within
    0.06)."""
    torch.manual_seed(0)
    agent = SAC(
        OBS, ACT, (64,), (64,), ent_coef=0.01, auto_entropy=False, actor_lr=3e-3, critic_lr=3e-3
    )
    rng = np.random.default_rng(0)
    best = np.array([0.5, -0.3, 0.2], dtype=np.float32)
    obs = np.zeros((64, OBS), dtype=np.float32)
    start = agent.act_batch(obs[:1])[0]
    for _ in range(400):
        actions = rng.uniform(-1, 1, size=(64, ACT)).astype(np.float32)
        rewards = -((actions - best) ** 2).sum(1).astype(np.float32)
        agent.update(Batch(obs, actions, rewards, obs, np.ones(64, dtype=np.float32)))
    greedy = agent.act(obs[0])
    assert np.abs(start - best).max() > 0.3
    assert np.abs(greedy - best).max() < 0.15
    assert np.array_equal(greedy, agent.act_batch(obs[:1])[0])
    samples = agent.sample_batch(obs[:256])
    assert np.all(np.abs(samples) <= 1) and samples.std(0).min() > 0  # it still explores
    assert np.abs(samples.mean(0) - best).max() < 0.2


def test_config_composes_sac_and_refuses_what_it_does_not_use() -> None:
    cfg = compose_tiny("agent=sac")
    validate(cfg)
    agent = make_agent(cfg, OBS, ACT)
    assert isinstance(agent, SAC) and agent.target_entropy == -ACT
    with pytest.raises(ConfigError, match=r"^agent\.noise\.sigma0: must be 0 with .*SAC"):
        validate(compose_tiny("agent=sac", "agent.noise.sigma0=0.3"))
    with pytest.raises(ConfigError, match=r"^agent\.ent_coef: must be > 0"):
        validate(compose_tiny("agent=sac", "agent.ent_coef=0"))
    with pytest.raises(ConfigError, match=r"^agent\.backend: SAC runs on plain torch"):
        make_agent(compose_tiny("agent=sac", "agent.backend=manual"), OBS, ACT)
    with pytest.raises(ConfigError, match=r"^agent\.preactivation_penalty: SAC's log density"):
        make_agent(compose_tiny("agent=sac", "agent.preactivation_penalty=0.1"), OBS, ACT)
    with pytest.raises(ConfigError, match=r"^agent\.search_samples: SAC's actor"):
        make_agent(compose_tiny("agent=sac", "agent.search_samples=16"), OBS, ACT)
    # the population launcher runs SAC jobs one by one (no stacked SAC learner)
    assert population_key(cfg) is None


def test_a_sac_run_on_two_robots_resumes_bit_for_bit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    overrides = [
        "agent=sac",
        "env.num_envs=2",
        "agent.n_step=2",
        "trainer.candidate_actors=[target]",
        "trainer.checkpoint_interval=50",
    ]
    got, want = run_killed_and_resumed(tmp_path, monkeypatch, overrides, 250)
    assert got == want
    assert json.dumps(got, sort_keys=True) == json.dumps(want, sort_keys=True)
    tags = events(tmp_path / "whole").Tags()["scalars"]
    assert {"losses/alpha", "losses/entropy"} <= set(tags)
    alpha = [e.value for e in events(tmp_path / "whole").Scalars("losses/alpha")]
    assert len(set(alpha)) > 1  # tuned during the run
