"""The fast learner (``backend: manual``) computes what the autograd learner computes.

Across backends the comparison is to :data:`RTOL` / :data:`ATOL`, not bit for bit: both call
the same aten kernels, but the manual learner runs Adam and the soft update over one flat
vector per network, and whether torch's CPU kernels round an element the same in a long
vector as in a short one depends on the CPU (bit-equal on AVX-512 Intel Xeons; TD3's twin
critic differed by 3e-8 after 7 updates on an AMD EPYC without AVX-512). One update moves a
weight by about the learning rate (1e-3), so a wrong gradient is off by orders of magnitude
more than the tolerance. Within one backend (a resumed agent against one that never stopped)
the comparison stays bit for bit: same process, same kernels.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from omniexp.agents.ddpg import DDPG, TD3
from omniexp.agents.replay import Batch, ReplayBuffer
from omniexp.agents.search import search_targets

OBS, ACT = 3, 3
#: Tolerance of the cross-backend comparisons (see the module docstring).
RTOL, ATOL = 1e-5, 1e-6


def make_batch(rng: np.random.Generator, size: int = 64) -> Batch:
    """Random transitions on the scale of the paper's env (positions ~m, rewards ~10-1000)."""
    return Batch(
        obs=rng.uniform(0, 10, (size, OBS)).astype(np.float32),
        actions=rng.uniform(-1, 1, (size, ACT)).astype(np.float32),
        rewards=rng.normal(0, 30, size).astype(np.float32),
        next_obs=rng.uniform(0, 10, (size, OBS)).astype(np.float32),
        terminated=(rng.uniform(size=size) < 0.1).astype(np.float32),
    )


def pair(cls: type[DDPG] = DDPG, **kwargs: object) -> tuple[DDPG, DDPG]:
    """An autograd agent and a manual agent with the same initial weights."""
    torch.manual_seed(0)
    ref = cls(OBS, ACT, backend="autograd", **kwargs)  # type: ignore[arg-type]
    torch.manual_seed(0)
    fast = cls(OBS, ACT, backend="manual", **kwargs)  # type: ignore[arg-type]
    return ref, fast


def tensors(agent: DDPG) -> dict[str, torch.Tensor]:
    """Every network weight and Adam moment of ``agent``, by name."""
    out = {}
    for net in ("actor", "critic", "actor_target", "critic_target"):
        for name, p in getattr(agent, net).named_parameters():
            out[f"{net}.{name}"] = p.detach().clone()
    for opt in ("actor_opt", "critic_opt"):
        state = getattr(agent, opt).state_dict()["state"]
        for i, s in state.items():
            for key in ("exp_avg", "exp_avg_sq", "step"):
                out[f"{opt}.{i}.{key}"] = s[key].clone()
    return out


def assert_same(ref: DDPG, fast: DDPG, exact: bool = False) -> None:
    """Every weight and Adam moment agrees: to RTOL / ATOL, or bit for bit if ``exact``;
    Adam's step counts always exactly."""
    a, b = tensors(ref), tensors(fast)
    assert a.keys() == b.keys()
    for key in a:
        if exact or key.endswith(".step"):
            assert torch.equal(a[key], b[key]), (key, (a[key] - b[key]).abs().max().item())
        else:
            torch.testing.assert_close(a[key], b[key], rtol=RTOL, atol=ATOL, msg=key)


