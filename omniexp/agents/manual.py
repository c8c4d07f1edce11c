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

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from omniexp.agents.kernels import ACTIVATIONS, Activation, AdamArithmetic, AdamStorage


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


@dataclass
class _Norm:
    """A ``LayerNorm`` over a layer's ``out`` units: scale and shift (out,) and their
    gradients, views into :class:`FlatParams`."""

    weight: Tensor
    bias: Tensor
    grad_weight: Tensor
    grad_bias: Tensor
    eps: float


@dataclass
class _Layer:
    weight: Tensor  # (out, in), a view into FlatParams.data
    bias: Tensor  # (out,)
    grad_weight: Tensor
    grad_bias: Tensor
    act: Activation
    norm: _Norm | None = None  # a LayerNorm between the affine map and the activation

    def __post_init__(self) -> None:
        self.weight_t = self.weight.t()  # (in, out), the same storage


class Workspace:
    """Preallocated buffers of one :class:`MLPKernel` at one batch size B, per layer: the
    pre-activation ``z`` (B, out) (also the output where the activation runs in place), the
    output ``h`` and the input ``x`` (both set by :meth:`MLPKernel.forward`), and ``d``
    (B, out), the loss gradient with respect to the layer's output and then, in place, its
    pre-activation, with its transpose ``dt``; ``gin`` (B, in) is the first layer's input
    gradient. Layer i's input gradient is written into ``d[i - 1]``.

    A layer with a LayerNorm also keeps its normalised pre-activation ``y`` (B, out) (the
    activation's input, overwritten by it where it runs in place) and the per-row ``mean`` and
    ``rstd`` (B, 1) the LayerNorm backward needs; ``z`` stays the LayerNorm's input.

    A forward pass overwrites the buffers of the previous one: what it returns is valid until
    the next pass that uses this workspace.
    """

    def __init__(self, layers: list[_Layer], batch: int) -> None:
        with torch.inference_mode(False):  # normal tensors, writable in and out of it
            self.z = [torch.empty(batch, layer.weight.shape[0]) for layer in layers]
            self.d = [torch.empty_like(z) for z in self.z]
            self.dt = [d.t() for d in self.d]
            self.gin = torch.empty(batch, layers[0].weight.shape[1])
        self.x: list[Tensor] = list(self.z)  # placeholders until the first forward
        self.h: list[Tensor] = list(self.z)
        self.y: list[Tensor] = list(self.z)
        self.mean: list[Tensor] = list(self.z)
        self.rstd: list[Tensor] = list(self.z)


def _groups(net: nn.Sequential) -> list[tuple[nn.Linear, nn.LayerNorm | None, nn.Module]]:
    """``net``'s layers as (Linear, optional LayerNorm, activation) groups."""
    mods, groups, i = list(net), [], 0
    while i < len(mods):
        lin = mods[i]
        after = mods[i + 1] if i + 1 < len(mods) else None
        norm = after if isinstance(after, nn.LayerNorm) else None
        j = i + (2 if norm is not None else 1)
        if not isinstance(lin, nn.Linear) or j >= len(mods) or isinstance(mods[j], nn.Linear):
            raise ValueError("manual backend: expected Linear, [LayerNorm,] activation groups")
        groups.append((lin, norm, mods[j]))
        i = j + 1
    return groups


def _norm(norm: nn.LayerNorm | None) -> _Norm | None:
    if norm is None:
        return None
    if norm.weight is None or norm.bias is None or len(norm.normalized_shape) != 1:
        raise ValueError("manual backend: a LayerNorm over one dimension with scale and shift")
    assert norm.weight.grad is not None and norm.bias.grad is not None
    return _Norm(
        norm.weight.detach(), norm.bias.detach(), norm.weight.grad, norm.bias.grad, norm.eps
    )


_layer_norm_bw = torch.ops.aten.native_layer_norm_backward


