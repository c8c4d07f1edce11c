"""SAC (Haarnoja et al. 2018) with automatic entropy tuning (Haarnoja et al. 2018b, "Soft
Actor-Critic Algorithms and Applications"), as Stable-Baselines3 and CleanRL state it.

A squashed Gaussian actor (:class:`~omniexp.agents.networks.GaussianActor`), TD3's twin
critics with their target copies, and a temperature alpha. Per update (one actor update per
critic update, SB3's default):

* critic target ``y = r + gamma (1 - terminated) (min_i Q'_i(s', a') - alpha log pi(a'|s'))``
  with ``a' ~ pi(s')`` from the online actor; only a real termination stops the bootstrap.
  With n-step returns ``r`` is the stored k-step return of the env's rewards and ``gamma``
  the batch's ``gamma^k`` (the entropy bonus of the k - 1 steps in between is left out);
* actor loss ``mean(alpha log pi(a|s) - min_i Q_i(s, a))``, ``a ~ pi(s)`` reparameterised;
* with ``auto_entropy`` the loss ``-mean(log alpha (log pi(a|s) + target_entropy))``, the
  target entropy ``-act_dim`` by default, Adam at ``actor_lr`` (SB3: the same learning rate);
* the target critics follow the online ones softly (``tau``) every ``target_update_interval``
  updates.

``actor_target`` is a Polyak average of the actor at the same ``tau`` that nothing in the
update reads: it exists so that ``trainer.candidate_actors=[target]`` can evaluate and ship
an averaged policy, as it does for TD3. The trainer explores by sampling the policy
(:meth:`SAC.sample_batch`, torch's RNG), not with ``agent.noise`` (``config.validate``
asks for a zero noise scale). Plain torch autograd only (``agent.backend=autograd``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from omniexp.agents.ddpg import TD3, min_q, soft_update
from omniexp.agents.networks import GaussianActor


class SAC(TD3):
    """Soft actor-critic; takes TD3's arguments except the smoothing noise, policy delay and
    critic count (none, 1 and 2), plus:

    Args:
        ent_coef: the temperature alpha (> 0): its start value with ``auto_entropy``, else
            fixed (SB3's ``ent_coef="auto"`` starts at 1.0).
        auto_entropy: tune alpha toward ``target_entropy``.
        target_entropy: the entropy [nats] the tuning aims at; None: ``-act_dim``.
    """

    stochastic = True

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        actor_hidden: Sequence[int] = (256, 256),
        critic_hidden: Sequence[int] = (256, 256),
        activation: str = "relu",
        actor_lr: float = 3e-4,
        critic_lr: float = 3e-4,
        gamma: float = 0.99,
        tau: float = 0.005,
        target_update_interval: int = 1,
        grad_clip: float | None = None,
        backend: str = "autograd",
        *,
        ent_coef: float = 1.0,
        auto_entropy: bool = True,
        target_entropy: float | None = None,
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
        if backend != "autograd":
            raise ValueError(
                f"agent.backend: SAC runs on plain torch; must be autograd, got {backend!r}"
            )
        if caps_temporal or caps_spatial:
            raise ValueError(
                "agent.caps_temporal, agent.caps_spatial: SAC has no CAPS terms; must be 0"
            )
        if preactivation_penalty:
            raise ValueError(
                "agent.preactivation_penalty: SAC's log density already penalises a saturated "
                f"tanh; must be 0, got {preactivation_penalty}"
            )
        if search_samples:
            raise ValueError(
                "agent.search_samples: SAC's actor is trained on its own samples, not a "
                f"deterministic target; must be 0, got {search_samples}"
            )
        if not (isinstance(ent_coef, int | float) and ent_coef > 0):
            raise ValueError(f"agent.ent_coef: must be > 0, got {ent_coef}")
        if target_entropy is not None and not math.isfinite(target_entropy):
            raise ValueError(
                f"agent.target_entropy: must be null or a finite number, got {target_entropy}"
            )
        super().__init__(
            obs_dim,
            act_dim,
            actor_hidden,
            critic_hidden,
            activation,
            actor_lr,
            critic_lr,
            gamma,
            tau,
            target_update_interval,
            grad_clip,
            backend,
            policy_noise=0.0,
            noise_clip=0.0,
            policy_delay=1,
            n_critics=2,
            caps_sigma=caps_sigma,
            critic_layer_norm=critic_layer_norm,
        )
        self.auto_entropy = bool(auto_entropy)
        self.target_entropy = -float(act_dim) if target_entropy is None else float(target_entropy)
        self.log_alpha = torch.tensor(math.log(ent_coef), requires_grad=self.auto_entropy)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=actor_lr)

    def _build_actor(
        self, obs_dim: int, act_dim: int, hidden: Sequence[int], activation: str
    ) -> GaussianActor:
        return GaussianActor(obs_dim, act_dim, hidden, activation)

    @property
    def policy(self) -> GaussianActor:
        """The online actor as the squashed Gaussian it is."""
        assert isinstance(self.actor, GaussianActor)
        return self.actor

    @property
    def alpha(self) -> torch.Tensor:
        """The temperature exp(log alpha), 0-dim, no gradient."""
        return self.log_alpha.detach().exp()

    def sample_batch(self, obs: np.ndarray) -> np.ndarray:
        """Exploring actions (N, act_dim) float32 in [-1, 1] drawn from the policy at
        observations (N, obs_dim), with torch's RNG."""
        x = torch.as_tensor(np.ascontiguousarray(obs), dtype=torch.float32)
        with torch.no_grad():
            return self.policy.sample(x)[0].numpy()

    def _q_target(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        next_obs = batch["next_obs"]
        action, log_prob = self.policy.sample(next_obs)
        next_q = min_q([c(next_obs, action) for c in self._critic_targets])
        return self._bootstrap(batch, next_q - self.alpha * log_prob)

    def _update_autograd(self, t: dict[str, torch.Tensor]) -> dict[str, float]:
        with torch.no_grad():
            y = self._q_target(t)
        obs = t["obs"]
        qs = [c(obs, t["actions"]) for c in self._critics]
        critic_loss = ((qs[0] - y) ** 2).mean() + ((qs[1] - y) ** 2).mean()
        self._step(self.critic_opt, critic_loss, "critic")
        stats = {"critic_loss": critic_loss.item(), "q_mean": qs[0].mean().item()}
        self.updates += 1
        alpha = self.alpha
        # Gradients flow into the actor only: the critics' parameters are not updated here.
        self.critic.requires_grad_(False)
        action, log_prob = self.policy.sample(obs)
        actor_loss = (alpha * log_prob - min_q([c(obs, action) for c in self._critics])).mean()
        self.critic.requires_grad_(True)
        self._step(self.actor_opt, actor_loss, "actor")
        stats.update(actor_loss=actor_loss.item(), entropy=-log_prob.mean().item())
        if self.auto_entropy:
            alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
            self.alpha_opt.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_opt.step()
        stats["alpha"] = float(alpha)
        if self.updates % self.target_update_interval == 0:
            soft_update(self.critic_target, self.critic, self.tau)
            soft_update(self.actor_target, self.actor, self.tau)
        return stats

    def state_dict(self) -> dict[str, Any]:
        return {
            **super().state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "alpha_opt": self.alpha_opt.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
