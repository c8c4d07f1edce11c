"""The vocabulary both hand-written learners share: one agent's (:mod:`omniexp.agents.manual`)
and a population's stacked one (:mod:`omniexp.population.stacked`, :mod:`~omniexp.population.
learner`).

Each piece calls the aten kernels autograd and ``torch.optim.Adam`` call, in their order, so the
numbers are theirs; shapes are free (one agent's (B, n) or (P,), a population's (K, B, n) or
(K, P)).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor, nn

aten = torch.ops.aten

# The activations' backward kernels, writing into a preallocated ``out`` (their ``grad_input``
# overloads; the raw C++ ops, without the Python dispatch wrapper).
_tanh_bw = aten.tanh_backward.grad_input._op
_threshold_bw = aten.threshold_backward.grad_input._op
_elu_bw = aten.elu_backward.grad_input._op
_silu_bw = aten.silu_backward.grad_input._op


def scalar(value: float) -> Tensor:
    """``value`` as a 0-dim float32 tensor. An elementwise op with a Python number first
    converts it to a float32 tensor (three more aten calls); with this tensor it does not,
    and computes the same numbers (the same float32 value, the same kernel)."""
    with torch.inference_mode(False):
        return torch.tensor(value, dtype=torch.float32)


def _identity(z: Tensor) -> Tensor:
    return z


@dataclass(frozen=True)
class Activation:
    """How a kernel runs one activation layer: ``forward(z) -> h``, in place (overwriting the
    pre-activation ``z``) where the backward needs only ``h``; ``backward(grad_h, z, h, out)
    -> grad_z``, written into ``out`` (may be ``grad_h`` itself); ``None`` for the identity,
    whose gradient passes through unchanged."""

    forward: Callable[[Tensor], Tensor]
    backward: Callable[[Tensor, Tensor, Tensor, Tensor], Tensor] | None

    def grad(self, grad_h: Tensor, z: Tensor, h: Tensor, out: Tensor) -> Tensor:
        """dL/dz from dL/dh (both the layer's output shape): ``out`` (in place when it is
        ``grad_h``), or ``grad_h`` itself for the identity."""
        return grad_h if self.backward is None else self.backward(grad_h, z, h, out)


#: The activations the hand-written learners support, by module type.
ACTIVATIONS: dict[type[nn.Module], Activation] = {
    nn.Tanh: Activation(torch.tanh_, lambda g, z, h, out: _tanh_bw(g, h, grad_input=out)),
    nn.ReLU: Activation(torch.relu_, lambda g, z, h, out: _threshold_bw(g, h, 0, grad_input=out)),
    nn.ELU: Activation(
        nn.functional.elu, lambda g, z, h, out: _elu_bw(g, 1.0, 1, 1, False, z, grad_input=out)
    ),
    nn.SiLU: Activation(nn.functional.silu, lambda g, z, h, out: _silu_bw(g, z, grad_input=out)),
    nn.Identity: Activation(_identity, None),
}


@dataclass
class AdamStorage:
    """Flat Adam state: moments ``exp_avg``, ``exp_avg_sq`` (P,) or (K, P) and per-parameter
    step counts ``steps`` (number of parameter tensors,) or (K, that)."""

    exp_avg: Tensor
    exp_avg_sq: Tensor
    steps: Tensor


class AdamArithmetic:
    """``torch.optim.Adam``'s single-tensor update (no weight decay, amsgrad or maximize),
    split where one agent and a population differ: :meth:`moments` advances the state and
    computes the denominator; the caller then applies ``data.addcdiv_(exp_avg, denom,
    value=-(lr / bias_correction1))`` with its learning rate(s). Keeps the scalars as 0-dim
    tensors (see :func:`scalar`)."""

    def __init__(self) -> None:
        self._one = scalar(1.0)
        self._consts: dict[float, Tensor] = {}
        self._bias_correction2_sqrt = scalar(1.0)  # refilled at every step

    def const(self, value: float) -> Tensor:
        """``value`` as a cached 0-dim tensor."""
        c = self._consts.get(value)
        if c is None:
            c = self._consts[value] = scalar(value)
        return c

    def moments(
        self,
        state: AdamStorage,
        grad: Tensor,
        step: int,
        betas: tuple[float, float],
        eps: float,
        denom: Tensor,
    ) -> float:
        """Step ``state`` (step count ``step`` after this one) with gradient ``grad`` (the
        moments' shape); write ``sqrt(exp_avg_sq) / sqrt(bias_correction2) + eps`` into
        ``denom``; return ``bias_correction1``."""
        beta1, beta2 = betas
        state.steps.add_(self._one)
        state.exp_avg.lerp_(grad, 1 - beta1)
        state.exp_avg_sq.mul_(self.const(beta2)).addcmul_(grad, grad, value=1 - beta2)
        bias_correction2 = 1 - beta2**step
        torch.sqrt(state.exp_avg_sq, out=denom)
        denom.div_(self._bias_correction2_sqrt.fill_(bias_correction2**0.5))
        denom.add_(self.const(eps))
        return 1 - beta1**step