def assert_stats_close(a: dict[str, float], b: dict[str, float]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert b[key] == pytest.approx(a[key], rel=RTOL, abs=ATOL), key


def run_both(ref: DDPG, fast: DDPG, steps: int, seed: int = 1) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        batch = make_batch(rng)
        torch.manual_seed(123)  # TD3's target smoothing draws from torch's RNG
        s_ref = ref.update(batch)
        torch.manual_seed(123)
        s_fast = fast.update(batch)
        assert_stats_close(s_ref, s_fast)
    assert ref.updates == fast.updates


@pytest.mark.parametrize("activation", ["tanh", "relu", "elu", "silu"])
def test_ddpg_manual_matches_autograd(activation: str) -> None:
    ref, fast = pair(activation=activation)
    run_both(ref, fast, steps=8)
    assert_same(ref, fast)
    assert not torch.equal(
        ref.actor.net[0].weight, pair(activation=activation)[0].actor.net[0].weight
    )


def test_td3_manual_matches_autograd() -> None:
    ref, fast = pair(TD3, policy_delay=2)
    run_both(ref, fast, steps=7)
    assert_same(ref, fast)


@pytest.mark.parametrize("activation", ["tanh", "elu"])  # elu's backward reads its input
@pytest.mark.parametrize("cls", [DDPG, TD3])
def test_critic_layer_norm_manual_matches_autograd(cls: type[DDPG], activation: str) -> None:
    ref, fast = pair(cls, activation=activation, critic_layer_norm=True)
    assert any(isinstance(m, torch.nn.LayerNorm) for m in fast.critic.modules())
    start = tensors(ref)
    run_both(ref, fast, steps=7)
    assert_same(ref, fast)
    moved = tensors(ref)
    norms = [k for k in moved if k.startswith("critic.") and ".net.1." in k]
    assert norms and all(not torch.equal(moved[k], start[k]) for k in norms)  # scale, shift learn


@pytest.mark.parametrize(
    "caps",
    [
        {"caps_temporal": 0.5},
        {"caps_spatial": 2.0, "caps_sigma": 0.3},
        {"caps_temporal": 0.5, "caps_spatial": 2.0},
    ],
)
def test_caps_smoothness_manual_matches_autograd(caps: dict[str, float]) -> None:
    ref, fast = pair(TD3, policy_delay=2, **caps)
    run_both(ref, fast, steps=7)
    assert_same(ref, fast)
    plain, _ = pair(TD3, policy_delay=2)
    run_both(plain, copy.deepcopy(plain), steps=7)
    assert not torch.equal(plain.actor.net[0].weight, ref.actor.net[0].weight)


def test_caps_temporal_term_makes_consecutive_actions_closer() -> None:
    """Observations of order 1 and next observations near them: the smoothness term pulls
    mu(s) and mu(s') together against the critic's pull."""
    rng = np.random.default_rng(0)
    batch = make_batch(rng, 256)
    batch.obs = rng.normal(0, 1, batch.obs.shape).astype(np.float32)
    batch.next_obs = (batch.obs + rng.normal(0, 0.3, batch.obs.shape)).astype(np.float32)
    gaps = {}
    for weight in (0.0, 5.0):
        torch.manual_seed(0)
        agent = TD3(OBS, ACT, policy_delay=1, caps_temporal=weight, actor_lr=1e-2)
        for _ in range(30):
            agent.update(batch)
        with torch.no_grad():
            mu = agent.actor(torch.from_numpy(batch.obs))
            mu_next = agent.actor(torch.from_numpy(batch.next_obs))
        gaps[weight] = float(((mu - mu_next) ** 2).sum(1).mean())
    assert gaps[5.0] < 0.5 * gaps[0.0]


@pytest.mark.parametrize("cls", [DDPG, TD3])
def test_preactivation_penalty_manual_matches_autograd(cls: type[DDPG]) -> None:
    ref, fast = pair(cls, preactivation_penalty=0.05)
    run_both(ref, fast, steps=7)  # the stats include preactivation_loss on both
    assert_same(ref, fast)
    plain, _ = pair(cls)
    run_both(plain, copy.deepcopy(plain), steps=7)
    assert not torch.equal(plain.actor.net[0].weight, ref.actor.net[0].weight)


def test_preactivation_penalty_pulls_a_saturated_actor_out_of_the_tanh() -> None:
    """An actor pushed deep into its tanh (output bias 8): the critic's gradient there is
    ~1e-7 and cannot move it; the penalty's (2 lambda u / (B act_dim)) does. Off, nothing
    about the update changes (bit for bit against an agent built without the key)."""
    rng = np.random.default_rng(0)
    batch = make_batch(rng, 128)
    pre = {}
    for weight in (0.0, 0.1):
        torch.manual_seed(0)
        agent = TD3(OBS, ACT, policy_delay=1, actor_lr=1e-2, preactivation_penalty=weight)
        with torch.no_grad():
            agent.actor.net[-2].bias.fill_(8.0)  # the flat vector aliases it
        for _ in range(40):
            stats = agent.update(batch)
        assert ("preactivation_loss" in stats) == (weight > 0)
        with torch.no_grad():
            pre[weight] = float(agent.actor.preactivation(torch.from_numpy(batch.obs)).abs().mean())
    assert pre[0.0] > 7.0 and pre[0.1] < 0.8 * pre[0.0]
    torch.manual_seed(0)
    off = TD3(OBS, ACT, policy_delay=1)
    torch.manual_seed(0)
    default = TD3(OBS, ACT, policy_delay=1, preactivation_penalty=0.0)
    run_both(off, default, steps=3)
    assert_same(off, default, exact=True)


def test_preactivation_penalty_is_refused_where_it_has_no_meaning() -> None:
    with pytest.raises(ValueError, match=r"agent\.preactivation_penalty: must be >= 0"):
        TD3(OBS, ACT, preactivation_penalty=-1.0)
    with pytest.raises(ValueError, match=r"agent\.preactivation_penalty: not with CAPS"):
        TD3(OBS, ACT, preactivation_penalty=0.1, caps_temporal=0.5)


def test_grad_clip_and_target_interval_match() -> None:
    ref, fast = pair(grad_clip=0.5, target_update_interval=3)
    run_both(ref, fast, steps=7)
    assert_same(ref, fast)


def test_act_and_target_match() -> None:
    ref, fast = pair()
    run_both(ref, fast, steps=3)
    rng = np.random.default_rng(5)
    batch = make_batch(rng)
    torch.testing.assert_close(ref.target(batch), fast.target(batch), rtol=RTOL, atol=ATOL)
    assert ref.target(batch).shape == (64, 1)
    for obs in batch.obs[:5]:
        a_ref, a_fast = ref.act(obs), fast.act(obs)
        assert a_fast.shape == (ACT,)
        np.testing.assert_allclose(a_ref, a_fast, rtol=RTOL, atol=ATOL)


def test_checkpoint_round_trip_across_backends() -> None:
    """A manual agent's state_dict is a normal one: resuming either backend continues
    identically to not stopping."""
    ref, fast = pair()
    run_both(ref, fast, steps=4)
    state = copy.deepcopy(fast.state_dict())
    assert int(state["critic_opt"]["state"][0]["step"]) == 4
    resumed_fast = DDPG(OBS, ACT, backend="manual")
    resumed_fast.load_state_dict(copy.deepcopy(state))
    resumed_ref = DDPG(OBS, ACT, backend="autograd")
    resumed_ref.load_state_dict(copy.deepcopy(state))
    run_both(ref, fast, steps=3, seed=9)
    run_both(resumed_ref, resumed_fast, steps=3, seed=9)
    assert_same(fast, resumed_fast, exact=True)  # same backend: bit for bit
    assert_same(ref, resumed_fast)
    assert_same(ref, resumed_ref)


def test_modules_alias_the_flat_parameters() -> None:
    """After an update the nn.Modules (used by evaluation) hold the learned weights."""
    _, fast = pair()
    before = fast.critic(torch.ones(1, OBS), torch.zeros(1, ACT)).item()
    fast.update(make_batch(np.random.default_rng(0)))
    after = fast.critic(torch.ones(1, OBS), torch.zeros(1, ACT)).item()
    assert before != after


def test_unknown_backend_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"agent\.backend: must be one of manual, autograd"):
        DDPG(OBS, ACT, backend="jax")


