"""DDPG (Lillicrap et al. 2016) as the paper's section 2.2 states it, and TD3 on top of it.

Every number is a constructor argument (from the ``agent`` and ``network`` config groups).
The critic target is ``y = r + gamma (1 - terminated) Q'(s', mu'(s'))``: only a real
termination stops the bootstrap; a truncated transition is stored as non-terminal.

Two backends compute the same update: ``autograd`` (plain torch: modules, autograd, Adam) and
``manual`` (the default: :mod:`omniexp.agents.manual`'s hand-written backward over flat
parameter vectors, bit-for-bit the same numbers, about 3x faster on the paper's networks).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import torch
from torch import nn

from omniexp.agents.kernels import scalar
from omniexp.agents.manual import FlatAdam, FlatParams, ManualStorage, MLPKernel
from omniexp.agents.networks import Actor, Critic
from omniexp.agents.replay import Batch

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


class DDPG:
    """Actor-critic with target networks and soft updates.

    Args:
        obs_dim, act_dim: sizes from the env's state and action definitions.
        actor_hidden, critic_hidden: hidden layer widths (Tables 1-2: 32, 256, 32).
        activation: hidden activation (tanh in the paper).
        actor_lr, critic_lr: Adam learning rates (1e-4, 1e-3).
        gamma: discount (0.9). tau: soft replacement factor (0.001).
        target_update_interval: C, update targets every C learner updates (1).
        grad_clip: optional max gradient norm (None = off, as in the paper).
        backend: ``manual`` (hand-written backward, fast) or ``autograd``; same numbers.
    """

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
    ) -> None:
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
        self.gamma, self.tau = float(gamma), float(tau)
        self.target_update_interval = int(target_update_interval)
        self.grad_clip = grad_clip
        self.actor = Actor(obs_dim, act_dim, actor_hidden, activation)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic = self._make_critic(obs_dim, act_dim, critic_hidden, activation)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=critic_lr)
        self.updates = 0
        self.backend = backend
        if backend == "manual":
            self._init_manual()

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
        self._k_actor_target = MLPKernel(self.actor_target.net, share=self._k_actor)
        self._k_critics = [MLPKernel(c.net) for c in self._critic_nets(self.critic)]
        self._k_critic_targets = [
            MLPKernel(c.net, share=k)
            for c, k in zip(self._critic_nets(self.critic_target), self._k_critics, strict=True)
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

    def use_storage(self, storage: ManualStorage) -> None:
        """Move the weights and Adam state into ``storage`` (views, e.g. rows of a
        population's stacked tensors); values are kept, and the agent keeps working."""
        if self.backend != "manual":
            raise ValueError("agent.backend: must be manual to share storage")
        self._init_manual(storage)

    def flat(self, name: str) -> FlatParams:
        """The flat parameter vector of network ``name`` (manual backend)."""
        return self._flat[name]

    @staticmethod
    def _critic_nets(critic: nn.Module) -> list[Critic]:
        """The Critic modules inside ``critic`` (one for DDPG)."""
        return [cast(Critic, critic)]

    def _make_critic(
        self, obs_dim: int, act_dim: int, hidden: Sequence[int], activation: str
    ) -> nn.Module:
        return Critic(obs_dim, act_dim, hidden, activation)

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

    def _q_target(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        next_q = self.critic_target(batch["next_obs"], self.actor_target(batch["next_obs"]))
        return batch["rewards"] + self.gamma * (1.0 - batch["terminated"]) * next_q

    def _tensors(self, batch: Batch) -> dict[str, torch.Tensor]:
        terminated = batch.terminated[:, None]
        return {
            "obs": torch.from_numpy(batch.obs),
            "actions": torch.from_numpy(batch.actions),
            "rewards": torch.from_numpy(batch.rewards[:, None]),
            "next_obs": torch.from_numpy(batch.next_obs),
            "terminated": torch.from_numpy(terminated),
            # gamma (1 - terminated) as torch computes it in float32 (manual backend)
            "discount": torch.from_numpy((np.float32(1.0) - terminated) * np.float32(self.gamma)),
        }

    def target(self, batch: Batch) -> torch.Tensor:
        """The critic regression target y, shape (B, 1)."""
        if self.backend == "manual":
            with torch.inference_mode():
                y = self._q_target_manual(self._tensors(batch))
            return y.clone()  # a normal tensor
        with torch.no_grad():
            return self._q_target(self._tensors(batch))

    def _q_target_manual(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        next_obs = batch["next_obs"]
        x = self._buffers(next_obs.shape[0]).xt
        torch.cat((next_obs, self._k_actor_target.forward(next_obs)), 1, out=x)
        return self._bootstrap(batch, self._k_critic_targets[0].forward(x))

    @staticmethod
    def _bootstrap(batch: dict[str, torch.Tensor], next_q: torch.Tensor) -> torch.Tensor:
        """``rewards + gamma (1 - terminated) next_q``, the same float32 operations in the same
        order (``discount`` = gamma (1 - terminated)), as a new tensor."""
        return torch.mul(batch["discount"], next_q).add_(batch["rewards"])

    def _step(self, opt: torch.optim.Optimizer, loss: torch.Tensor, params: Any) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.grad_clip:
            nn.utils.clip_grad_norm_(params, self.grad_clip)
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

    def _clip(self, params: Any) -> None:
        if self.grad_clip:
            nn.utils.clip_grad_norm_(params, self.grad_clip)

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
        self._clip(self.critic.parameters())
        self._adam["critic"].step()
        stats = {"critic_loss": float(loss), "q_mean": q_mean}
        self.updates += 1
        if self._actor_due():
            critic = self._k_critics[0]
            action = self._k_actor.forward(obs)
            q = critic.forward(torch.cat((obs, action), 1, out=buf.xa))
            actor_loss = -_mean(q)  # = (-q.mean()).item(): negation is exact
            critic.backward(buf.neg_inv_b, params=False, inputs=True)
            self._k_actor.backward(buf.grad_action)
            self._clip(self.actor.parameters())
            self._adam["actor"].step()
            stats["actor_loss"] = actor_loss
        if self.updates % self.target_update_interval == 0:
            self._flat["critic_target"].data.lerp_(self._flat["critic"].data, self.tau)
            self._flat["actor_target"].data.lerp_(self._flat["actor"].data, self.tau)
        return stats

    def _update_autograd(self, t: dict[str, torch.Tensor]) -> dict[str, float]:
        with torch.no_grad():
            y = self._q_target(t)
        critic_loss, q = self._critic_loss(t, y)
        self._step(self.critic_opt, critic_loss, self.critic.parameters())
        stats = {"critic_loss": critic_loss.item(), "q_mean": q.mean().item()}
        self.updates += 1
        if self._actor_due():
            # Gradients flow into the actor only: the critic's parameters are not updated here.
            self.critic.requires_grad_(False)
            actor_loss = -self.critic(t["obs"], self.actor(t["obs"])).mean()
            self.critic.requires_grad_(True)
            self._step(self.actor_opt, actor_loss, self.actor.parameters())
            stats["actor_loss"] = actor_loss.item()
        if self.updates % self.target_update_interval == 0:
            soft_update(self.critic_target, self.critic, self.tau)
            soft_update(self.actor_target, self.actor, self.tau)
        return stats

    def _critic_loss(
        self, t: dict[str, torch.Tensor], y: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean squared TD error and the Q values (B, 1) it was computed from."""
        q = self.critic(t["obs"], t["actions"])
        return ((q - y) ** 2).mean(), q

    def _actor_due(self) -> bool:
        return True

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


class TwinCritic(nn.Module):
    """Two independent critics; forward returns the first (used by the actor loss)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], activation: str) -> None:
        super().__init__()
        self.q1 = Critic(obs_dim, act_dim, hidden, activation)
        self.q2 = Critic(obs_dim, act_dim, hidden, activation)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.q1(obs, action)

    def both(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.q1(obs, action), self.q2(obs, action)


class TD3(DDPG):
    """TD3 (Fujimoto et al. 2018): twin critics with the min in the target, target-policy
    smoothing (clipped Gaussian noise on mu'(s')), and actor / target updates every
    ``policy_delay`` critic updates.

    Extra args: ``policy_noise`` and ``noise_clip`` in normalised action units,
    ``policy_delay`` (2 in the TD3 paper).
    """

    def __init__(
        self,
        *args: Any,
        policy_noise: float = 0.2,
        noise_clip: float = 0.5,
        policy_delay: int = 2,
        **kwargs: Any,
    ) -> None:
        if policy_delay < 1:
            raise ValueError(f"agent.policy_delay: must be >= 1, got {policy_delay}")
        if not policy_noise >= 0 or not noise_clip >= 0:
            raise ValueError("agent.policy_noise, agent.noise_clip: must be >= 0")
        self.policy_noise, self.noise_clip, self.policy_delay = (
            policy_noise,
            noise_clip,
            int(policy_delay),
        )
        super().__init__(*args, **kwargs)
        self.target_update_interval = self.policy_delay * self.target_update_interval

    def _make_critic(
        self, obs_dim: int, act_dim: int, hidden: Sequence[int], activation: str
    ) -> nn.Module:
        return TwinCritic(obs_dim, act_dim, hidden, activation)

    @staticmethod
    def _critic_nets(critic: nn.Module) -> list[Critic]:
        return [cast(Critic, critic.q1), cast(Critic, critic.q2)]

    def _smoothed_next_action(self, mu: torch.Tensor) -> torch.Tensor:
        noise = (torch.randn_like(mu) * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
        return (mu + noise).clamp(-1.0, 1.0)

    def _q_target_manual(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        next_obs = batch["next_obs"]
        x = self._buffers(next_obs.shape[0]).xt
        mu = self._smoothed_next_action(self._k_actor_target.forward(next_obs))
        torch.cat((next_obs, mu), 1, out=x)
        q1, q2 = (k.forward(x) for k in self._k_critic_targets)
        return self._bootstrap(batch, torch.min(q1, q2))

    def _q_target(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        next_obs = batch["next_obs"]
        next_action = self._smoothed_next_action(self.actor_target(next_obs))
        q1, q2 = self.critic_target.both(next_obs, next_action)  # type: ignore[operator]
        return batch["rewards"] + self.gamma * (1.0 - batch["terminated"]) * torch.min(q1, q2)

    def _critic_loss(
        self, t: dict[str, torch.Tensor], y: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        q1, q2 = self.critic.both(t["obs"], t["actions"])  # type: ignore[operator]
        return ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean(), q1

    def _actor_due(self) -> bool:
        return self.updates % self.policy_delay == 0
