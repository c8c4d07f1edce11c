"""TD3 (Fujimoto et al. 2018), and DDPG (Lillicrap et al. 2016) as its special case.

DDPG is TD3 with one critic, the actor and targets updated at every critic update (policy
delay 1) and no target-policy smoothing (Stable-Baselines3's ``DDPG(TD3)``): one learner, as
the paper's section 2.2 states DDPG. Every number is a constructor argument (from the
``agent`` and ``network`` config groups). The critic target is ``y = r + gamma
(1 - terminated) min_i Q'_i(s', mu'(s') + noise)``: only a real termination stops the
bootstrap; a truncated transition is stored as non-terminal. With n-step returns
(``agent.n_step``, :mod:`omniexp.train.nstep`) ``r`` is the stored k-step return, ``s'`` the
state k steps later and ``gamma`` the batch's own ``gamma^k``.

Two backends compute the same update: ``autograd`` (plain torch: modules, autograd, Adam) and
``manual`` (the default: :mod:`omniexp.agents.manual`'s hand-written backward over flat
parameter vectors, the same kernels, about 3x faster on the paper's networks).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from omniexp.agents.kernels import scalar
from omniexp.agents.manual import FlatAdam, FlatParams, ManualStorage, MLPKernel
from omniexp.agents.networks import Actor, Critic, GaussianActor
from omniexp.agents.replay import Batch
from omniexp.agents.search import search_targets

BACKENDS = ("manual", "autograd")
NETWORKS = ("actor", "actor_target", "critic", "critic_target")


@dataclass
class _Buffers:
    """The manual learner's preallocated inputs at one batch size: the critic's input
    (obs, action) for the critic loss ``x``, for the actor loss ``xa`` and for the target
    ``xt``; per critic the TD error ``diff``; the constant dL/dQ of the actor loss
    ``neg_inv_b`` (-1/B); ``grad_action``, the view of the critic's input gradient that is
    dL/d(action); the scale of dL/dQ of the critic loss ``two_over_b`` (2/B, 0-dim)."""

    x: torch.Tensor
    xa: torch.Tensor
    xt: torch.Tensor
    diff: list[torch.Tensor]
    neg_inv_b: torch.Tensor
    grad_action: torch.Tensor
    two_over_b: torch.Tensor


def _mean(x: torch.Tensor) -> float:
    """``x.mean().item()`` with one aten call fewer: torch's mean is the sum divided by the
    count in float32, and so is this (the same sum kernel, the same IEEE division)."""
    return float(np.float32(x.sum().item()) / np.float32(x.numel()))


class NonFiniteError(RuntimeError):
    """A loss or Q value became NaN or infinite."""


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """theta' <- tau theta + (1 - tau) theta', in place."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)


def _check_unit_interval(key: str, value: float, *, closed_low: bool = False) -> None:
    ok = (0 <= value <= 1) if closed_low else (0 < value <= 1)
    if not ok:
        raise ValueError(f"agent.{key}: must be in {'[' if closed_low else '('}0, 1], got {value}")


class TwinCritic(nn.Module):
    """Two independent critics; forward returns the first (used by the actor loss)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int],
        activation: str,
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        self.q1 = Critic(obs_dim, act_dim, hidden, activation, layer_norm)
        self.q2 = Critic(obs_dim, act_dim, hidden, activation, layer_norm)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.q1(obs, action)

    def both(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.q1(obs, action), self.q2(obs, action)


def critic_nets(critic: nn.Module) -> list[Critic]:
    """The Critic modules inside ``critic``: itself (one critic) or a TwinCritic's two."""
    if isinstance(critic, TwinCritic):
        return [critic.q1, critic.q2]
    assert isinstance(critic, Critic)
    return [critic]


def min_q(qs: list[torch.Tensor]) -> torch.Tensor:
    """The critics' Q values (B, 1) each, reduced to their elementwise min."""
    return qs[0] if len(qs) == 1 else torch.min(qs[0], qs[1])


