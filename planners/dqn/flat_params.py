"""The policy's parameters and gradients as views into two flat buffers, and Adam stepping a few
flat tensors instead of one per layer.

Backward accumulates into the gradient views in place, so zeroing and the gradient-norm clip are
one operation each on ``grads``. ``torch.optim.Adam(fused=True)`` pays a Python loop per tensor in
each step (grouping, step counters) that costs more than its arithmetic at these sizes (measured
alone: 0.19 ms a step over the six tensors of a 2x256 MLP, 0.12 ms over one), so it steps ``stepped``:
consecutive layers joined into one tensor, sharing the layers' memory.

The numbers are the ones a per-layer Adam gives. The fused kernel runs SIMD over a tensor and a
scalar loop (other roundings) over its last ``numel % vector width`` elements, with its work split
at multiples of a cache line counted from the tensor's start. A run therefore ends after any layer
whose size is not a multiple of ``ALIGN`` elements (a bias of the action head, say): inside a run
every element keeps the position modulo the vector width, and so the code path, that it has in
its own layer (tested bit for bit against per-layer Adam, MLP, dueling and CNN, one and two threads).

``adam_step`` takes the step through ``torch.optim.adam.adam``, the documented functional form
that ``Adam.step`` itself calls, with the optimizer's own state:
the same kernel and arguments, without the per-step wrapper of ``Optimizer.step`` (a profiler
record, hooks, the grad-mode switch, rebuilding the state lists), which cost about as much as the
kernel at these sizes (py-spy over the training bench: 5.5% of the run in ``step``, 2.2% in the
kernel).

Checkpoints keep the per-layer layout (``layer_state`` / ``load_layer_state``): a saved optimizer
state reads as that of ``Adam(policy.parameters())``.
"""

from __future__ import annotations

import inspect

import numpy as np
import torch
from torch import nn
from torch.optim.adam import adam as functional_adam

ALIGN = 64  # elements: a multiple of every SIMD width and cache-line unit of float32 (16)


def runs_of(sizes: list[int]) -> list[tuple[int, int]]:
    """Layer index ranges [i, j) stepped as one tensor: each run ends after a layer whose size is
    not a multiple of ALIGN, and after the last layer."""
    runs, start = [], 0
    for i, n in enumerate(sizes):
        if n % ALIGN or i == len(sizes) - 1:
            runs.append((start, i + 1))
            start = i + 1
    return runs


# torch releases before decoupled_weight_decay (pyproject allows torch >= 2.4) take no such argument
_DECOUPLED_ARG = "decoupled_weight_decay" in inspect.signature(functional_adam).parameters


def _takes_shortcut(optimizer: torch.optim.Adam) -> bool:
    """Every parameter has a gradient and a made state, and no option the shortcut does not pass on."""
    if hasattr(optimizer, "grad_scale") or hasattr(optimizer, "found_inf"):
        return False
    for g in optimizer.param_groups:
        if g["amsgrad"] or g["differentiable"] or (g.get("decoupled_weight_decay") and not _DECOUPLED_ARG):
            return False
        if any(p.grad is None or not optimizer.state.get(p) for p in g["params"]):
            return False
    return True


def adam_step(optimizer: torch.optim.Adam) -> None:
    """``optimizer.step()`` for an Adam without step hooks (``register_step_pre_hook`` and the
    like run only inside ``step``; nothing here registers one), bit for bit. Its first step
    (which creates the state) and any option the shortcut does not pass on (amsgrad, a gradient
    scaler) go through ``step`` itself."""
    if not _takes_shortcut(optimizer):
        optimizer.step()
        return
    state = optimizer.state
    with torch.no_grad():
        for g in optimizer.param_groups:
            params = g["params"]
            beta1, beta2 = g["betas"]
            extra = {"decoupled_weight_decay": g.get("decoupled_weight_decay", False)} if _DECOUPLED_ARG else {}
            functional_adam(
                params, [p.grad for p in params], [state[p]["exp_avg"] for p in params],
                [state[p]["exp_avg_sq"] for p in params], [], [state[p]["step"] for p in params],
                foreach=g["foreach"], capturable=g["capturable"], differentiable=False, fused=g["fused"],
                amsgrad=False, beta1=beta1, beta2=beta2, lr=g["lr"], weight_decay=g["weight_decay"], eps=g["eps"],
                maximize=g["maximize"], **extra,
            )


class FlatParameters:
    def __init__(self, params: list[nn.Parameter]):
        self.params = params
        sizes = [p.numel() for p in params]
        self.offsets = offsets = [int(o) for o in np.cumsum([0] + sizes)]
        self.values = torch.cat([p.detach().reshape(-1) for p in params])
        self.grads = torch.zeros_like(self.values)
        for p, a, z in zip(params, offsets, offsets[1:]):
            p.data = self.values[a:z].view_as(p)
            p.grad = self.grads[a:z].view_as(p)
        self.runs = runs_of(sizes)
        self.stepped = []
        for i, j in self.runs:
            t = nn.Parameter(self.values[offsets[i]:offsets[j]])
            t.grad = self.grads[offsets[i]:offsets[j]]
            self.stepped.append(t)

    def layer_state(self, optimizer: torch.optim.Optimizer) -> dict:
        """``optimizer.state_dict()`` (built on ``stepped``) in the layout of one entry per layer.
        Like ``state_dict()`` it hands out the live state: views into the runs' moments, and one step
        counter per run shared by its layers (``load_layer_state`` copies; to keep it, clone it)."""
        sd = optimizer.state_dict()
        state = {}
        for r, (i, j) in enumerate(self.runs):
            if r not in sd["state"]:
                continue
            base = self.offsets[i]
            for k in range(i, j):
                a, z, shape = self.offsets[k] - base, self.offsets[k + 1] - base, self.params[k].shape
                state[k] = {name: v if v.dim() == 0 else v[a:z].view(shape) for name, v in sd["state"][r].items()}
        groups = [{**g, "params": list(range(len(self.params)))} for g in sd["param_groups"]]
        return {"state": state, "param_groups": groups}

    def load_layer_state(self, optimizer: torch.optim.Optimizer, sd: dict) -> None:
        """Load a per-layer optimizer state (``layer_state``'s layout) into ``optimizer``."""
        state = {}
        for r, (i, j) in enumerate(self.runs):
            layers = [sd["state"].get(k) for k in range(i, j)]
            if all(s is None for s in layers):
                continue
            if any(s is None for s in layers):
                raise ValueError(f"optimizer state covers only some of layers {i}..{j - 1}")
            for k, s in zip(range(i, j), layers):
                for name, v in s.items():
                    if v.dim() and v.shape != self.params[k].shape:
                        raise ValueError(f"optimizer state {k}.{name}: shape {tuple(v.shape)}, "
                                         f"the layer is {tuple(self.params[k].shape)}")
            # New tensors (the step counter too): nothing is shared with the state it was read from.
            state[r] = {name: v.clone() if v.dim() == 0 else torch.cat([s[name].reshape(-1) for s in layers])
                        for name, v in layers[0].items()}
        groups = [{**g, "params": list(range(len(self.runs)))} for g in sd["param_groups"]]
        optimizer.load_state_dict({"state": state, "param_groups": groups})
