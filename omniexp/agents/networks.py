"""Multilayer perceptrons for actor and critic (paper Tables 1 and 2)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import nn

ACTIVATIONS: dict[str, type[nn.Module]] = {
    "tanh": nn.Tanh,
    "relu": nn.ReLU,
    "elu": nn.ELU,
    "silu": nn.SiLU,
    "identity": nn.Identity,
}


def _activation(name: str, key: str) -> nn.Module:
    if name not in ACTIVATIONS:
        raise ValueError(f"{key}: unknown activation {name!r}; allowed: {', '.join(ACTIVATIONS)}")
    return ACTIVATIONS[name]()


def mlp(
    in_dim: int,
    hidden: Sequence[int],
    out_dim: int,
    activation: str = "tanh",
    output_activation: str = "identity",
    key: str = "network",
    layer_norm: bool = False,
) -> nn.Sequential:
    """Dense layers ``in_dim -> hidden... -> out_dim`` with ``activation`` between them;
    ``layer_norm``: a ``LayerNorm`` (learned scale and shift) between each hidden layer and its
    activation (Ba et al. 2016; in the critic, Ball et al. 2023, RLPD)."""
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden:
        if int(width) < 1:
            raise ValueError(f"{key}.hidden: layer sizes must be >= 1, got {list(hidden)}")
        layers.append(nn.Linear(last, int(width)))
        if layer_norm:
            layers.append(nn.LayerNorm(int(width)))
        layers.append(_activation(activation, f"{key}.activation"))
        last = int(width)
    layers += [nn.Linear(last, out_dim), _activation(output_activation, f"{key}.output_activation")]
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Deterministic policy: state (B, obs_dim) -> action (B, act_dim) in [-1, 1].

    Paper Table 1: 3 -> 32 -> 256 -> 32 -> 3, tanh everywhere, output 5 pi tanh. The env's
    normalised action space carries the 5 pi factor, so the output here is ``tanh``.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (32, 256, 32),
        activation: str = "tanh",
    ) -> None:
        super().__init__()
        self.net = mlp(obs_dim, hidden, act_dim, activation, "tanh", key="network.actor")

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)

    def preactivation(self, obs: torch.Tensor) -> torch.Tensor:
        """u (B, act_dim), the output before its tanh: ``forward`` is tanh(u)."""
        return self.net[:-1](obs)


class Critic(nn.Module):
    """Action value: (state (B, obs_dim), action (B, act_dim)) -> Q (B, 1).

    Paper Table 2: (3 + 3) -> 32 -> 256 -> 32 -> 1, tanh, linear output. ``layer_norm``:
    a LayerNorm before each hidden activation (not in the paper).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (32, 256, 32),
        activation: str = "tanh",
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        self.net = mlp(
            obs_dim + act_dim,
            hidden,
            1,
            activation,
            "identity",
            key="network.critic",
            layer_norm=layer_norm,
        )

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=-1))


def actor_policy(actor: torch.nn.Module) -> Callable[[np.ndarray], np.ndarray]:
    """The greedy policy of an actor network: obs (obs_dim,) -> action (act_dim,) in [-1, 1].

    An :class:`Actor` without hooks runs its layers' own ``forward`` methods in order, the
    calls its ``__call__`` would make, without the module dispatch around each (the same
    kernels on the same weights, read at every call: the same numbers, a few times faster
    per step of a greedy episode); any other module is called as it is.
    """
    steps = _plain_layers(actor)

    def policy(obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            x = torch.as_tensor(obs, dtype=torch.float32)[None]
            if steps is None:
                return actor(x)[0].numpy()
            for forward in steps:
                x = forward(x)
            return x[0].numpy()

    return policy


def _plain_layers(actor: torch.nn.Module) -> list[Callable[[torch.Tensor], torch.Tensor]] | None:
    """The bound ``forward`` of each layer of an :class:`Actor` whose modules carry no hooks,
    else None."""
    if type(actor) is not Actor or type(actor.net) is not nn.Sequential:
        return None
    modules = [actor, actor.net, *actor.net]
    hooks = ("_forward_hooks", "_forward_pre_hooks", "_backward_hooks")
    if any(getattr(m, h) for m in modules for h in hooks):
        return None
    if nn.modules.module._global_forward_hooks or nn.modules.module._global_forward_pre_hooks:
        return None
    return [m.forward for m in actor.net]


LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # the clamp of SB3's and CleanRL's SAC


class GaussianActor(nn.Module):
    """Squashed Gaussian policy (SAC): state (B, obs_dim) -> the mean and log std (B, act_dim)
    of u, action a = tanh(u) in [-1, 1]. ``forward`` is the greedy action tanh(mean), so the
    evaluation code drives it as it drives :class:`Actor`."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (256, 256),
        activation: str = "relu",
    ) -> None:
        super().__init__()
        self.act_dim = int(act_dim)
        self.net = mlp(obs_dim, hidden, 2 * act_dim, activation, "identity", key="network.actor")

    def distribution(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and std of u, each (B, act_dim); log std clamped to [-20, 2]."""
        mean, log_std = self.net(obs).split(self.act_dim, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.distribution(obs)[0])

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action (B, act_dim) drawn with torch's RNG and its log density
        (B, 1) under the squashed Gaussian: log N(u; mean, std) - sum log(1 - tanh(u)^2),
        the Jacobian term in the overflow-free form 2 (log 2 - u - softplus(-2 u))."""
        mean, std = self.distribution(obs)
        u = mean + std * torch.randn_like(mean)
        log_prob = torch.distributions.Normal(mean, std).log_prob(u)
        log_prob = log_prob - 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))
        return torch.tanh(u), log_prob.sum(-1, keepdim=True)
