"""K MLPs of one shape with their weights stacked on a leading agent axis.

Member k's weights are row k of a (K, P) tensor laid out like one agent's flat parameter
vector (:class:`omniexp.agents.manual.FlatParams`), so the member's own ``nn.Module`` keeps
aliasing them. Forward and backward are batched matmuls over the agent axis (``baddbmm``,
``bmm``): input (K, B, in) -> output (K, B, out). As in :class:`~omniexp.agents.manual.MLPKernel`,
every pass writes into buffers preallocated per batch size (:class:`StackedWorkspace`).

A batched matmul into a contiguous output runs MKL's batched gemm, which gives bit-for-bit the
per-member result for most shapes, not for all (on this machine: not for a 1-wide output,
nor for narrow layers at B = 1). Into an output whose agent slices are not adjacent
(:func:`agent_buffer`, padded) torch runs the product per agent with the single-agent
``addmm`` (for products of >= 400 multiply-adds; smaller ones use a naive kernel). Each
layer's forward, weight-gradient, bias-gradient and input-gradient is therefore probed once
per batch size, on random data in the real layouts, against the single-agent computation:
batched if its bits agree, else split (padded output), else a loop over members. So a
population member computes exactly what a single run computes.

Elementwise ops (activations and their backward) run on (K, B, n) buffers; torch's CPU loops
compute an element in a vectorised body or a scalar tail depending on its position in the
inner loop. A buffer is contiguous only when each agent's slice has a multiple of
:data:`CHUNK` elements (so every element sits where it sits in a single run); otherwise it is
padded, and the loops run per agent, as in a single run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from omniexp.agents.kernels import Activation
from omniexp.agents.manual import MLPKernel

#: Agent slices of a multiple of this many float32 elements may be adjacent (a contiguous
#: buffer): a multiple of every CPU vector loop's step (2 x 16 lanes with AVX-512).
CHUNK = 64
#: Padding unit of a padded buffer (16 float32 = 64 bytes: every agent's slice starts at the
#: alignment of a fresh allocation, as a single run's buffers do).
_ALIGN = 16

# How a product runs.
BATCHED, SPLIT, LOOP = "batched", "split", "loop"
#: Random draws per probe: a product that differs from the single-agent one in a few
#: elements only is caught with high probability.
TRIALS = 4
#: torch's batched matmuls use a naive kernel below this many multiply-adds per matrix.
NAIVE_MACS = 400


def padded(k: int, *shape: int) -> Tensor:
    """A (k, *shape) float32 tensor whose agent slices are contiguous, 64-byte aligned and not
    adjacent (at least 64 bytes apart), so torch never merges them into one loop."""
    n = math.prod(shape)
    stride = -(-n // _ALIGN) * _ALIGN + _ALIGN
    with torch.inference_mode(False):
        return torch.empty(k, stride)[:, :n].view(k, *shape)


def agent_buffer(k: int, *shape: int) -> Tensor:
    """(k, *shape) float32: contiguous if one agent's slice has a multiple of :data:`CHUNK`
    elements, else :func:`padded`."""
    if math.prod(shape) % CHUNK == 0:
        with torch.inference_mode(False):
            return torch.empty(k, *shape)
    return padded(k, *shape)


def _random_as(t: Tensor, gen: torch.Generator) -> Tensor:
    """Random values in a new tensor of ``t``'s shape, strides and storage offset."""
    span = t.storage_offset() + sum((n - 1) * s for n, s in zip(t.shape, t.stride(), strict=True))
    base = torch.randn(span + 1, generator=gen)
    return base.as_strided(t.shape, t.stride(), t.storage_offset())


def _layout_like(t: Tensor, contiguous: bool) -> Tensor:
    """An uninitialised tensor of ``t``'s shape, contiguous or padded."""
    return torch.empty(t.shape) if contiguous else padded(*t.shape)


