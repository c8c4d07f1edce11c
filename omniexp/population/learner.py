"""K DDPG agents updated in lockstep with stacked weights (one batched update for all).

Each member is an ordinary :class:`omniexp.agents.ddpg.DDPG` (manual backend) whose weights,
gradients and Adam moments are moved into row k of stacked (K, P) tensors; its modules,
``act``, ``state_dict`` and checkpoints keep working and see the population's updates.
:meth:`PopulationDDPG.update` computes, for every member, exactly the update
``DDPG.update`` computes (same kernels, same order; see :mod:`omniexp.population.stacked`).

Members may differ in their learning rates; everything else that enters the update (network
shapes, gamma, tau, target interval, Adam betas / eps) must agree.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from omniexp.agents.ddpg import DDPG, NETWORKS
from omniexp.agents.manual import AdamStorage, ManualStorage, adam_denominator
from omniexp.agents.replay import Batch
from omniexp.population.stacked import StackedMLP

STAT_KEYS = ("critic_loss", "q_mean", "actor_loss")


def _lr_runs(lrs: Sequence[float]) -> list[tuple[int, int, float]]:
    """Maximal runs ``(start, stop, lr)`` of equal consecutive learning rates."""
    runs: list[tuple[int, int, float]] = []
    for i, lr in enumerate(lrs):
        if runs and runs[-1][2] == lr:
            runs[-1] = (runs[-1][0], i + 1, lr)
        else:
            runs.append((i, i + 1, lr))
    return runs


def check_compatible(agents: Sequence[DDPG]) -> None:
    """Raise ValueError naming the first setting in which ``agents`` cannot share an update."""
    if not agents:
        raise ValueError("population: needs at least one agent")
    first = agents[0]
    for a in agents:
        if type(a) is not DDPG:
            raise ValueError(f"population: only DDPG agents, got {type(a).__name__}")
        if a.backend != "manual":
            raise ValueError("population: agent.backend must be manual")
        for key in ("gamma", "tau", "target_update_interval", "grad_clip", "updates"):
            if getattr(a, key) != getattr(first, key):
                raise ValueError(f"population: members differ in agent.{key}")
        for name in NETWORKS:
            if a.flat(name).data.shape != first.flat(name).data.shape:
                raise ValueError(f"population: members differ in the {name} network shape")
        for opt in ("actor_opt", "critic_opt"):
            g, g0 = getattr(a, opt).param_groups[0], getattr(first, opt).param_groups[0]
            if (g["betas"], g["eps"]) != (g0["betas"], g0["eps"]):
                raise ValueError(f"population: members differ in {opt} betas / eps")
            if a._adam[opt[:-4]].steps != first._adam[opt[:-4]].steps:
                raise ValueError(f"population: members differ in {opt} step count")
        for net, kernel, ref in (
            ("actor", a._k_actor, first._k_actor),
            ("critic", a._k_critics[0], first._k_critics[0]),
        ):
            if [layer.act for layer in kernel.layers] != [layer.act for layer in ref.layers]:
                raise ValueError(f"population: members differ in the {net} activations")


class PopulationDDPG:
    """``agents`` (K DDPG, manual backend) trained together; ``update`` takes K batches."""

    def __init__(self, agents: Sequence[DDPG]) -> None:
        check_compatible(agents)
        self.agents = list(agents)
        k = len(self.agents)
        first = self.agents[0]
        self.data = {n: torch.zeros(k, first.flat(n).data.numel()) for n in NETWORKS}
        self.grad = {n: torch.zeros_like(self.data[n]) for n in NETWORKS}
        self.adam = {
            n: AdamStorage(
                torch.zeros_like(self.data[n]),
                torch.zeros_like(self.data[n]),
                torch.zeros(k, len(first.flat(n).params)),
            )
            for n in ("actor", "critic")
        }
        self._denom = {n: torch.empty_like(s.exp_avg_sq) for n, s in self.adam.items()}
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
        self.actor = StackedMLP(self.data["actor"], self.grad["actor"], first._k_actor)
        self.actor_target = StackedMLP(
            self.data["actor_target"], self.grad["actor_target"], first._k_actor_target
        )
        self.critic = StackedMLP(self.data["critic"], self.grad["critic"], first._k_critics[0])
        self.critic_target = StackedMLP(
            self.data["critic_target"], self.grad["critic_target"], first._k_critic_targets[0]
        )
        self.act_dim = int(first._k_actor.layers[-1].weight.shape[0])
        self.gamma, self.tau = first.gamma, first.tau
        self.target_update_interval = first.target_update_interval
        self.updates = first.updates
        self.steps = first._adam["critic"].steps

    def __len__(self) -> int:
        return len(self.agents)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions (K, act_dim) float32 for observations (K, obs_dim)."""
        x = torch.as_tensor(obs, dtype=torch.float32)[:, None, :]
        return self.actor.predict(x)[:, 0, :].numpy()

    def _adam_step(self, name: str) -> None:
        """Adam (torch's single-tensor arithmetic) on every member's row; members with equal
        learning rates are stepped together."""
        s, data, grad = self.adam[name], self.data[name], self.grad[name]
        group = getattr(self.agents[0], f"{name}_opt").param_groups[0]
        beta1, beta2 = group["betas"]
        eps = group["eps"]
        s.steps.add_(1.0)
        s.exp_avg.lerp_(grad, 1 - beta1)
        s.exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
        steps = self.steps + 1
        bias_correction1 = 1 - beta1**steps
        bias_correction2 = 1 - beta2**steps
        denom = adam_denominator(s.exp_avg_sq, bias_correction2, eps, self._denom[name])
        lrs = [getattr(a, f"{name}_opt").param_groups[0]["lr"] for a in self.agents]
        for start, stop, lr in _lr_runs(lrs):
            data[start:stop].addcdiv_(
                s.exp_avg[start:stop], denom[start:stop], value=-(lr / bias_correction1)
            )
        for agent in self.agents:
            agent._adam[name].steps = steps

    @staticmethod
    def _stack(batches: Sequence[Batch]) -> dict[str, Tensor]:
        def cat(key: str) -> Tensor:
            return torch.from_numpy(np.stack([getattr(b, key) for b in batches]))

        return {
            "obs": cat("obs"),
            "actions": cat("actions"),
            "rewards": cat("rewards")[:, :, None],
            "next_obs": cat("next_obs"),
            "terminated": cat("terminated")[:, :, None],
        }

    def target(self, batches: Sequence[Batch]) -> Tensor:
        """Critic regression targets y (K, B, 1)."""
        return self._q_target(self._stack(batches))

    def _q_target(self, t: dict[str, Tensor]) -> Tensor:
        mu = self.actor_target.predict(t["next_obs"])
        next_q = self.critic_target.predict(torch.cat([t["next_obs"], mu], dim=-1))
        return t["rewards"] + self.gamma * (1.0 - t["terminated"]) * next_q

    def update(self, batches: Sequence[Batch]) -> list[dict[str, float]]:
        """One update of every member on its own batch; per-member statistics (not checked for
        finiteness: a member whose numbers blow up does not affect the others)."""
        if len(batches) != len(self.agents):
            raise ValueError(f"population: {len(batches)} batches for {len(self.agents)} agents")
        t = self._stack(batches)
        y = self._q_target(t)
        q, cache = self.critic.forward(torch.cat([t["obs"], t["actions"]], dim=-1))
        diff = q - y
        critic_loss = (diff**2).mean(dim=(1, 2))
        self.critic.backward(cache, diff * (2.0 / q.shape[1]))
        for agent in self.agents:
            agent._clip(agent.critic.parameters())
        self._adam_step("critic")
        stats = [critic_loss, q.mean(dim=(1, 2))]
        self.updates += 1
        obs = t["obs"]
        action, actor_cache = self.actor.forward(obs)
        q_pi, critic_cache = self.critic.forward(torch.cat([obs, action], dim=-1))
        stats.append(-q_pi.mean(dim=(1, 2)))
        grad_x = self.critic.backward(
            critic_cache, torch.full_like(q_pi, -1.0 / q_pi.shape[1]), params=False, inputs=True
        )
        assert grad_x is not None
        self.actor.backward(actor_cache, grad_x[:, :, obs.shape[2] :])
        for agent in self.agents:
            agent._clip(agent.actor.parameters())
        self._adam_step("actor")
        self.steps += 1
        if self.updates % self.target_update_interval == 0:
            self.data["critic_target"].lerp_(self.data["critic"], self.tau)
            self.data["actor_target"].lerp_(self.data["actor"], self.tau)
        for agent in self.agents:
            agent.updates = self.updates
        rows = torch.stack(stats, dim=1).tolist()
        return [dict(zip(STAT_KEYS, row, strict=True)) for row in rows]