def test_interleaved_act_and_target_keep_the_update_exact() -> None:
    """act() and target() between updates (as the trainer and evaluation call them) share
    no state with the update: both backends still match, and what they returned stays put."""
    ref, fast = pair(TD3, policy_delay=2)
    _, plain = pair(TD3, policy_delay=2)  # the manual learner, never interrupted
    rng = np.random.default_rng(4)
    kept = []
    for _ in range(5):
        batch = make_batch(rng)
        for agent in (ref, fast):
            torch.manual_seed(7)  # TD3's target smoothing draws from torch's RNG
            y, action = agent.target(batch), agent.act(batch.obs[0])
            kept.append((action, action.copy(), y, y.clone()))
        torch.manual_seed(123)
        s_ref = ref.update(batch)
        torch.manual_seed(123)
        s_fast = fast.update(batch)
        assert_stats_close(s_ref, s_fast)
        torch.manual_seed(123)
        assert plain.update(batch) == s_fast  # same backend: bit for bit
    assert_same(ref, fast)
    assert_same(plain, fast, exact=True)
    for action, action_then, y, y_then in kept:
        np.testing.assert_array_equal(action, action_then)
        assert torch.equal(y, y_then)
        assert not y.is_inference()


def test_replay_sample_is_the_stored_transitions() -> None:
    """One row per transition: a sample returns, field by field, exactly the indexed
    transitions (what per-field arrays indexed with the same draw return), after wrap-around
    and a state round trip."""
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(50, OBS, ACT)
    stored = []
    for i in range(70):
        t = (
            rng.normal(size=OBS).astype(np.float32),
            rng.uniform(-1, 1, ACT).astype(np.float32),
            float(rng.normal(0, 30)),
            rng.normal(size=OBS).astype(np.float32),
            bool(i % 7 == 0),
        )
        buf.add(*t)
        stored.append(t)
    assert len(buf) == 50 and buf.position == 20
    restored = ReplayBuffer(50, OBS, ACT)
    restored.load_state_dict(buf.state_dict())
    for source in (buf, restored):
        draw = np.random.default_rng(9)
        batch = source.sample(64, draw)
        idx = np.random.default_rng(9).integers(0, 50, size=64)
        ring = stored[50:] + stored[20:50]  # slot j holds transition ring[j]
        for field, k in (("obs", 0), ("actions", 1), ("next_obs", 3)):
            want = np.stack([ring[j][k] for j in idx])
            np.testing.assert_array_equal(getattr(batch, field), want)
        np.testing.assert_array_equal(
            batch.rewards, np.array([ring[j][2] for j in idx], dtype=np.float32)
        )
        np.testing.assert_array_equal(
            batch.terminated, np.array([float(ring[j][4]) for j in idx], dtype=np.float32)
        )
        assert batch.obs.flags.c_contiguous and batch.next_obs.flags.c_contiguous