@dataclass
class _StackedLayer:
    weight: Tensor  # (K, out, in), views into the stacked parameters
    bias: Tensor  # (K, out)
    grad_weight: Tensor
    grad_bias: Tensor
    act: Activation

    def __post_init__(self) -> None:
        self.weight_t = self.weight.transpose(1, 2)  # (K, in, out), the same storage
        self.bias_u = self.bias.unsqueeze(1)  # (K, 1, out)
        # per member, for products that run as a loop
        self.weights = self.weight.unbind(0)
        self.weights_t = self.weight_t.unbind(0)
        self.biases = self.bias.unbind(0)
        self.grad_weights = self.grad_weight.unbind(0)
        self.grad_biases = self.grad_bias.unbind(0)


@dataclass
class _Plan:
    """How each layer's products run at one batch size (BATCHED, SPLIT or LOOP)."""

    forward: list[str]
    grad_weight: list[str]
    grad_bias: list[str]
    grad_input: list[str]


class StackedWorkspace:
    """Preallocated buffers of a :class:`StackedMLP` at one batch size B, as
    :class:`~omniexp.agents.manual.Workspace` per member: per layer the pre-activation ``z``
    (K, B, out) (also the output where the activation runs in place), ``d`` (K, B, out) (the
    gradient w.r.t. the output, then in place the pre-activation) and its transpose ``dt``,
    a contiguous weight-gradient buffer ``gw`` for batched weight gradients, and ``gin``
    (K, B, in), the first layer's input gradient. ``inp`` is a buffer in the layout the first
    layer was probed with (:func:`agent_buffer`): inputs should have it.
    """

    def __init__(self, net: StackedMLP, batch: int) -> None:
        k, layers = net.k, net.layers
        shapes = [tuple(layer.weight.shape[1:]) for layer in layers]  # (out, in)
        self.plan = plan = net.probe(batch)
        with torch.inference_mode(False):
            self.inp = agent_buffer(k, batch, shapes[0][1])
            self.z = [
                torch.empty(k, batch, o) if plan.forward[i] == BATCHED else padded(k, batch, o)
                for i, (o, _) in enumerate(shapes)
            ]
            self.d = [
                torch.empty(k, batch, shapes[i][0])
                if plan.grad_input[i + 1] == BATCHED
                else padded(k, batch, shapes[i][0])
                for i in range(len(layers) - 1)
            ]
            self.d.append(agent_buffer(k, batch, shapes[-1][0]))
            self.dt = [d.transpose(1, 2) for d in self.d]
            self.gin = (
                torch.empty(k, batch, shapes[0][1])
                if plan.grad_input[0] == BATCHED
                else padded(k, batch, shapes[0][1])
            )
            self.gw = [torch.empty(k, o, i) for o, i in shapes]
        self.zs = [z.unbind(0) for z in self.z]  # per member, for loops
        self.ds = [d.unbind(0) for d in self.d]
        self.gins = self.gin.unbind(0)
        self.x: list[Tensor] = list(self.z)  # the layers' inputs, set by forward
        self.h: list[Tensor] = list(self.z)  # their outputs


