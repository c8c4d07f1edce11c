"""K MLPs of one shape with their weights stacked on a leading agent axis.

Member k's weights are row k of a (K, P) tensor laid out like one agent's flat parameter
vector (:class:`omniexp.agents.manual.FlatParams`), so the member's own ``nn.Module`` keeps
aliasing them. Forward and backward are batched matmuls over the agent axis (``baddbmm``,
``bmm``): input (K, B, in) -> output (K, B, out).

A batched matmul gives bit-for-bit the per-member result for most shapes, not for all (on
this machine's MKL: not for a 1-wide output, nor for narrow layers at B = 1). Each layer's
forward, weight-gradient and input-gradient product is therefore probed once per batch size
against the single-agent computation on random data; where the bits differ, that product
runs as a loop over members, as a single run computes it. So a population member computes
exactly what a single run computes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from omniexp.agents.manual import Activation, MLPKernel, activate


@dataclass
class _StackedLayer:
    weight: Tensor  # (K, out, in), views into the stacked parameters
    bias: Tensor  # (K, out)
    grad_weight: Tensor
    grad_bias: Tensor
    act: Activation


def _forward_one(x: Tensor, w: Tensor, b: Tensor) -> Tensor:
    return torch.addmm(b, x, w.t())


def _forward_batched(x: Tensor, w: Tensor, b: Tensor) -> Tensor:
    return torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2))


def _grad_weight_one(g: Tensor, x: Tensor) -> Tensor:
    return torch.mm(g.t(), x)


def _grad_weight_batched(g: Tensor, x: Tensor) -> Tensor:
    return torch.bmm(g.transpose(1, 2), x)


def _grad_input_one(g: Tensor, w: Tensor) -> Tensor:
    return torch.mm(g, w)


def _grad_input_batched(g: Tensor, w: Tensor) -> Tensor:
    return torch.bmm(g, w)


_OPS: dict[str, tuple[Callable[..., Tensor], Callable[..., Tensor]]] = {
    "forward": (_forward_one, _forward_batched),
    "grad_weight": (_grad_weight_one, _grad_weight_batched),
    "grad_input": (_grad_input_one, _grad_input_batched),
}


class StackedMLP:
    """Forward / backward of K same-shaped MLPs stored in ``data`` / ``grad`` (K, P).

    ``template`` is member 0's :class:`MLPKernel` (layer shapes and activations).
    """

    def __init__(self, data: Tensor, grad: Tensor, template: MLPKernel) -> None:
        self.k = data.shape[0]
        self.layers: list[_StackedLayer] = []
        offset = 0
        for layer in template.layers:
            out, inp = layer.weight.shape
            n = out * inp
            self.layers.append(
                _StackedLayer(
                    data[:, offset : offset + n].view(self.k, out, inp),
                    data[:, offset + n : offset + n + out],
                    grad[:, offset : offset + n].view(self.k, out, inp),
                    grad[:, offset + n : offset + n + out],
                    layer.act,
                )
            )
            offset += n + out
        if offset != data.shape[1]:
            raise ValueError(f"population: stacked parameters of width {data.shape[1]} != {offset}")
        self._exact: dict[tuple[str, int, int], bool] = {}

    # -- exactness probe --------------------------------------------------------------------

    def _batched_is_exact(self, op: str, i: int, batch: int) -> bool:
        """Whether the batched product ``op`` of layer ``i`` at batch size ``batch`` equals
        the per-member product bit for bit (probed once on random data, private RNG)."""
        key = (op, i, batch)
        if key not in self._exact:
            out, inp = self.layers[i].weight.shape[1:]
            gen = torch.Generator().manual_seed(0)

            def rand(*shape: int) -> Tensor:
                return torch.randn(*shape, generator=gen)

            args = {
                "forward": (rand(self.k, batch, inp), rand(self.k, out, inp), rand(self.k, out)),
                "grad_weight": (rand(self.k, batch, out), rand(self.k, batch, inp)),
                "grad_input": (rand(self.k, batch, out), rand(self.k, out, inp)),
            }[op]
            one, batched = _OPS[op]
            looped = torch.stack([one(*(a[m] for a in args)) for m in range(self.k)])
            self._exact[key] = torch.equal(batched(*args), looped)
        return self._exact[key]

    def _apply(self, op: str, i: int, *args: Tensor) -> Tensor:
        one, batched = _OPS[op]
        if self._batched_is_exact(op, i, args[0].shape[1]):
            return batched(*args)
        return torch.stack(
            [one(*parts) for parts in zip(*(a.unbind(0) for a in args), strict=True)]
        )

    # -- passes ------------------------------------------------------------------------------

    def forward(self, x: Tensor) -> tuple[Tensor, list[Tensor | None]]:
        """Output (K, B, out) and the cache for :meth:`backward`."""
        cache: list[Tensor | None] = [x]
        for i, layer in enumerate(self.layers):
            z, x = activate(layer.act, self._apply("forward", i, x, layer.weight, layer.bias))
            cache += [z, x]
        return x, cache

    def predict(self, x: Tensor) -> Tensor:
        """Output only, (K, B, out)."""
        for i, layer in enumerate(self.layers):
            x = activate(layer.act, self._apply("forward", i, x, layer.weight, layer.bias))[1]
        return x

    def backward(
        self,
        cache: list[Tensor | None],
        grad: Tensor,
        *,
        params: bool = True,
        inputs: bool = False,
    ) -> Tensor | None:
        """As :meth:`MLPKernel.backward`, per member: writes dL/dW, dL/db of every member into
        the stacked gradients; with ``inputs`` returns dL/dx (K, B, in)."""
        for i in range(len(self.layers) - 1, -1, -1):
            layer = self.layers[i]
            h, x_in = cache[2 * i + 2], cache[2 * i]
            assert h is not None and x_in is not None
            grad = layer.act[1](grad, cache[2 * i + 1], h)
            if params:
                layer.grad_weight.copy_(self._apply("grad_weight", i, grad, x_in))
                torch.sum(grad, 1, out=layer.grad_bias)
            if i > 0 or inputs:
                grad = self._apply("grad_input", i, grad, layer.weight)
        return grad if inputs else None
