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
from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import torch
from torch import nn

from omniexp.agents.manual import FlatAdam, FlatParams, ManualStorage, MLPKernel
from omniexp.agents.networks import Actor, Critic
from omniexp.agents.replay import Batch

BACKENDS = ("manual", "autograd")
NETWORKS = ("actor", "actor_target", "critic", "critic_target")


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
        self._adam = {
            name: FlatAdam(
                self._flat[name],
                getattr(self, f"{name}_opt"),
                storage.adam[name] if storage else None,
            )
            for name in ("actor", "critic")
        }
        self._k_actor = MLPKernel(self.actor.net)
        self._k_actor_target = MLPKernel(self.actor_target.net)
        self._k_critics = [MLPKernel(c.net) for c in self._critic_nets(self.critic)]
        self._k_critic_targets = [MLPKernel(c.net) for c in self._critic_nets(self.critic_target)]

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
        x = torch.as_tensor(obs, dtype=torch.float32)[None]
        if self.backend == "manual":  # the kernels read detached weights: no graph is built
            return self._k_actor.predict(x)[0].numpy()
        with torch.no_grad():
            return self.actor(x)[0].numpy()

    def _q_target(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        next_q = self.critic_target(batch["next_obs"], self.actor_target(batch["next_obs"]))
        return batch["rewards"] + self.gamma * (1.0 - batch["terminated"]) * next_q

    @staticmethod
    def _tensors(batch: Batch) -> dict[str, torch.Tensor]:
        return {
            "obs": torch.from_numpy(batch.obs),
            "actions": torch.from_numpy(batch.actions),
            "rewards": torch.from_numpy(batch.rewards)[:, None],
            "next_obs": torch.from_numpy(batch.next_obs),
            "terminated": torch.from_numpy(batch.terminated)[:, None],
        }

    def target(self, batch: Batch) -> torch.Tensor:
        """The critic regression target y, shape (B, 1)."""
        with torch.no_grad():
            if self.backend == "manual":
                return self._q_target_manual(self._tensors(batch))
            return self._q_target(self._tensors(batch))

    def _q_target_manual(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        next_obs = batch["next_obs"]
        mu = self._k_actor_target.predict(next_obs)
        next_q = self._k_critic_targets[0].predict(torch.cat([next_obs, mu], dim=-1))
        return batch["rewards"] + self.gamma * (1.0 - batch["terminated"]) * next_q

    def _step(self, opt: torch.optim.Optimizer, loss: torch.Tensor, params: Any) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.grad_clip:
            nn.utils.clip_grad_norm_(params, self.grad_clip)
        opt.step()

    def update(self, batch: Batch) -> dict[str, float]:
        """One learner step on a minibatch; returns losses and the mean Q."""
        if self.backend == "manual":
            stats = self._update_manual(self._tensors(batch))
        else:
            stats = self._update_autograd(self._tensors(batch))
        if not all(np.isfinite(v) for v in stats.values()):
            raise NonFiniteError(f"non-finite learner statistics at update {self.updates}: {stats}")
        return stats

    def _clip(self, params: Any) -> None:
        if self.grad_clip:
            nn.utils.clip_grad_norm_(params, self.grad_clip)

    def _update_manual(self, t: dict[str, torch.Tensor]) -> dict[str, float]:
        """:meth:`_update_autograd`'s computation with the hand-written backward."""
        y = self._q_target_manual(t)
        x = torch.cat([t["obs"], t["actions"]], dim=-1)
        loss: torch.Tensor | None = None
        q_first = y
        for i, kernel in enumerate(self._k_critics):
            q, cache = kernel.forward(x)
            diff = q - y
            term = (diff**2).mean()
            loss = term if loss is None else loss + term
            # d mean((q - y)^2) / dq = 2 (q - y) / B, exactly as autograd's pow/mean backward.
            kernel.backward(cache, diff * (2.0 / q.shape[0]))
            if i == 0:
                q_first = q
        assert loss is not None
        self._clip(self.critic.parameters())
        self._adam["critic"].step()
        stats = {"critic_loss": loss.item(), "q_mean": q_first.mean().item()}
        self.updates += 1
        if self._actor_due():
            obs = t["obs"]
            action, actor_cache = self._k_actor.forward(obs)
            q, critic_cache = self._k_critics[0].forward(torch.cat([obs, action], dim=-1))
            actor_loss = -q.mean()
            grad_x = self._k_critics[0].backward(
                critic_cache, torch.full_like(q, -1.0 / q.shape[0]), params=False, inputs=True
            )
            assert grad_x is not None
            self._k_actor.backward(actor_cache, grad_x[:, obs.shape[1] :])
            self._clip(self.actor.parameters())
            self._adam["actor"].step()
            stats["actor_loss"] = actor_loss.item()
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
        x = torch.cat(
            [next_obs, self._smoothed_next_action(self._k_actor_target.predict(next_obs))], dim=-1
        )
        q1, q2 = (k.predict(x) for k in self._k_critic_targets)
        return batch["rewards"] + self.gamma * (1.0 - batch["terminated"]) * torch.min(q1, q2)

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
