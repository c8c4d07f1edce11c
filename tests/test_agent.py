"""DDPG / TD3 targets on hand-made batches, the noise schedule, and network shapes."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
import torch
from omegaconf import DictConfig
from torch import nn

from omniexp.agents.ddpg import DDPG, TD3, NonFiniteError
from omniexp.agents.noise import (
    GaussianNoise,
    NoiseSchedule,
    OrnsteinUhlenbeckNoise,
    make_noise,
)
from omniexp.agents.replay import Batch
from omniexp.build import make_agent, make_env

OBS, ACT = 3, 3


def _batch(terminated: list[float]) -> Batch:
    """Three transitions: 0 terminated, 1 truncated (stored as non-terminal), 2 ordinary."""
    rng = np.random.default_rng(1)
    n = len(terminated)
    return Batch(
        obs=rng.normal(size=(n, OBS)).astype(np.float32),
        actions=rng.uniform(-1, 1, size=(n, ACT)).astype(np.float32),
        rewards=np.array([-3.0, 2.5, 7.0], dtype=np.float32)[:n],
        next_obs=rng.normal(size=(n, OBS)).astype(np.float32),
        terminated=np.array(terminated, dtype=np.float32),
    )


def _forward(net: nn.Module, x: np.ndarray, out_tanh: bool) -> np.ndarray:
    """The MLP by hand in float64 from its Linear layers: tanh between, ``out_tanh`` last."""
    linears = [m for m in net.modules() if isinstance(m, nn.Linear)]
    h = x.astype(np.float64)
    for i, layer in enumerate(linears):
        h = h @ layer.weight.detach().double().numpy().T + layer.bias.detach().double().numpy()
        if i < len(linears) - 1 or out_tanh:
            h = np.tanh(h)
    return h


def _perturb_online(agent: DDPG) -> None:
    """Make the online nets differ from the target nets, so a target that used them fails."""
    with torch.no_grad():
        for p in [*agent.actor.parameters(), *agent.critic.parameters()]:
            p.add_(torch.randn_like(p))


def test_ddpg_target_masks_bootstrap_on_terminated_only() -> None:
    torch.manual_seed(0)
    agent = DDPG(OBS, ACT, gamma=0.9)
    _perturb_online(agent)
    batch = _batch([1.0, 0.0, 0.0])
    y = agent.target(batch).numpy()[:, 0]

    mu_next = _forward(agent.actor_target, batch.next_obs, out_tanh=True)
    q_next = _forward(agent.critic_target, np.hstack([batch.next_obs, mu_next]), False)[:, 0]
    assert y[0] == pytest.approx(-3.0, abs=1e-6)  # terminated: y = r
    expected = batch.rewards[1:] + 0.9 * q_next[1:]  # truncated / ordinary: bootstrap
    np.testing.assert_allclose(y[1:], expected, rtol=1e-5, atol=1e-5)
    assert np.all(np.abs(q_next[1:]) > 1e-3)  # the bootstrap term is not trivially zero


def test_ddpg_target_uses_target_networks_not_online_ones() -> None:
    torch.manual_seed(0)
    agent = DDPG(OBS, ACT, gamma=0.9)
    batch = _batch([0.0, 0.0, 0.0])
    before = agent.target(batch)
    _perturb_online(agent)
    torch.testing.assert_close(agent.target(batch), before)


def test_ddpg_update_moves_targets_softly_and_reports_stats() -> None:
    torch.manual_seed(0)
    agent = DDPG(OBS, ACT, tau=0.001)
    old_target = [p.clone() for p in agent.critic_target.parameters()]
    stats = agent.update(_batch([1.0, 0.0, 0.0]))
    assert set(stats) == {"critic_loss", "q_mean", "actor_loss"}
    for old, tgt, online in zip(
        old_target, agent.critic_target.parameters(), agent.critic.parameters(), strict=True
    ):
        # theta' <- tau theta + (1 - tau) theta'
        torch.testing.assert_close(tgt, 0.001 * online + 0.999 * old)


def test_ddpg_update_raises_on_non_finite_loss() -> None:
    agent = DDPG(OBS, ACT)
    batch = _batch([0.0, 0.0, 0.0])
    batch.rewards[1] = np.nan
    with pytest.raises(NonFiniteError, match="non-finite"):
        agent.update(batch)


def test_td3_target_uses_min_of_twin_critics_and_clipped_smoothing() -> None:
    torch.manual_seed(0)
    agent = TD3(OBS, ACT, gamma=0.9, policy_noise=5.0, noise_clip=0.1)
    _perturb_online(agent)
    with torch.no_grad():  # make the twin target critics clearly different
        for p in agent.critic_target.q2.parameters():
            p.add_(torch.randn_like(p))
    batch = _batch([1.0, 0.0, 0.0])
    torch.manual_seed(123)
    y = agent.target(batch).numpy()[:, 0]

    torch.manual_seed(123)  # the same draw the target made: randn_like(mu)
    eps = torch.randn(3, ACT).double().numpy()
    mu = _forward(agent.actor_target, batch.next_obs, out_tanh=True)
    noise = np.clip(eps * 5.0, -0.1, 0.1)
    assert np.all(np.abs(noise) == pytest.approx(0.1))  # huge noise: every entry clipped
    a_next = np.clip(mu + noise, -1.0, 1.0)
    x = np.hstack([batch.next_obs, a_next])
    q1 = _forward(agent.critic_target.q1, x, False)[:, 0]
    q2 = _forward(agent.critic_target.q2, x, False)[:, 0]
    assert not np.allclose(q1, q2)
    expected = batch.rewards + 0.9 * (1 - batch.terminated) * np.minimum(q1, q2)
    np.testing.assert_allclose(y, expected, rtol=1e-5, atol=1e-5)


def test_td3_without_smoothing_noise_is_deterministic_min() -> None:
    torch.manual_seed(0)
    agent = TD3(OBS, ACT, gamma=0.5, policy_noise=0.0)
    batch = _batch([0.0, 0.0, 0.0])
    x = np.hstack([batch.next_obs, _forward(agent.actor_target, batch.next_obs, True)])
    q = np.minimum(
        _forward(agent.critic_target.q1, x, False), _forward(agent.critic_target.q2, x, False)
    )[:, 0]
    np.testing.assert_allclose(
        agent.target(batch).numpy()[:, 0], batch.rewards + 0.5 * q, rtol=1e-5, atol=1e-5
    )


def test_td3_delays_actor_and_target_updates() -> None:
    torch.manual_seed(0)
    agent = TD3(OBS, ACT, policy_delay=2)
    batch = _batch([0.0, 0.0, 0.0])
    actor0 = [p.clone() for p in agent.actor.parameters()]
    target0 = [p.clone() for p in agent.actor_target.parameters()]
    assert "actor_loss" not in agent.update(batch)  # update 1: critics only
    assert all(torch.equal(a, b) for a, b in zip(actor0, agent.actor.parameters(), strict=True))
    assert all(
        torch.equal(a, b) for a, b in zip(target0, agent.actor_target.parameters(), strict=True)
    )
    assert "actor_loss" in agent.update(batch)  # update 2: actor and targets
    assert not all(
        torch.equal(a, b) for a, b in zip(target0, agent.actor_target.parameters(), strict=True)
    )


# -- exploration noise ------------------------------------------------------------------


def test_noise_schedule_decays_per_episode() -> None:
    s = NoiseSchedule(sigma0=0.5, decay=0.995, decay_unit="episode")
    assert s.sigma == 0.5
    for _ in range(7):
        s.on_step()  # steps do not count in episode mode
    assert s.sigma == 0.5
    for _ in range(100):
        s.on_episode_end()
    assert s.sigma == pytest.approx(0.5 * 0.995**100)


def test_noise_schedule_decays_per_step_with_floor() -> None:
    s = NoiseSchedule(sigma0=0.5, decay=0.99, decay_unit="step", sigma_min=0.1)
    for _ in range(10):
        s.on_step()
    s.on_episode_end()  # episodes do not count in step mode
    assert s.sigma == pytest.approx(0.5 * 0.99**10)
    for _ in range(1000):
        s.on_step()
    assert s.sigma == 0.1  # 0.5 * 0.99^1010 is far below the floor


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"sigma0": -1.0}, "sigma0"),
        ({"decay": 1.5}, "decay"),
        ({"decay_unit": "epoch"}, "decay_unit"),
        ({"sigma_min": -0.1}, "sigma_min"),
    ],
)
def test_noise_schedule_rejects_bad_values(kwargs: dict[str, object], key: str) -> None:
    with pytest.raises(ValueError, match=rf"agent\.noise\.{key}"):
        NoiseSchedule(**kwargs)  # type: ignore[arg-type]


def test_gaussian_noise_has_the_scheduled_std() -> None:
    noise = GaussianNoise(3, NoiseSchedule(sigma0=0.5, decay=0.9))
    for _ in range(3):
        noise.schedule.on_episode_end()
    rng = np.random.default_rng(0)
    samples = np.array([noise.sample(rng) for _ in range(20000)])
    assert samples.shape == (20000, 3)
    np.testing.assert_allclose(samples.std(axis=0), 0.5 * 0.9**3, rtol=0.03)
    assert np.abs(samples.mean(axis=0)).max() < 0.01


def test_ou_noise_follows_its_recurrence_and_resets() -> None:
    sched = NoiseSchedule(sigma0=0.3, decay=1.0)
    noise = OrnsteinUhlenbeckNoise(2, sched, theta=0.15, dt=1.0)
    rng, ref = np.random.default_rng(5), np.random.default_rng(5)
    x = np.zeros(2)
    for _ in range(5):
        x = x - 0.15 * x + 0.3 * ref.normal(size=2)
        np.testing.assert_allclose(noise.sample(rng), x)
    state = noise.state_dict()
    restored = OrnsteinUhlenbeckNoise(2, NoiseSchedule(sigma0=0.3, decay=1.0))
    restored.load_state_dict(state)
    np.testing.assert_array_equal(restored.x, noise.x)
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    np.testing.assert_array_equal(restored.sample(rng_a), noise.sample(rng_b))
    noise.reset()
    np.testing.assert_array_equal(noise.x, np.zeros(2))


def test_noise_state_round_trips_schedule_counters() -> None:
    noise = make_noise("gaussian", 3, 0.5, 0.995, "episode", 0.0)
    for _ in range(4):
        noise.schedule.on_episode_end()
        noise.schedule.on_step()
    other = make_noise("gaussian", 3, 0.5, 0.995, "episode", 0.0)
    other.load_state_dict(noise.state_dict())
    assert other.schedule.sigma == noise.schedule.sigma == pytest.approx(0.5 * 0.995**4)
    assert other.schedule.steps == 4
    with pytest.raises(ValueError, match=r"agent\.noise\.kind"):
        make_noise("pink", 3, 0.5, 0.995, "episode", 0.0)


# -- network shapes from the env's state and action definitions --------------------------


def _linears(net: nn.Module) -> list[nn.Linear]:
    return [m for m in net.modules() if isinstance(m, nn.Linear)]


@pytest.mark.parametrize(
    ("state", "action", "obs_dim", "act_dim"),
    [
        ("pose", "wheel_speeds", 3, 3),
        ("xy", "wheel_speeds", 2, 3),
        ("xy", "heading", 2, 1),
        ("pose_sincos", "wheel_speeds", 4, 3),
        ("goal_relative", "heading", 5, 1),
    ],
)
@pytest.mark.parametrize("agent_name", ["ddpg", "td3"])
def test_networks_take_their_sizes_from_state_and_action(
    compose_cfg: Callable[..., DictConfig],
    state: str,
    action: str,
    obs_dim: int,
    act_dim: int,
    agent_name: str,
) -> None:
    cfg = compose_cfg(f"state={state}", f"action={action}", f"agent={agent_name}")
    env = make_env(cfg)
    assert env.observation_space.shape == (obs_dim,)
    assert env.action_space.shape == (act_dim,)
    agent = make_agent(cfg, obs_dim, act_dim)
    actor = _linears(agent.actor)
    assert [(m.in_features, m.out_features) for m in actor] == [
        (obs_dim, 32),
        (32, 256),
        (256, 32),
        (32, act_dim),
    ]
    critics = [agent.critic.q1, agent.critic.q2] if agent_name == "td3" else [agent.critic]
    for critic in critics:
        assert [(m.in_features, m.out_features) for m in _linears(critic)] == [
            (obs_dim + act_dim, 32),
            (32, 256),
            (256, 32),
            (32, 1),
        ]
    obs, _ = env.reset()
    a = agent.act(obs)
    assert a.shape == (act_dim,) and np.all(np.abs(a) <= 1.0)
    with torch.no_grad():
        q = agent.critic(torch.as_tensor(obs)[None], torch.as_tensor(a)[None])
    assert q.shape == (1, 1) and math.isfinite(float(q))
    env.step(a)  # the actor's output is a valid action for this env


def test_critic_layer_norm_normalises_each_hidden_layer_and_learns() -> None:
    torch.manual_seed(0)
    agent = TD3(OBS, ACT, backend="autograd", critic_layer_norm=True, policy_delay=1)
    for critic in (agent.critic.q1, agent.critic.q2, agent.critic_target.q1):
        kinds = [type(m).__name__ for m in critic.net]
        assert kinds == ["Linear", "LayerNorm", "Tanh"] * 3 + ["Linear", "Identity"]
    assert not any(isinstance(m, nn.LayerNorm) for m in agent.actor.modules())
    # each hidden pre-activation has mean 0 and variance 1 over its units (scale 1, shift 0)
    x = torch.randn(5, OBS + ACT)
    net = agent.critic.q1.net
    h = net[1](net[0](x))
    assert torch.allclose(h.mean(-1), torch.zeros(5), atol=1e-5)
    assert torch.allclose(h.var(-1, unbiased=False), torch.ones(5), atol=1e-3)
    scale = net[1].weight.detach().clone()
    batch = _batch([0.0, 0.0, 0.0])
    stats = [agent.update(batch) for _ in range(3)][-1]
    assert math.isfinite(stats["critic_loss"])
    assert not torch.equal(net[1].weight.detach(), scale)  # the LayerNorm's scale is learned