class MLPKernel:
    """Forward / backward of an ``nn.Sequential`` of ``Linear``, [``LayerNorm``,] activation
    groups (LayerNorm: ``native_layer_norm`` and its backward, the kernels autograd runs).

    The kernel reads the layers' current weights (views, no copies) and writes weight
    gradients into the layers' ``.grad`` views. Shapes: input (B, in), output (B, out).
    Intermediate results live in a :class:`Workspace` per batch size (no allocation per
    pass): the tensors :meth:`forward` and :meth:`backward` return are overwritten by the
    next pass at the same batch size. ``share`` (a
    kernel of the same shapes, e.g. the online network of a target network) makes both
    kernels use the same workspaces: less memory, for passes that do not interleave.
    """

    def __init__(self, net: nn.Sequential, share: MLPKernel | None = None) -> None:
        self.layers: list[_Layer] = []
        for lin, norm, act in _groups(net):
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
                    _norm(norm),
                )
            )
        self._workspaces: dict[int, Workspace] = {}
        #: forward keeps the output layer's pre-activation u per batch size (the penalty of
        #: :meth:`backward`'s ``output_penalty`` reads it); off: nothing copied
        self.keep_preactivation = False
        self._preactivations: dict[int, Tensor] = {}
        if share is not None:
            shapes = [layer.weight.shape for layer in self.layers]
            if shapes != [layer.weight.shape for layer in share.layers]:
                raise ValueError("manual backend: a shared workspace needs the same shapes")
            self._workspaces = share._workspaces

    def workspace(self, batch: int) -> Workspace:
        """The buffers for batch size ``batch`` (made at first use)."""
        ws = self._workspaces.get(batch)
        if ws is None:
            ws = self._workspaces[batch] = Workspace(self.layers, batch)
        return ws

    def forward(self, x: Tensor) -> Tensor:
        """Output (B, out), a workspace buffer; the pass is cached for :meth:`backward`."""
        ws = self.workspace(x.shape[0])
        addmm = torch.addmm
        for i, layer in enumerate(self.layers):
            ws.x[i] = x
            z = addmm(layer.bias, x, layer.weight_t, out=ws.z[i])
            if layer.norm is not None:
                n = layer.norm
                z, ws.mean[i], ws.rstd[i] = torch.native_layer_norm(
                    z, (z.shape[1],), n.weight, n.bias, n.eps
                )
                ws.y[i] = z
            if self.keep_preactivation and i == len(self.layers) - 1:
                u = self._preactivations.get(x.shape[0])
                if u is None:
                    u = self._preactivations[x.shape[0]] = torch.empty_like(z)
                u.copy_(z)  # the activation (tanh_) overwrites z in place
            x = layer.act.forward(z)
            ws.h[i] = x
        return x

    def output_preactivation(self, batch: int) -> Tensor:
        """The output layer's pre-activation u (B, out) of the last :meth:`forward` at batch
        size ``batch`` (after its LayerNorm, if any), kept with ``keep_preactivation``."""
        return self._preactivations[batch]

    def backward(
        self,
        grad: Tensor,
        *,
        params: bool = True,
        inputs: bool = False,
        output_penalty: float = 0.0,
    ) -> Tensor | None:
        """Back-propagate ``grad`` (B, out) through the last :meth:`forward` at batch size B
        (``grad`` may be the workspace's ``d[-1]``: then no transpose is taken). With
        ``params``, writes dL/dW and dL/db into the ``.grad`` views (overwriting them); with
        ``inputs``, returns dL/dx (B, in), the workspace's ``gin``. ``output_penalty`` c
        adds c * u to the gradient at the output layer's pre-activation u (that of a loss
        term c / 2 * sum(u^2)); 0: nothing added."""
        ws = self._workspaces[grad.shape[0]]
        mm, tsum = torch.mm, torch.sum
        for i in range(len(self.layers) - 1, -1, -1):
            layer = self.layers[i]
            d = ws.d[i]
            if layer.norm is not None:
                n = layer.norm
                grad = layer.act.grad(grad, ws.y[i], ws.h[i], d)
                grad, grad_scale, grad_shift = _layer_norm_bw(
                    grad,
                    ws.z[i],
                    (grad.shape[1],),
                    ws.mean[i],
                    ws.rstd[i],
                    n.weight,
                    n.bias,
                    [True, params, params],
                )
                if params:
                    n.grad_weight.copy_(grad_scale)
                    n.grad_bias.copy_(grad_shift)
            else:
                grad = layer.act.grad(grad, ws.z[i], ws.h[i], d)
            if output_penalty and i == len(self.layers) - 1:
                grad = grad.add_(self._preactivations[grad.shape[0]], alpha=output_penalty)
            if params:
                mm(ws.dt[i] if grad is d else grad.t(), ws.x[i], out=layer.grad_weight)
                tsum(grad, 0, out=layer.grad_bias)
            if i > 0:
                grad = mm(grad, layer.weight, out=ws.d[i - 1])
            elif inputs:
                grad = mm(grad, layer.weight, out=ws.gin)
        return grad if inputs else None


class FlatAdam:
    """``torch.optim.Adam``'s single-tensor update over a :class:`FlatParams` vector.

    Reads lr, betas and eps from ``optimizer.param_groups[0]`` at every step and keeps its
    moments as views in ``optimizer.state`` (torch's layout; each parameter's ``step`` is one
    element of ``storage.steps``), so ``optimizer.state_dict()`` is a normal Adam checkpoint.
    The optimizer's current state is copied into ``storage`` (new zeros by default). The
    denominator is computed in ``scratch`` (at least P elements; may be shared by optimizers
    that do not step at the same time; new by default). Weight decay, amsgrad and maximize
    are not supported.
    """

    def __init__(
        self,
        flat: FlatParams,
        optimizer: torch.optim.Adam,
        storage: AdamStorage | None = None,
        scratch: Tensor | None = None,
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
        n = flat.data.numel()
        self._denom = torch.empty(n) if scratch is None else scratch[:n]
        self._math = AdamArithmetic()
        self.steps = 0
        self.sync_in()

    def step(self) -> None:
        """One Adam step of the flat parameters with their flat gradients."""
        group = self.optimizer.param_groups[0]
        self.steps += 1
        grad, denom = self.flat.grad, self._denom
        bias_correction1 = self._math.moments(
            self.storage, grad, self.steps, group["betas"], group["eps"], denom
        )
        self.flat.data.addcdiv_(self.exp_avg, denom, value=-(group["lr"] / bias_correction1))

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