class TD3:
    """Actor-critic with target networks, soft updates, ``n_critics`` critics (the min of the
    target critics in the target), target-policy smoothing (clipped Gaussian noise on
    mu'(s')) and actor / target updates every ``policy_delay`` critic updates.

    Args:
        obs_dim, act_dim: sizes from the env's state and action definitions.
        actor_hidden, critic_hidden: hidden layer widths (Tables 1-2: 32, 256, 32).
        activation: hidden activation (tanh in the paper).
        actor_lr, critic_lr: Adam learning rates (1e-4, 1e-3).
        gamma: discount (0.9). tau: soft replacement factor (0.001).
        target_update_interval: C, update targets every C actor updates (1).
        grad_clip: optional max gradient norm (None = off, as in the paper).
        backend: ``manual`` (hand-written backward, fast) or ``autograd``; same numbers.
        policy_noise, noise_clip: the smoothing noise's scale and clip in normalised action
            units; ``policy_noise`` 0 turns smoothing off (no random draw).
        policy_delay: critic updates per actor update (2 in the TD3 paper).
        n_critics: 1 or 2.
        caps_temporal, caps_spatial: weights of CAPS's smoothness terms in the actor loss
            (Mysore et al. 2021, here with squared distances): ``caps_temporal`` *
            mean_B |mu(s) - mu(s')|^2 over replayed (s, s') and ``caps_spatial`` *
            mean_B |mu(s) - mu(s + n)|^2, n ~ N(0, ``caps_sigma``^2) per observation entry
            (torch's RNG). 0 (default): off, nothing computed or drawn.
        critic_layer_norm: a LayerNorm before each hidden activation of the critics
            (``network.critic_layer_norm``; not in populations).
        preactivation_penalty: weight lambda of ``lambda * mean(u^2)`` in the actor loss, u
            (B, act_dim) the actor's output before its tanh: keeps the actor out of the
            saturated tanh, where its gradient vanishes (0, default: off; not with CAPS
            terms, not in populations).
        search_samples: M > 0 turns on the critic's search as the actor's target
            (:func:`omniexp.agents.search.search_targets`): at each actor update the first
            ``search_states`` states of the batch rate M random candidate actions with the
            min of the online critics, and where the best beats the actor's action by more
            than ``search_margin`` the actor loss adds ``search_weight * |mu(s) - a*|^2 / B``
            (a* the best candidate, B the batch). Escapes the local maxima of Q in the action
            that the deterministic policy gradient climbs. 0 (default): off, nothing drawn;
            not in populations.
    """

    #: whether the trainer explores by sampling the policy (:meth:`sample_batch`, SAC)
    #: instead of adding ``agent.noise`` to the greedy action
    stochastic = False

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        actor_hidden: Sequence[int] = (32, 256, 32),
        critic_hidden: Sequence[int] = (32, 256, 32),
        activation: str = "tanh",
        actor_lr: float = 1e-4,
        critic_lr: float = 1e-3,
        gamma: float = 0.9,
        tau: float = 0.001,
        target_update_interval: int = 1,
        grad_clip: float | None = None,
        backend: str = "manual",
        *,
        policy_noise: float = 0.2,
        noise_clip: float = 0.5,
        policy_delay: int = 2,
        n_critics: int = 2,
        caps_temporal: float = 0.0,
        caps_spatial: float = 0.0,
        caps_sigma: float = 0.05,
        critic_layer_norm: bool = False,
        preactivation_penalty: float = 0.0,
        search_samples: int = 0,
        search_states: int = 64,
        search_margin: float = 1.0,
        search_weight: float = 5.0,
    ) -> None:
        if search_samples != 0 and not search_samples >= 2:
            raise ValueError(f"agent.search_samples: must be 0 (off) or >= 2, got {search_samples}")
        if not search_states >= 1:
            raise ValueError(f"agent.search_states: must be >= 1, got {search_states}")
        if not search_margin >= 0:
            raise ValueError(f"agent.search_margin: must be >= 0, got {search_margin}")
        if not search_weight > 0:
            raise ValueError(f"agent.search_weight: must be > 0, got {search_weight}")
        self.search_samples, self.search_states = int(search_samples), int(search_states)
        self.search_margin, self.search_weight = float(search_margin), float(search_weight)
        for key, value in (
            ("caps_temporal", caps_temporal),
            ("caps_spatial", caps_spatial),
            ("caps_sigma", caps_sigma),
            ("preactivation_penalty", preactivation_penalty),
        ):
            if not value >= 0:
                raise ValueError(f"agent.{key}: must be >= 0 (0 = off), got {value}")
        self.caps_temporal, self.caps_spatial = float(caps_temporal), float(caps_spatial)
        self.caps_sigma = float(caps_sigma)
        self.preactivation_penalty = float(preactivation_penalty)
        if self.preactivation_penalty and self.smoothing:
            raise ValueError(
                "agent.preactivation_penalty: not with CAPS terms (agent.caps_temporal, "
                "agent.caps_spatial); set one of them to 0"
            )
        if policy_delay < 1:
            raise ValueError(f"agent.policy_delay: must be >= 1, got {policy_delay}")
        if not policy_noise >= 0 or not noise_clip >= 0:
            raise ValueError("agent.policy_noise, agent.noise_clip: must be >= 0")
        if n_critics not in (1, 2):
            raise ValueError(f"agent.n_critics: must be 1 or 2, got {n_critics}")
        if backend not in BACKENDS:
            raise ValueError(
                f"agent.backend: must be one of {', '.join(BACKENDS)}, got {backend!r}"
            )
        for key, lr in (("actor_lr", actor_lr), ("critic_lr", critic_lr)):
            if not lr > 0:
                raise ValueError(f"agent.{key}: must be > 0, got {lr}")
        _check_unit_interval("gamma", gamma)
        _check_unit_interval("tau", tau)
        if target_update_interval < 1:
            raise ValueError(
                f"agent.target_update_interval: must be >= 1, got {target_update_interval}"
            )
        self.policy_noise, self.noise_clip = policy_noise, noise_clip
        self.policy_delay = int(policy_delay)
        self.n_critics = int(n_critics)
        self.gamma, self.tau = float(gamma), float(tau)
        # in critic updates
        self.target_update_interval = self.policy_delay * int(target_update_interval)
        self.grad_clip = grad_clip
        self.actor: Actor | GaussianActor = self._build_actor(
            obs_dim, act_dim, actor_hidden, activation
        )
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        # One critic is a plain Critic, two a TwinCritic: the state_dict keys of DDPG and TD3
        # checkpoints ("net.*", "q1.net.*") stay what they were.
        self.critic: nn.Module = (
            Critic(obs_dim, act_dim, critic_hidden, activation, critic_layer_norm)
            if n_critics == 1
            else TwinCritic(obs_dim, act_dim, critic_hidden, activation, critic_layer_norm)
        )
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self._critics, self._critic_targets = (
            critic_nets(self.critic),
            critic_nets(self.critic_target),
        )
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=critic_lr)
        self.updates = 0
        self.backend = backend
        if backend == "manual":
            self._init_manual()

    def _build_actor(
        self, obs_dim: int, act_dim: int, hidden: Sequence[int], activation: str
    ) -> Actor | GaussianActor:
        """The online actor (its target is a copy): TD3's deterministic :class:`Actor`."""
        return Actor(obs_dim, act_dim, hidden, activation)

    def _init_manual(self, storage: ManualStorage | None = None) -> None:
        """Flatten every network and build the kernels of :mod:`omniexp.agents.manual`."""
        self._flat = {
            name: FlatParams(getattr(self, name), *(storage.params[name] if storage else ()))
            for name in NETWORKS
        }
        # the two optimisers step one after the other: one buffer for their denominators
        scratch = torch.empty(max(self._flat[n].data.numel() for n in ("actor", "critic")))
        self._adam = {
            name: FlatAdam(
                self._flat[name],
                getattr(self, f"{name}_opt"),
                storage.adam[name] if storage else None,
                scratch,
            )
            for name in ("actor", "critic")
        }
        # A target network's passes end before its online network's begin (and the act()
        # batch size has its own buffers): each pair shares its buffers.
        self._k_actor = MLPKernel(self.actor.net)
        self._k_actor.keep_preactivation = self.preactivation_penalty > 0
        self._k_actor_target = MLPKernel(self.actor_target.net, share=self._k_actor)
        self._k_critics = [MLPKernel(c.net) for c in self._critics]
        self._k_critic_targets = [
            MLPKernel(c.net, share=k)
            for c, k in zip(self._critic_targets, self._k_critics, strict=True)
        ]
        self._bufs: dict[int, _Buffers] = {}

    def _buffers(self, batch: int) -> _Buffers:
        """The preallocated inputs for batch size ``batch`` (made at first use)."""
        buf = self._bufs.get(batch)
        if buf is None:
            critic = self._k_critics[0]
            width = critic.layers[0].weight.shape[1]
            act_dim = self._k_actor.layers[-1].weight.shape[0]
            with torch.inference_mode(False):  # normal tensors, writable in and out of it
                buf = self._bufs[batch] = _Buffers(
                    x=torch.empty(batch, width),
                    xa=torch.empty(batch, width),
                    xt=torch.empty(batch, width),
                    diff=[torch.empty(batch, 1) for _ in self._k_critics],
                    neg_inv_b=torch.full((batch, 1), -1.0 / batch),
                    grad_action=critic.workspace(batch).gin[:, width - act_dim :],
                    two_over_b=scalar(2.0 / batch),
                )
        return buf

    # -- the manual backend's parts, for a population's stacked learner ------------------------

    def use_storage(self, storage: ManualStorage) -> None:
        """Move the weights and Adam state into ``storage`` (views, e.g. rows of a
        population's stacked tensors); values are kept, and the agent keeps working."""
        if self.backend != "manual":
            raise ValueError("agent.backend: must be manual to share storage")
        self._init_manual(storage)

    def flat(self, name: str) -> FlatParams:
        """The flat parameter vector of network ``name`` (one of :data:`NETWORKS`)."""
        return self._flat[name]

    def flat_adam(self, name: str) -> FlatAdam:
        """The flat Adam of optimiser ``name`` (``actor`` or ``critic``); its ``steps`` is the
        step count its bias correction uses."""
        return self._adam[name]

    def kernel(self, name: str, index: int = 0) -> MLPKernel:
        """The forward / backward kernel of network ``name`` (one of :data:`NETWORKS`); for
        the critics, of critic ``index``."""
        if name == "actor":
            return self._k_actor
        if name == "actor_target":
            return self._k_actor_target
        return (self._k_critics if name == "critic" else self._k_critic_targets)[index]

    def clip_gradients(self, name: str) -> None:
        """Clip the gradients of network ``name`` (``actor`` or ``critic``) to ``grad_clip``
        (torch's ``clip_grad_norm_``); nothing if clipping is off."""
        if self.grad_clip:
            nn.utils.clip_grad_norm_(getattr(self, name).parameters(), self.grad_clip)

    # -- acting and learning ----------------------------------------------------------------

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Greedy action mu(s), shape (act_dim,), in [-1, 1]; no noise."""
        if isinstance(obs, np.ndarray) and obs.dtype == np.float32:
            x = torch.from_numpy(obs[None])
        else:
            x = torch.as_tensor(obs, dtype=torch.float32)[None]
        if self.backend == "manual":
            # Inference mode (as in the update): the kernels build no graph, and torch
            # skips its autograd dispatch; the output buffer is copied out.
            with torch.inference_mode():
                return self._k_actor.forward(x).numpy()[0].copy()
        with torch.no_grad():
            return self.actor(x)[0].numpy()

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions (N, act_dim) for observations (N, obs_dim), one forward pass; one
        row gives :meth:`act`'s numbers."""
        if isinstance(obs, np.ndarray) and obs.dtype == np.float32 and obs.flags.c_contiguous:
            x = torch.from_numpy(obs)
        else:
            x = torch.as_tensor(np.ascontiguousarray(obs), dtype=torch.float32)
        if self.backend == "manual":
            with torch.inference_mode():
                return self._k_actor.forward(x).numpy().copy()
        with torch.no_grad():
            return self.actor(x).numpy()

    def sample_batch(self, obs: np.ndarray) -> np.ndarray:
        """A stochastic agent's exploring actions (:attr:`stochastic`); TD3 and DDPG explore
        with ``agent.noise`` on :meth:`act_batch` instead."""
        raise NotImplementedError(f"{type(self).__name__} is not a stochastic policy")

    def _smoothed(self, mu: torch.Tensor) -> torch.Tensor:
        """The target action mu'(s') (B, act_dim) with clipped Gaussian noise (torch's RNG),
        or ``mu`` itself, drawing nothing, when ``policy_noise`` is 0."""
        if self.policy_noise == 0:
            return mu
        noise = (torch.randn_like(mu) * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
        return (mu + noise).clamp(-1.0, 1.0)

    def _q_target(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        next_obs = batch["next_obs"]
        next_action = self._smoothed(self.actor_target(next_obs))
        return self._bootstrap(
            batch, min_q([c(next_obs, next_action) for c in self._critic_targets])
        )

    def _bootstrap(self, batch: dict[str, torch.Tensor], next_value: torch.Tensor) -> torch.Tensor:
        """``r + gamma (1 - terminated) next_value`` (B, 1) from the value of s' (B, 1)."""
        if "n_step" in batch:  # each transition's own gamma^k (1 - terminated)
            return batch["rewards"] + batch["discount"] * next_value
        return batch["rewards"] + self.gamma * (1.0 - batch["terminated"]) * next_value

    def _tensors(self, batch: Batch) -> dict[str, torch.Tensor]:
        terminated = batch.terminated[:, None]
        # gamma (1 - terminated) as torch computes it in float32 (manual backend); with
        # n-step returns the stored gamma^k in place of gamma
        gamma = np.float32(self.gamma) if batch.discount is None else batch.discount[:, None]
        tensors = {
            "obs": torch.from_numpy(batch.obs),
            "actions": torch.from_numpy(batch.actions),
            "rewards": torch.from_numpy(batch.rewards[:, None]),
            "next_obs": torch.from_numpy(batch.next_obs),
            "terminated": torch.from_numpy(terminated),
            "discount": torch.from_numpy((np.float32(1.0) - terminated) * gamma),
        }
        if batch.discount is not None:
            tensors["n_step"] = tensors["discount"]  # a marker for the autograd target
        return tensors

    def target(self, batch: Batch) -> torch.Tensor:
        """The critic regression target y, shape (B, 1)."""
        if self.backend == "manual":
            with torch.inference_mode():
                y = self._q_target_manual(self._tensors(batch))
            return y.clone()  # a normal tensor
        with torch.no_grad():
            return self._q_target(self._tensors(batch))

    def _q_target_manual(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """:meth:`_q_target` with the kernels: ``rewards + gamma (1 - terminated) next_q``, the
        same float32 operations in the same order (``discount`` = gamma (1 - terminated))."""
        next_obs = batch["next_obs"]
        x = self._buffers(next_obs.shape[0]).xt
        mu = self._smoothed(self._k_actor_target.forward(next_obs))
        torch.cat((next_obs, mu), 1, out=x)
        next_q = min_q([k.forward(x) for k in self._k_critic_targets])
        return torch.mul(batch["discount"], next_q).add_(batch["rewards"])

    def _step(self, opt: torch.optim.Optimizer, loss: torch.Tensor, name: str) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        self.clip_gradients(name)
        opt.step()

    def update(self, batch: Batch) -> dict[str, float]:
        """One learner step on a minibatch; returns losses and the mean Q."""
        if self.backend == "manual":
            # No graph is built: inference mode skips torch's autograd dispatch per op
            # (the buffers and parameters written are normal tensors: allowed, same numbers).
            with torch.inference_mode():
                stats = self._update_manual(self._tensors(batch))
        else:
            stats = self._update_autograd(self._tensors(batch))
        if not all(math.isfinite(v) for v in stats.values()):
            raise NonFiniteError(f"non-finite learner statistics at update {self.updates}: {stats}")
        return stats

    def _update_manual(self, t: dict[str, torch.Tensor]) -> dict[str, float]:
        """:meth:`_update_autograd`'s computation with the hand-written backward."""
        obs = t["obs"]
        b = obs.shape[0]
        buf = self._buffers(b)
        y = self._q_target_manual(t)
        x = torch.cat((obs, t["actions"]), 1, out=buf.x)
        loss: np.float32 | None = None  # the float32 sum of the critics' mean squared errors
        q_mean = 0.0
        for i, kernel in enumerate(self._k_critics):
            q = kernel.forward(x)
            diff = torch.sub(q, y, out=buf.diff[i])
            term = np.float32(_mean(diff**2))
            loss = term if loss is None else np.float32(loss + term)
            # d mean((q - y)^2) / dq = 2 (q - y) / B, exactly as autograd's pow/mean backward.
            kernel.backward(torch.mul(diff, buf.two_over_b, out=kernel.workspace(b).d[-1]))
            if i == 0:
                q_mean = _mean(q)
        assert loss is not None
        self.clip_gradients("critic")
        self._adam["critic"].step()
        stats = {"critic_loss": float(loss), "q_mean": q_mean}
        self.updates += 1
        if self._actor_due():
            critic = self._k_critics[0]
            if self.smoothing:
                inputs = self._caps_inputs(t)
                out = self._k_actor.forward(inputs)
                action = out[:b]
            else:
                action = self._k_actor.forward(obs)
            q = critic.forward(torch.cat((obs, action), 1, out=buf.xa))
            actor_loss = -_mean(q)  # = (-q.mean()).item(): negation is exact
            critic.backward(buf.neg_inv_b, params=False, inputs=True)
            if self.search_samples:
                pull, stats["search_loss"], stats["search_fraction"] = self._search_pull(
                    obs, action
                )
                # d(weight |a - a*|^2 / B)/da = 2 weight (a - a*) / B on the searched rows
                buf.grad_action[: pull.shape[0]].add_(pull, alpha=2.0 * self.search_weight / b)
            if self.smoothing:
                grad, stats["caps_loss"] = self._caps_grad(out, buf.grad_action)
                self._k_actor.backward(grad)
            elif self.preactivation_penalty:
                # d(lambda mean(u^2))/du = 2 lambda u / (B act_dim), added after the tanh
                scale = 2.0 * self.preactivation_penalty / action.numel()
                self._k_actor.backward(buf.grad_action, output_penalty=scale)
                u = self._k_actor.output_preactivation(b)  # kept by _init_manual's flag
                stats["preactivation_loss"] = self.preactivation_penalty * _mean(u**2)
            else:
                self._k_actor.backward(buf.grad_action)
            self.clip_gradients("actor")
            self._adam["actor"].step()
            stats["actor_loss"] = actor_loss
        if self.updates % self.target_update_interval == 0:
            self._flat["critic_target"].data.lerp_(self._flat["critic"].data, self.tau)
            self._flat["actor_target"].data.lerp_(self._flat["actor"].data, self.tau)
        return stats

    def _update_autograd(self, t: dict[str, torch.Tensor]) -> dict[str, float]:
        with torch.no_grad():
            y = self._q_target(t)
        qs = [c(t["obs"], t["actions"]) for c in self._critics]
        critic_loss = ((qs[0] - y) ** 2).mean()
        for q in qs[1:]:
            critic_loss = critic_loss + ((q - y) ** 2).mean()
        self._step(self.critic_opt, critic_loss, "critic")
        stats = {"critic_loss": critic_loss.item(), "q_mean": qs[0].mean().item()}
        self.updates += 1
        if self._actor_due():
            # Gradients flow into the actor only: the critic's parameters are not updated here.
            self.critic.requires_grad_(False)
            if self.smoothing:
                b = t["obs"].shape[0]
                out = self.actor(self._caps_inputs(t))
                action = out[:b]
                actor_loss = -self._critics[0](t["obs"], action).mean()
                caps = self._caps_terms(out, b)
                loss = actor_loss + caps
                stats["caps_loss"] = caps.item()
            elif self.preactivation_penalty:
                assert isinstance(self.actor, Actor)  # TD3's, not SAC's (which refuses it)
                u = self.actor.preactivation(t["obs"])
                action = torch.tanh(u)
                actor_loss = -self._critics[0](t["obs"], action).mean()
                penalty = self.preactivation_penalty * (u**2).mean()
                loss = actor_loss + penalty
                stats["preactivation_loss"] = penalty.item()
            else:
                action = self.actor(t["obs"])
                actor_loss = loss = -self._critics[0](t["obs"], action).mean()
            if self.search_samples:
                pull, stats["search_loss"], stats["search_fraction"] = self._search_pull(
                    t["obs"], action
                )
                rows = pull.shape[0]
                # pull = better * (a - a*): the target is a* where better, else a (no gradient)
                target = action[:rows].detach() - pull
                term = ((action[:rows] - target) ** 2).sum() / action.shape[0]
                loss = loss + self.search_weight * term
            self.critic.requires_grad_(True)
            self._step(self.actor_opt, loss, "actor")
            stats["actor_loss"] = actor_loss.item()
        if self.updates % self.target_update_interval == 0:
            soft_update(self.critic_target, self.critic, self.tau)
            soft_update(self.actor_target, self.actor, self.tau)
        return stats

    # -- CAPS smoothness (off unless caps_temporal or caps_spatial > 0) --------------------------

    @property
    def smoothing(self) -> bool:
        return self.caps_temporal > 0 or self.caps_spatial > 0

    def _caps_inputs(self, t: dict[str, torch.Tensor]) -> torch.Tensor:
        """The actor's inputs (k B, obs_dim): obs, then next_obs (temporal term), then obs
        plus Gaussian noise (spatial term), each block only if its weight is > 0."""
        obs = t["obs"]
        blocks = [obs]
        if self.caps_temporal > 0:
            blocks.append(t["next_obs"])
        if self.caps_spatial > 0:
            blocks.append(obs + torch.randn_like(obs) * self.caps_sigma)
        return torch.cat(blocks, 0)

    def _caps_blocks(self, out: torch.Tensor, b: int) -> list[tuple[float, torch.Tensor]]:
        """(weight, mu(s) - mu(other)) per smoothness term, the others in input order."""
        terms, k = [], 1
        for weight in (self.caps_temporal, self.caps_spatial):
            if weight > 0:
                terms.append((weight, out[:b] - out[k * b : (k + 1) * b]))
                k += 1
        return terms

    def _caps_terms(self, out: torch.Tensor, b: int) -> torch.Tensor:
        """sum_w w * mean_B |mu(s) - mu(other)|^2 (autograd)."""
        return sum(
            (w * (d**2).sum(1).mean() for w, d in self._caps_blocks(out, b)),
            torch.zeros(()),
        )

    def _caps_grad(self, out: torch.Tensor, grad_action: torch.Tensor) -> tuple[Any, float]:
        """dL/d(actor output) (k B, act_dim) of -Q + the smoothness terms, and their value:
        +2 w d / B on the obs rows, -2 w d / B on the other block's rows."""
        b = grad_action.shape[0]
        grad = torch.zeros_like(out)
        grad[:b] = grad_action
        loss = 0.0
        k = 1
        for w, d in self._caps_blocks(out, b):
            loss += w * float((d**2).sum(1).mean())
            g = d * (2.0 * w / b)
            grad[:b] += g
            grad[k * b : (k + 1) * b] -= g
            k += 1
        return grad, loss

    def _search_pull(
        self, obs: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, float, float]:
        """(pull, loss, fraction): ``better * (mu(s) - a*)`` (S, act_dim) on the batch's first
        S = ``search_states`` rows, the search term's value and the fraction of the S states
        where the critic's best candidate a* beats mu(s) by more than ``search_margin``."""
        rows = min(self.search_states, obs.shape[0])
        with torch.no_grad():
            a = action[:rows].detach()
            best, better, _ = search_targets(
                self._critics, obs[:rows], a, self.search_samples, self.search_margin
            )
            pull = (a - best).mul_(better)
        loss = self.search_weight * float((pull**2).sum()) / obs.shape[0]
        return pull, loss, _mean(better)

    def _actor_due(self) -> bool:
        return self.updates % self.policy_delay == 0

    def state_dict(self) -> dict[str, Any]:
        return {
            "actor": self.actor.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for key in ("actor", "actor_target", "critic", "critic_target", "actor_opt", "critic_opt"):
            getattr(self, key).load_state_dict(state[key])
        self.updates = int(state["updates"])
        if self.backend == "manual":
            for adam in self._adam.values():
                adam.sync_in()


class DDPG(TD3):
    """DDPG as the paper's section 2.2 states it: :class:`TD3` with one critic, policy delay
    1 and no target-policy smoothing (so no draw from torch's RNG). Takes TD3's arguments but
    those four."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(
            *args, policy_noise=0.0, noise_clip=0.0, policy_delay=1, n_critics=1, **kwargs
        )
