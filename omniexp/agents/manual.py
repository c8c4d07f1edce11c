"""Hand-written forward and backward passes for the DDPG/TD3 learner (``backend: manual``).

One eager autograd op costs several microseconds here, and a DDPG update on the paper's small
networks is mostly op overhead, not arithmetic. This module computes the same update without
autograd: it calls the same aten kernels autograd runs for ``nn.Linear`` + activation layers
(``addmm`` forward; ``mm(grad.t(), x)``, ``sum(grad, 0)``, ``mm(grad, W)`` and the activation's
``*_backward`` kernel backward) in the same order, so the numbers are bit-for-bit those of the
autograd path (``tests/test_speed_equivalence.py`` checks it).

Each network's parameters live in one contiguous float32 vector (:class:`FlatParams`); the
module's ``nn.Parameter`` objects become views into it, so the modules, their ``state_dict``
and anything that calls them keep working. Adam (:class:`FlatAdam`) and the soft target update
then run as a handful of elementwise ops over the whole vector.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn

aten = torch.ops.aten


class FlatParams:
    """All parameters of ``module`` in one vector ``data`` (P,), gradients in ``grad`` (P,).

    The module's parameters are re-pointed at views of ``data`` (their current values are
    copied in); their ``.grad`` at views of ``grad``. ``data`` and ``grad`` may be given, e.g.
    one agent's row of a population's stacked (K, P) storage; by default they are new.
    """

    def __init__(
        self, module: nn.Module, data: Tensor | None = None, grad: Tensor | None = None
    ) -> None:
        params = list(module.parameters())
        total = sum(p.numel() for p in params)
        self.data = torch.zeros(total) if data is None else data
        self.grad = torch.zeros(total) if grad is None else grad
        if self.data.shape != (total,) or self.grad.shape != (total,):
            raise ValueError(f"manual backend: flat storage must have shape ({total},)")
        offset = 0
        for p in params:
            n = p.numel()
            value = self.data[offset : offset + n].view_as(p)
            value.copy_(p.detach())
            p.data = value
            p.grad = self.grad[offset : offset + n].view_as(p)
            offset += n
        self.params = params


Activation = tuple[Callable[[Tensor], Tensor], Callable[[Tensor, Any, Tensor], Tensor]]


def _identity_backward(grad: Tensor, z: Tensor, h: Tensor) -> Tensor:
    return grad


#: forward f(z) -> h and backward (grad_h, z, h) -> grad_z, as autograd computes them.
ACTIVATIONS: dict[type[nn.Module], Activation] = {
    nn.Tanh: (torch.tanh, lambda g, z, h: aten.tanh_backward.default(g, h)),
    nn.ReLU: (torch.relu, lambda g, z, h: aten.threshold_backward.default(g, h, 0)),
    nn.ELU: (
        nn.functional.elu,
        lambda g, z, h: aten.elu_backward.default(g, 1.0, 1, 1, False, z),
    ),
    nn.SiLU: (nn.functional.silu, lambda g, z, h: aten.silu_backward.default(g, z)),
    nn.Identity: (lambda z: z, _identity_backward),
}


#: In-place forms of activations whose backward needs only the output h (not z): the
#: pre-activation buffer is overwritten, one allocation fewer per layer, same numbers.
IN_PLACE: dict[Callable[[Tensor], Tensor], Callable[[Tensor], Tensor]] = {
    torch.tanh: torch.tanh_,
    torch.relu: torch.relu_,
}


def activate(act: Activation, z: Tensor) -> tuple[Tensor | None, Tensor]:
    """(z or None if no longer needed, h = f(z)); ``z`` may be overwritten."""
    in_place = IN_PLACE.get(act[0])
    if in_place is not None:
        return None, in_place(z)
    return z, act[0](z)


@dataclass
class _Layer:
    weight: Tensor  # (out, in), a view into FlatParams.data
    bias: Tensor  # (out,)
    grad_weight: Tensor
    grad_bias: Tensor
    act: Activation

    def __post_init__(self) -> None:
        self.weight_t = self.weight.t()  # (in, out), the same storage


class MLPKernel:
    """Forward / backward of an ``nn.Sequential`` of ``Linear``, activation pairs.

    The kernel reads the layers' current weights (views, no copies) and writes weight
    gradients into the layers' ``.grad`` views. Shapes: input (B, in), output (B, out).
    """

    def __init__(self, net: nn.Sequential) -> None:
        mods = list(net)
        if len(mods) % 2 or not all(isinstance(m, nn.Linear) for m in mods[::2]):
            raise ValueError("manual backend: expected Linear, activation pairs")
        self.layers: list[_Layer] = []
        for lin, act in zip(mods[::2], mods[1::2], strict=True):
            if type(act) not in ACTIVATIONS:
                raise ValueError(f"manual backend: unsupported activation {type(act).__name__}")
            assert isinstance(lin, nn.Linear) and lin.bias is not None
            assert lin.weight.grad is not None and lin.bias.grad is not None
            self.layers.append(
                _Layer(
                    lin.weight.detach(),
                    lin.bias.detach(),
                    lin.weight.grad,
                    lin.bias.grad,
                    ACTIVATIONS[type(act)],
                )
            )

    def forward(self, x: Tensor) -> tuple[Tensor, list[Tensor | None]]:
        """Output (B, out) and the cache [x, z1, h1, z2, h2, ...] for :meth:`backward`
        (z is None where the activation's backward does not need it)."""
        cache: list[Tensor | None] = [x]
        for layer in self.layers:
            z, x = activate(layer.act, torch.addmm(layer.bias, x, layer.weight_t))
            cache += [z, x]
        return x, cache

    def predict(self, x: Tensor) -> Tensor:
        """Output only (no cache)."""
        for layer in self.layers:
            x = activate(layer.act, torch.addmm(layer.bias, x, layer.weight_t))[1]
        return x

    def backward(
        self,
        cache: list[Tensor | None],
        grad: Tensor,
        *,
        params: bool = True,
        inputs: bool = False,
    ) -> Tensor | None:
        """Back-propagate ``grad`` (B, out). With ``params``, writes dL/dW and dL/db into the
        ``.grad`` views (overwriting them); with ``inputs``, returns dL/dx (B, in)."""
        for i in range(len(self.layers) - 1, -1, -1):
            layer = self.layers[i]
            h, x_in = cache[2 * i + 2], cache[2 * i]
            assert h is not None and x_in is not None
            grad = layer.act[1](grad, cache[2 * i + 1], h)
            if params:
                torch.mm(grad.t(), x_in, out=layer.grad_weight)
                torch.sum(grad, 0, out=layer.grad_bias)
            if i > 0 or inputs:
                grad = torch.mm(grad, layer.weight)
        return grad if inputs else None


def adam_denominator(
    exp_avg_sq: Tensor, bias_correction2: float, eps: float, out: Tensor
) -> Tensor:
    """``(exp_avg_sq.sqrt() / bias_correction2**0.5).add_(eps)`` as torch's Adam computes it,
    into the reused buffer ``out`` (same kernels, no new allocations)."""
    torch.sqrt(exp_avg_sq, out=out)
    return out.div_(bias_correction2**0.5).add_(eps)


@dataclass
class AdamStorage:
    """Flat Adam state: moments ``exp_avg``, ``exp_avg_sq`` (P,) and per-parameter step
    counts ``steps`` (number of parameter tensors,)."""

    exp_avg: Tensor
    exp_avg_sq: Tensor
    steps: Tensor


class FlatAdam:
    """``torch.optim.Adam``'s single-tensor update over a :class:`FlatParams` vector.

    Reads lr, betas and eps from ``optimizer.param_groups[0]`` at every step and keeps its
    moments as views in ``optimizer.state`` (torch's layout; each parameter's ``step`` is one
    element of ``storage.steps``), so ``optimizer.state_dict()`` is a normal Adam checkpoint.
    The optimizer's current state is copied into ``storage`` (new zeros by default). Weight
    decay, amsgrad and maximize are not supported.
    """

    def __init__(
        self, flat: FlatParams, optimizer: torch.optim.Adam, storage: AdamStorage | None = None
    ) -> None:
        group = optimizer.param_groups[0]
        if len(optimizer.param_groups) != 1 or group["weight_decay"] or group["amsgrad"]:
            raise ValueError("manual backend: Adam with one group, no weight decay, no amsgrad")
        if group["maximize"]:
            raise ValueError("manual backend: Adam with maximize=False only")
        self.flat, self.optimizer = flat, optimizer
        self.storage = storage or AdamStorage(
            torch.zeros_like(flat.data),
            torch.zeros_like(flat.data),
            torch.zeros(len(flat.params)),
        )
        self.exp_avg, self.exp_avg_sq = self.storage.exp_avg, self.storage.exp_avg_sq
        self._denom = torch.empty_like(self.exp_avg_sq)
        self.steps = 0
        self.sync_in()

    def step(self) -> None:
        group = self.optimizer.param_groups[0]
        lr, (beta1, beta2), eps = group["lr"], group["betas"], group["eps"]
        self.steps += 1
        self.storage.steps.add_(1.0)
        grad = self.flat.grad
        self.exp_avg.lerp_(grad, 1 - beta1)
        self.exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
        bias_correction1 = 1 - beta1**self.steps
        bias_correction2 = 1 - beta2**self.steps
        step_size = lr / bias_correction1
        denom = adam_denominator(self.exp_avg_sq, bias_correction2, eps, self._denom)
        self.flat.data.addcdiv_(self.exp_avg, denom, value=-step_size)

    def sync_in(self) -> None:
        """Copy the optimizer's state (empty, or loaded by ``optimizer.load_state_dict``)
        into the flat storage, then point the optimizer's state at views of it."""
        offset = 0
        steps = 0
        for p in self.flat.params:
            n = p.numel()
            state = self.optimizer.state.get(p, {})
            for key, flat in (("exp_avg", self.exp_avg), ("exp_avg_sq", self.exp_avg_sq)):
                if state:
                    flat[offset : offset + n].copy_(state[key].reshape(-1))
                else:
                    flat[offset : offset + n].zero_()
            steps = int(state["step"]) if state else 0
            offset += n
        self.steps = steps
        self.storage.steps.fill_(float(steps))
        offset = 0
        for i, p in enumerate(self.flat.params):
            n = p.numel()
            self.optimizer.state[p] = {
                "step": self.storage.steps[i],
                "exp_avg": self.exp_avg[offset : offset + n].view_as(p),
                "exp_avg_sq": self.exp_avg_sq[offset : offset + n].view_as(p),
            }
            offset += n


@dataclass
class ManualStorage:
    """Where one agent keeps its flat vectors: per network name (actor, actor_target, critic,
    critic_target) ``(data, grad)``, per optimiser (actor, critic) an :class:`AdamStorage`."""

    params: dict[str, tuple[Tensor, Tensor]]
    adam: dict[str, AdamStorage]