@pytest.mark.parametrize("cls", [DDPG, TD3])
def test_search_target_manual_matches_autograd(cls: type[DDPG]) -> None:
    ref, fast = pair(cls, search_samples=16, search_states=32, search_margin=0.0)
    run_both(ref, fast, steps=7)  # the stats include search_loss / search_fraction on both
    assert_same(ref, fast)
    plain, _ = pair(cls)
    run_both(plain, copy.deepcopy(plain), steps=7)
    assert not torch.equal(plain.actor.net[0].weight, ref.actor.net[0].weight)


class _TwoPeaks(torch.nn.Module):
    """Q(s, a) = a low, narrow peak at a = +0.6 (where the actor starts) and a high one at
    a = -0.7: gradient ascent from the actor's action stays on the low one. Its one
    parameter (0, in no optimiser) lets the autograd critic loss run its backward."""

    def __init__(self) -> None:
        super().__init__()
        self.offset = torch.nn.Parameter(torch.zeros(()))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        low = torch.exp(-((action - 0.6) ** 2).sum(1, keepdim=True) / 0.02)
        high = 3.0 * torch.exp(-((action + 0.7) ** 2).sum(1, keepdim=True) / 0.5)
        return low + high + 0.0 * obs[:, :1] + self.offset


def test_search_targets_find_the_higher_peak_that_the_gradient_misses() -> None:
    obs = torch.zeros(8, OBS)
    at_low = torch.full((8, ACT), 0.6)
    torch.manual_seed(0)
    best, better, gap = search_targets([_TwoPeaks()], obs, at_low, samples=256, margin=1.0)
    assert best.shape == (8, ACT) and better.shape == gap.shape == (8, 1)
    assert torch.all(better == 1) and torch.all(gap > 1.0)
    assert torch.all((best + 0.7).norm(dim=1) < 0.6)  # a candidate on the high peak
    at_high = torch.full((8, ACT), -0.7)
    best, better, gap = search_targets([_TwoPeaks()], obs, at_high, samples=256, margin=0.0)
    assert torch.all(better == 0) and torch.all(gap == 0) and torch.equal(best, at_high)
    # the min over critics rates a candidate: a second critic that dislikes the high peak
    # leaves nothing better than the low one
    flat = _Flat()
    best, better, _ = search_targets([_TwoPeaks(), flat], obs, at_low, samples=256, margin=0.5)
    assert torch.all(better == 0)