class StackedMLP:
    """Forward / backward of K same-shaped MLPs stored in ``data`` / ``grad`` (K, P).

    ``template`` is member 0's :class:`MLPKernel` (layer shapes and activations). ``share``
    (a StackedMLP of the same shapes, e.g. the online network of a target network) makes both
    use the same workspaces, for passes that do not interleave. The tensors :meth:`forward` and
    :meth:`backward` return are workspace buffers, overwritten by the next pass at the same
    batch size.
    """

    def __init__(
        self, data: Tensor, grad: Tensor, template: MLPKernel, share: StackedMLP | None = None
    ) -> None:
        self.k = data.shape[0]
        self.layers: list[_StackedLayer] = []
        offset = 0
        for layer in template.layers:
            if layer.norm is not None:
                raise ValueError("population: network.critic_layer_norm is not supported")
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
        self._workspaces: dict[int, StackedWorkspace] = {}
        self._plans: dict[int, _Plan] = {}
        if share is not None:
            shapes = [layer.weight.shape for layer in self.layers]
            if shapes != [layer.weight.shape for layer in share.layers]:
                raise ValueError("population: a shared workspace needs the same shapes")
            if [layer.act for layer in self.layers] != [layer.act for layer in share.layers]:
                raise ValueError("population: a shared workspace needs the same activations")
            self._workspaces, self._plans = share._workspaces, share._plans

    def workspace(self, batch: int) -> StackedWorkspace:
        """The buffers for batch size ``batch`` (made, and the products probed, at first use)."""
        ws = self._workspaces.get(batch)
        if ws is None:
            ws = self._workspaces[batch] = StackedWorkspace(self, batch)
        return ws

    # -- exactness probe --------------------------------------------------------------------

    def probe(self, batch: int) -> _Plan:
        """How each product runs at batch size ``batch``: the first of batched, split, loop
        whose bits equal the single-agent kernels' in :data:`TRIALS` draws of random data in
        the real layouts (private RNG; the loop is the single-agent computation itself).
        Products of fewer than :data:`NAIVE_MACS` multiply-adds per member run as the loop:
        torch computes them batched with a naive kernel, never the single-agent one."""
        if batch in self._plans:
            return self._plans[batch]
        gen = torch.Generator().manual_seed(0)
        k, layers = self.k, self.layers
        plan = _Plan([], [], [], [])

        def rand(t: Tensor) -> Tensor:
            return _random_as(t, gen)

        def first(cands: list[str], agree: Callable[[str], bool]) -> str:
            return next((c for c in cands if all(agree(c) for _ in range(TRIALS))), LOOP)

        with torch.inference_mode():
            # forward, layer by layer: layer i's input has the layout of layer i-1's output
            inputs = [agent_buffer(k, batch, layers[0].weight.shape[2])]
            for i, layer in enumerate(layers):
                out_f, in_f = layer.weight.shape[1:]
                big = batch * out_f * in_f >= NAIVE_MACS
                chunk_ok = batch * out_f % CHUNK == 0
                cands = ([BATCHED] if chunk_ok else []) + [SPLIT] if big else []

                def forward_agrees(cand: str, i: int = i, layer: _StackedLayer = layer) -> bool:
                    x, w, b = rand(inputs[i]), rand(layer.weight), rand(layer.bias)
                    # the weights and biases where a single run has them (at their offset in
                    # the flat vector: MKL's rounding may depend on the operands' alignment)
                    ref = torch.stack([torch.addmm(b[m], x[m].clone(), w[m].t()) for m in range(k)])
                    out = _layout_like(ref, cand == BATCHED)
                    torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2), out=out)
                    return torch.equal(out, ref)

                mode = first(cands, forward_agrees)
                plan.forward.append(mode)
                z = torch.randn(k, batch, out_f, generator=gen)
                z = _layout_like(z, mode == BATCHED).copy_(z)
                inputs.append(layer.act.forward(z))
            # backward: layer i's output gradient d[i] has the layout of the product that
            # writes it (for the last layer, the caller's: agent_buffer)
            grads = [agent_buffer(k, batch, layers[-1].weight.shape[1])]
            modes: dict[str, list[str]] = {"grad_weight": [], "grad_bias": [], "grad_input": []}
            for i in range(len(layers) - 1, -1, -1):
                layer = layers[i]
                out_f, in_f = layer.weight.shape[1:]
                big = batch * out_f * in_f >= NAIVE_MACS
                g_layout, x_layout = grads[-1], inputs[i]

                def weight_agrees(
                    cand: str,
                    g_layout: Tensor = g_layout,
                    x_layout: Tensor = x_layout,
                    layer: _StackedLayer = layer,
                ) -> bool:
                    g, x = rand(g_layout), rand(x_layout)
                    gt = g.transpose(1, 2)
                    ref = rand(layer.grad_weight)  # written where a single run writes it
                    for m in range(k):
                        torch.mm(gt[m].clone(), x[m].clone(), out=ref[m])
                    out = rand(layer.grad_weight)
                    if cand == BATCHED:
                        out.copy_(torch.bmm(gt, x, out=torch.empty(ref.shape)))
                    else:
                        torch.bmm(gt, x, out=out)
                    return torch.equal(out, ref)

                def bias_agrees(
                    cand: str, g_layout: Tensor = g_layout, layer: _StackedLayer = layer
                ) -> bool:
                    g = rand(g_layout)
                    ref = torch.stack([torch.sum(g[m].clone(), 0) for m in range(k)])
                    out = rand(layer.grad_bias)
                    torch.sum(g, 1, out=out)
                    return torch.equal(out, ref)

                chunk_ok = i == 0 or batch * in_f % CHUNK == 0  # gin is only read

                def input_agrees(
                    cand: str, g_layout: Tensor = g_layout, layer: _StackedLayer = layer
                ) -> bool:
                    g, w = rand(g_layout), rand(layer.weight)
                    ref = torch.stack([torch.mm(g[m].clone(), w[m]) for m in range(k)])
                    out = _layout_like(ref, cand == BATCHED)
                    torch.bmm(g, w, out=out)
                    return torch.equal(out, ref)

                modes["grad_weight"].append(first([BATCHED, SPLIT] if big else [], weight_agrees))
                modes["grad_bias"].append(first([BATCHED], bias_agrees))
                mode = first(([BATCHED] if chunk_ok else []) + [SPLIT] if big else [], input_agrees)
                modes["grad_input"].append(mode)
                if i > 0:
                    grads.append(_layout_like(torch.empty(k, batch, in_f), mode == BATCHED))
            for key, values in modes.items():
                setattr(plan, key, values[::-1])
        self._plans[batch] = plan
        return plan

    # -- passes ------------------------------------------------------------------------------

    def forward(self, x: Tensor) -> Tensor:
        """Output (K, B, out), a workspace buffer; the pass is cached for :meth:`backward`.
        ``x`` (K, B, in) should have the layout of the workspace's ``inp``."""
        ws = self.workspace(x.shape[1])
        modes = ws.plan.forward
        baddbmm, addmm = torch.baddbmm, torch.addmm
        for i, layer in enumerate(self.layers):
            ws.x[i] = x
            z = ws.z[i]
            if modes[i] == LOOP:
                zs = ws.zs[i]
                for m, xm in enumerate(x.unbind(0)):
                    addmm(layer.biases[m], xm, layer.weights_t[m], out=zs[m])
            else:
                baddbmm(layer.bias_u, x, layer.weight_t, out=z)
            x = layer.act.forward(z)
            ws.h[i] = x
        return x

    def backward(self, grad: Tensor, *, params: bool = True, inputs: bool = False) -> Tensor | None:
        """As :meth:`MLPKernel.backward`, per member, through the last :meth:`forward` at
        batch size B: ``grad`` (K, B, out) (the workspace's ``d[-1]``, or a tensor in its
        layout); with ``params`` writes dL/dW, dL/db of every member into the stacked
        gradients; with ``inputs`` returns dL/dx (K, B, in), the workspace's ``gin``."""
        ws = self._workspaces[grad.shape[1]]
        plan = ws.plan
        bmm, mm, tsum = torch.bmm, torch.mm, torch.sum
        for i in range(len(self.layers) - 1, -1, -1):
            layer = self.layers[i]
            d = ws.d[i]
            grad = layer.act.grad(grad, ws.z[i], ws.h[i], d)
            if params:
                gt = ws.dt[i] if grad is d else grad.transpose(1, 2)
                mode = plan.grad_weight[i]
                if mode == BATCHED:
                    layer.grad_weight.copy_(bmm(gt, ws.x[i], out=ws.gw[i]))
                elif mode == SPLIT:
                    bmm(gt, ws.x[i], out=layer.grad_weight)
                else:
                    for m, (gm, xm) in enumerate(zip(gt.unbind(0), ws.x[i].unbind(0), strict=True)):
                        mm(gm, xm, out=layer.grad_weights[m])
                if plan.grad_bias[i] == BATCHED:
                    tsum(grad, 1, out=layer.grad_bias)
                else:
                    for m, gm in enumerate(grad.unbind(0)):
                        tsum(gm, 0, out=layer.grad_biases[m])
            if i > 0 or inputs:
                out, outs = (ws.d[i - 1], ws.ds[i - 1]) if i > 0 else (ws.gin, ws.gins)
                if plan.grad_input[i] == LOOP:
                    for m, gm in enumerate(grad.unbind(0)):
                        mm(gm, layer.weights[m], out=outs[m])
                    grad = out
                else:
                    grad = bmm(grad, layer.weight, out=out)
        return grad if inputs else None
