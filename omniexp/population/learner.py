"""K TD3 (or DDPG) agents updated in lockstep with stacked weights (one batched update for all).

Each member is an ordinary :class:`omniexp.agents.ddpg.TD3` or
:class:`~omniexp.agents.ddpg.DDPG` (manual backend) whose weights, gradients and Adam moments
are moved into row k of stacked (K, P) tensors; its modules, ``act``, ``state_dict`` and
checkpoints keep working and see the population's updates. :meth:`PopulationTD3.update`
computes, for every member, exactly the update ``TD3.update`` computes (same kernels, same
order; see :mod:`omniexp.population.stacked`): the twin critics (one StackedMLP each, the min
of the target critics in the target), the target-policy smoothing noise (drawn per member
from its own ``torch.Generator``, which holds the state the single run's global torch RNG
would have: the same draws), the policy delay and the delayed target updates.

Members may differ in their learning rates; everything else that enters the update (network
shapes, gamma, tau, target interval, policy delay, smoothing noise, Adam betas / eps) must
agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from omniexp.agents.ddpg import NETWORKS, TD3
from omniexp.agents.kernels import AdamArithmetic, AdamStorage, scalar
from omniexp.agents.manual import ManualStorage
from omniexp.agents.replay import Batch, ReplayBuffer
from omniexp.population.stacked import StackedMLP, agent_buffer, padded

STAT_KEYS = ("critic_loss", "q_mean", "actor_loss")
#: The settings every member's update must share (besides the network shapes and Adam's).
SHARED = (
    "n_critics",
    "policy_delay",  # before target_update_interval, which counts in critic updates
    "policy_noise",
    "noise_clip",
    "gamma",
    "tau",
    "target_update_interval",
    "grad_clip",
    "updates",
)


def _lr_runs(lrs: Sequence[float]) -> list[tuple[int, int, float]]:
    """Maximal runs ``(start, stop, lr)`` of equal consecutive learning rates."""
    runs: list[tuple[int, int, float]] = []
    for i, lr in enumerate(lrs):
        if runs and runs[-1][2] == lr:
            runs[-1] = (runs[-1][0], i + 1, lr)
        else:
            runs.append((i, i + 1, lr))
    return runs


def check_compatible(agents: Sequence[TD3]) -> None:
    """Raise ValueError naming the first setting in which ``agents`` (TD3 or DDPG) cannot
    share an update."""
    if not agents:
        raise ValueError("population: needs at least one agent")
    first = agents[0]
    for a in agents:
        if not isinstance(a, TD3):
            raise ValueError(f"population: only TD3 / DDPG agents, got {type(a).__name__}")
        if a.backend != "manual":
            raise ValueError("population: agent.backend must be manual")
        if a.smoothing:
            raise ValueError("population: agent.caps_temporal / caps_spatial must be 0")
        if a.preactivation_penalty:
            raise ValueError("population: agent.preactivation_penalty must be 0")
        if a.search_samples:
            raise ValueError("population: agent.search_samples must be 0")
        for key in SHARED:
            if getattr(a, key) != getattr(first, key):
                raise ValueError(f"population: members differ in agent.{key}")
        for name in NETWORKS:
            if a.flat(name).data.shape != first.flat(name).data.shape:
                raise ValueError(f"population: members differ in the {name} network shape")
        for opt in ("actor_opt", "critic_opt"):
            g, g0 = getattr(a, opt).param_groups[0], getattr(first, opt).param_groups[0]
            if (g["betas"], g["eps"]) != (g0["betas"], g0["eps"]):
                raise ValueError(f"population: members differ in {opt} betas / eps")
            if a.flat_adam(opt[:-4]).steps != first.flat_adam(opt[:-4]).steps:
                raise ValueError(f"population: members differ in {opt} step count")
        for net in ("actor", "critic"):
            kernel, ref = a.kernel(net), first.kernel(net)
            if [layer.act for layer in kernel.layers] != [layer.act for layer in ref.layers]:
                raise ValueError(f"population: members differ in the {net} activations")


@dataclass
class _Inputs:
    """The population update's preallocated inputs at one batch size B: every member's sampled
    replay rows ``rows`` (K, B, W) (numpy, and ``rows_t``, the same memory as a tensor), the
    contiguous copies the networks read (``obs``, ``next_obs``; the critic's input for the
    critic loss ``x``, for the actor loss ``xa``, for the target ``xt``), ``discount``
    gamma (1 - terminated) (numpy ``discount_np``), the smoothing ``noise`` (``noises``: per
    member) and the smoothed target action ``smoothed``, the min of the target critics
    ``next_q``, the target ``y``, per critic the TD error ``diff`` and its square ``sq``, the
    constant dL/dQ of the actor loss ``neg_inv_b`` (-1/B), ``grad_action`` (the view of the
    first critic's input gradient that is dL/d(action)) and the per-member sums of the
    statistics ``sums`` (2 + n_critics, K) (numpy ``sums_np``): the first critic's squared
    error, its Q, the actor loss's Q, then the other critic's squared error."""

    rows: np.ndarray
    rows_t: Tensor
    obs: Tensor
    next_obs: Tensor
    x: Tensor
    xa: Tensor
    xt: Tensor
    rewards: Tensor
    terminated_np: np.ndarray
    discount_np: np.ndarray
    discount: Tensor
    noise: Tensor
    noises: tuple[Tensor, ...]
    smoothed: Tensor
    next_q: Tensor
    y: Tensor
    diff: list[Tensor]
    sq: list[Tensor]
    neg_inv_b: Tensor
    grad_action: Tensor
    two_over_b: Tensor
    sums: Tensor
    sums_np: np.ndarray
    count: np.float32


class PopulationTD3:
    """``agents`` (K TD3 or K DDPG, manual backend) trained together; ``update`` takes K
    batches. With target-policy smoothing (``policy_noise`` > 0), ``generators`` are the
    members' torch RNGs, one each: member k's smoothing noise is drawn from ``generators[k]``
    exactly as its single run draws it from torch's global RNG.

    Storage: each (K, P) tensor's rows are padded to a multiple of 64 bytes and never adjacent
    (:func:`~omniexp.population.stacked.padded`): every member's vector starts aligned, as a
    single run's, and torch's elementwise loops (Adam, soft update) run row by row, each
    member's elements where a single run's would be.
    """

    def __init__(
        self, agents: Sequence[TD3], generators: Sequence[torch.Generator] | None = None
    ) -> None:
        check_compatible(agents)
        self.agents = list(agents)
        k = len(self.agents)
        first = self.agents[0]
        self.policy_noise, self.noise_clip = first.policy_noise, first.noise_clip
        self.generators = list(generators) if generators is not None else []
        if self.policy_noise and len(self.generators) != k:
            raise ValueError(
                f"population: target-policy smoothing needs one torch.Generator per member "
                f"({k}), got {len(self.generators)}"
            )
        self.data = {n: padded(k, first.flat(n).data.numel()).zero_() for n in NETWORKS}
        self.grad = {n: padded(k, first.flat(n).data.numel()).zero_() for n in NETWORKS}
        self.adam = {
            n: AdamStorage(
                padded(k, self.data[n].shape[1]).zero_(),
                padded(k, self.data[n].shape[1]).zero_(),
                padded(k, len(first.flat(n).params)).zero_(),
            )
            for n in ("actor", "critic")
        }
        self._denom = {n: padded(*s.exp_avg_sq.shape) for n, s in self.adam.items()}
        for i, agent in enumerate(self.agents):
            agent.use_storage(
                ManualStorage(
                    params={n: (self.data[n][i], self.grad[n][i]) for n in NETWORKS},
                    adam={
                        n: AdamStorage(s.exp_avg[i], s.exp_avg_sq[i], s.steps[i])
                        for n, s in self.adam.items()
                    },
                )
            )
        self.actor = self._stacked(first, "actor")
        self.actor_target = self._stacked(first, "actor_target", share=self.actor)
        # a twin critic's flat vector is q1's parameters, then q2's (TwinCritic's order)
        n = first.n_critics
        width = self.data["critic"].shape[1] // n
        cols = [slice(i * width, (i + 1) * width) for i in range(n)]
        self.critics = [self._stacked(first, "critic", index=i, cols=c) for i, c in enumerate(cols)]
        self.critic_targets = [
            self._stacked(first, "critic_target", index=i, cols=c, share=self.critics[i])
            for i, c in enumerate(cols)
        ]
        self.critic = self.critics[0]  # the one the actor loss reads
        self.policy_delay = first.policy_delay
        self.act_dim = int(first.kernel("actor").layers[-1].weight.shape[0])
        self.obs_dim = int(first.kernel("actor").layers[0].weight.shape[1])
        # one replay row: [obs, action, reward, next_obs, terminated] (ReplayBuffer.rows)
        o, a = self.obs_dim, self.act_dim
        self.row_fields = [slice(0, o), slice(o, o + a), slice(o + a, o + a + 1)]
        self.row_fields += [slice(o + a + 1, 2 * o + a + 1), slice(2 * o + a + 1, 2 * o + a + 2)]
        self.gamma, self.tau = first.gamma, first.tau
        self.target_update_interval = first.target_update_interval
        self.grad_clip = first.grad_clip
        self.updates = first.updates
        # Adam step counts: the critic's steps at every update, the actor's every policy_delay
        self.steps = {n: first.flat_adam(n).steps for n in ("actor", "critic")}
        self._groups = {
            n: [getattr(a, f"{n}_opt").param_groups[0] for a in self.agents]
            for n in ("actor", "critic")
        }
        self._lr_cache: dict[str, tuple[list[float], list[tuple[int, int, float]]]] = {}
        self._adam_math = AdamArithmetic()
        self._inputs: dict[int, _Inputs] = {}

    def _stacked(
        self,
        first: TD3,
        name: str,
        share: StackedMLP | None = None,
        index: int = 0,
        cols: slice = slice(None),
    ) -> StackedMLP:
        """Network ``name`` (critic ``index`` of it, in columns ``cols`` of the stacked
        vectors) of every member as one StackedMLP (``first``'s kernel the template)."""
        return StackedMLP(
            self.data[name][:, cols],
            self.grad[name][:, cols],
            first.kernel(name, index),
            share=share,
        )

    def __len__(self) -> int:
        return len(self.agents)

    def _buffers(self, batch: int) -> _Inputs:
        """The preallocated inputs for batch size ``batch`` (made at first use)."""
        buf = self._inputs.get(batch)
        if buf is not None:
            return buf
        k, o, a = len(self.agents), self.obs_dim, self.act_dim
        f = self.row_fields
        with torch.inference_mode(False):
            rows_t = torch.zeros(k, batch, f[-1].stop)
            rows = rows_t.numpy()
            discount_np = np.zeros((k, batch, 1), dtype=np.float32)
            sums = torch.zeros(2 + len(self.critics), k)
            noise = agent_buffer(k, batch, a)
            neg_inv_b = agent_buffer(k, batch, 1).fill_(-1.0 / batch)
            # inputs in the layouts the networks' products were probed with
            buf = self._inputs[batch] = _Inputs(
                rows=rows,
                rows_t=rows_t,
                obs=agent_buffer(k, batch, o),
                next_obs=agent_buffer(k, batch, o),
                x=agent_buffer(k, batch, o + a),
                xa=agent_buffer(k, batch, o + a),
                xt=agent_buffer(k, batch, o + a),
                rewards=rows_t[:, :, f[2]],
                terminated_np=rows[:, :, f[4]],
                discount_np=discount_np,
                discount=torch.from_numpy(discount_np),
                noise=noise,
                noises=noise.unbind(0),
                smoothed=agent_buffer(k, batch, a),
                next_q=agent_buffer(k, batch, 1),
                y=agent_buffer(k, batch, 1),
                diff=[agent_buffer(k, batch, 1) for _ in self.critics],
                sq=[agent_buffer(k, batch, 1) for _ in self.critics],
                neg_inv_b=neg_inv_b,
                grad_action=self.critic.workspace(batch).gin[:, :, o:],
                two_over_b=scalar(2.0 / batch),
                sums=sums,
                sums_np=sums.numpy(),
                count=np.float32(batch),
            )
        for t in (buf.obs, buf.next_obs):
            assert t.stride() == self.actor.workspace(batch).inp.stride()
        for t in (buf.x, buf.xa, buf.xt):
            assert t.stride() == self.critic.workspace(batch).inp.stride()
        return buf

    # -- inputs --------------------------------------------------------------------------------

    def sample(
        self, buffers: Sequence[ReplayBuffer | None], rngs: Sequence[Any], batch: int
    ) -> None:
        """Draw each member's minibatch into the update's rows, exactly as
        ``ReplayBuffer.sample(batch, rng)`` draws it (the same ``rng.integers`` call, the same
        rows). A ``None`` buffer (a failed member) gets a copy of another member's rows."""
        rows = self._buffers(batch).rows
        spare = None
        for i, (b, rng) in enumerate(zip(buffers, rngs, strict=True)):
            if b is None:
                continue
            idx = rng.integers(0, b.size, size=batch)
            b.rows.take(idx, 0, out=rows[i], mode="clip")  # indices are in range: = rows[idx]
            spare = i
        if spare is None:
            raise ValueError("population: no member to sample for")
        for i, b in enumerate(buffers):
            if b is None:
                rows[i] = rows[spare]

    def _load(self, batches: Sequence[Batch]) -> int:
        """Copy ``batches`` (one per member) into the update's rows; returns B."""
        if len(batches) != len(self.agents):
            raise ValueError(f"population: {len(batches)} batches for {len(self.agents)} agents")
        size = batches[0].obs.shape[0]
        rows = self._buffers(size).rows
        f = self.row_fields
        for i, b in enumerate(batches):
            rows[i, :, f[0]] = b.obs
            rows[i, :, f[1]] = b.actions
            rows[i, :, f[2]] = b.rewards[:, None]
            rows[i, :, f[3]] = b.next_obs
            rows[i, :, f[4]] = b.terminated[:, None]
        return size

    # -- passes --------------------------------------------------------------------------------

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions (K, act_dim) float32 for observations (K, obs_dim)."""
        inp = self.actor.workspace(1).inp
        with torch.inference_mode():
            np.copyto(inp.numpy()[:, 0, :], obs, casting="same_kind")
            return self.actor.forward(inp).numpy()[:, 0, :].copy()

    def target(self, batches: Sequence[Batch]) -> Tensor:
        """Critic regression targets y (K, B, 1)."""
        buf = self._buffers(self._load(batches))
        with torch.inference_mode():
            self._prepare(buf)
            y = self._q_target(buf)
        return y.clone()

    def _prepare(self, buf: _Inputs) -> None:
        f = self.row_fields
        rows_t = buf.rows_t
        buf.obs.copy_(rows_t[:, :, f[0]])
        buf.next_obs.copy_(rows_t[:, :, f[3]])
        buf.x.copy_(rows_t[:, :, f[0].start : f[1].stop])
        # gamma (1 - terminated) as the single run computes it (float32 numpy)
        np.subtract(np.float32(1.0), buf.terminated_np, out=buf.discount_np)
        np.multiply(buf.discount_np, np.float32(self.gamma), out=buf.discount_np)

    def _q_target(self, buf: _Inputs) -> Tensor:
        """``TD3._q_target_manual`` per member: the smoothed target action (each member's
        noise from its own generator, the single run's ``randn_like`` on a (B, act_dim)
        tensor), the min of the target critics, ``rewards + gamma (1 - terminated) next_q``."""
        mu = self.actor_target.forward(buf.next_obs)
        if self.policy_noise:
            for gen, noise in zip(self.generators, buf.noises, strict=True):
                torch.randn(noise.shape, generator=gen, out=noise)
            buf.noise.mul_(self.policy_noise).clamp_(-self.noise_clip, self.noise_clip)
            mu = torch.add(mu, buf.noise, out=buf.smoothed).clamp_(-1.0, 1.0)
        torch.cat((buf.next_obs, mu), 2, out=buf.xt)
        qs = [net.forward(buf.xt) for net in self.critic_targets]
        next_q = qs[0] if len(qs) == 1 else torch.minimum(qs[0], qs[1], out=buf.next_q)
        return torch.mul(buf.discount, next_q, out=buf.y).add_(buf.rewards)

    def _adam_step(self, name: str) -> None:
        """Adam (torch's single-tensor arithmetic, as FlatAdam) on every member's row; members
        with equal learning rates are stepped together."""
        s, data, grad = self.adam[name], self.data[name], self.grad[name]
        groups = self._groups[name]
        steps = self.steps[name] + 1
        denom = self._denom[name]
        bias_correction1 = self._adam_math.moments(
            s, grad, steps, groups[0]["betas"], groups[0]["eps"], denom
        )
        lrs = [g["lr"] for g in groups]
        cached = self._lr_cache.get(name)
        if cached is None or cached[0] != lrs:
            cached = self._lr_cache[name] = (lrs, _lr_runs(lrs))
        runs = cached[1]
        if len(runs) == 1:
            data.addcdiv_(s.exp_avg, denom, value=-(runs[0][2] / bias_correction1))
        else:
            for start, stop, lr in runs:
                data[start:stop].addcdiv_(
                    s.exp_avg[start:stop], denom[start:stop], value=-(lr / bias_correction1)
                )
        for agent in self.agents:
            agent.flat_adam(name).steps = steps
        self.steps[name] = steps

    def update(self, batches: Sequence[Batch]) -> list[dict[str, float]]:
        """One update of every member on its own batch; per-member statistics, the keys of
        ``TD3.update``'s (``actor_loss`` only at an actor update; not checked for finiteness:
        a member whose numbers blow up does not affect the others)."""
        return self.update_sampled(self._load(batches))

    def update_sampled(self, batch: int) -> list[dict[str, float]]:
        """:meth:`update` on the rows drawn by :meth:`sample` (batch size ``batch``)."""
        buf = self._buffers(batch)
        with torch.inference_mode():
            actor = self._update(buf)
        s = buf.sums_np / buf.count  # float32 sum / count, as the single run's means
        s[2] = -s[2]
        if len(self.critics) == 2:  # the float32 sum of the critics' losses, as the single run
            s[0] += s[3]
        keys = STAT_KEYS if actor else STAT_KEYS[:2]
        return [dict(zip(keys, row, strict=False)) for row in s.T.tolist()]

    def _update(self, buf: _Inputs) -> bool:
        """One update; True if the actor (and its statistic) was updated."""
        self._prepare(buf)
        y = self._q_target(buf)
        rows = [0, *range(3, 2 + len(self.critics))]  # each critic's squared-error row
        for i, (critic, row) in enumerate(zip(self.critics, rows, strict=True)):
            q = critic.forward(buf.x)
            diff = torch.sub(q, y, out=buf.diff[i])
            torch.sum(torch.pow(diff, 2, out=buf.sq[i]), (1, 2), out=buf.sums[row])
            if i == 0:
                torch.sum(q, (1, 2), out=buf.sums[1])
            # d mean((q - y)^2) / dq = 2 (q - y) / B, as the single run
            d = critic.workspace(q.shape[1]).d[-1]
            critic.backward(torch.mul(diff, buf.two_over_b, out=d))
        if self.grad_clip:
            for agent in self.agents:
                agent.clip_gradients("critic")
        self._adam_step("critic")
        self.updates += 1
        actor = self.updates % self.policy_delay == 0
        if actor:
            self._update_actor(buf)
        if self.updates % self.target_update_interval == 0:
            self.data["critic_target"].lerp_(self.data["critic"], self.tau)
            self.data["actor_target"].lerp_(self.data["actor"], self.tau)
        for agent in self.agents:
            agent.updates = self.updates
        return actor

    def _update_actor(self, buf: _Inputs) -> None:
        """The actor's step: -mean Q_1(s, mu(s)) back through the first critic."""
        critic = self.critic
        obs = buf.obs
        action = self.actor.forward(obs)
        q_pi = critic.forward(torch.cat((obs, action), 2, out=buf.xa))
        torch.sum(q_pi, (1, 2), out=buf.sums[2])
        critic.backward(buf.neg_inv_b, params=False, inputs=True)
        self.actor.backward(buf.grad_action)
        if self.grad_clip:
            for agent in self.agents:
                agent.clip_gradients("actor")
        self._adam_step("actor")


#: The name the DDPG-only learner had (it trains DDPG as TD3's special case).
PopulationDDPG = PopulationTD3