class _Flat(torch.nn.Module):
    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.ones(obs.shape[0], 1)


class _PeaksKernel:
    """A critic kernel whose forward and input gradient are :class:`_TwoPeaks`'s."""

    def __init__(self, kernel: object, peaks: _TwoPeaks) -> None:
        self.kernel, self.peaks = kernel, peaks

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.x = x.detach().clone()
        return self.peaks(x[:, :OBS], x[:, OBS:])

    def backward(self, grad: torch.Tensor, params: bool = True, inputs: bool = False) -> None:
        with torch.inference_mode(False), torch.enable_grad():
            x = self.x.clone().requires_grad_(True)
            (self.peaks(x[:, :OBS], x[:, OBS:]) * grad.clone()).sum().backward()
        self.kernel.workspace(x.shape[0]).gin.copy_(x.grad)  # type: ignore[attr-defined]

    def __getattr__(self, name: str) -> object:
        return getattr(self.kernel, name)


@pytest.mark.parametrize("backend", ["manual", "autograd"])
def test_the_search_term_moves_the_actor_to_the_critics_better_action(backend: str) -> None:
    """A (practically) frozen critic with two peaks: the policy gradient alone keeps the
    actor on the low peak it starts on; with the search term it moves to the high one."""
    rng = np.random.default_rng(0)
    batch = make_batch(rng, 64)
    obs = torch.from_numpy(batch.obs)
    ends = {}
    for samples in (0, 64):
        torch.manual_seed(0)
        agent = TD3(
            OBS,
            ACT,
            policy_delay=1,
            actor_lr=1e-2,
            critic_lr=1e-12,
            n_critics=1,
            backend=backend,
            search_samples=samples,
            search_states=64,
        )
        peaks = _TwoPeaks()
        agent._critics = [peaks]  # the search and the autograd actor loss read this list
        if backend == "manual":
            agent._k_critics[0] = _PeaksKernel(agent._k_critics[0], peaks)
        with torch.no_grad():
            agent.actor.net[-2].weight.zero_()
            agent.actor.net[-2].bias.fill_(float(np.arctanh(0.6)))
        for _ in range(60):
            stats = agent.update(batch)
        assert ("search_fraction" in stats) == (samples > 0)
        with torch.no_grad():
            ends[samples] = agent.actor(obs).mean(0)
    assert torch.allclose(ends[0], torch.full((ACT,), 0.6), atol=0.05)
    assert torch.all(ends[64] < -0.3)


def test_search_target_is_refused_outside_its_range() -> None:
    for key, value, allowed in (
        ("search_samples", 1, "0 \\(off\\) or >= 2"),
        ("search_states", 0, ">= 1"),
        ("search_margin", -0.5, ">= 0"),
        ("search_weight", 0.0, "> 0"),
    ):
        with pytest.raises(ValueError, match=rf"^agent\.{key}: must be {allowed}"):
            TD3(OBS, ACT, **{key: value})  # type: ignore[arg-type]
