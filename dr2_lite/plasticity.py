"""The maths of the plasticity bases DR2 plugs into (paper §5.4, Fig. 5): DrM's dormant ratio, its
perturbation toward a fresh initialisation and its expectile value loss (``agents/drm.py``).

- **Dormant ratio** (Sokar et al. 2023, as DrM computes it, XuGW-Kevin/DrM:utils.py:148-190): run a
  network on a batch with a forward hook on every linear layer; a unit is *dormant* when its batch-mean
  ``|activation|`` is below ``threshold`` times the mean of that over the layer's units. The ratio is the
  dormant units over all units of all linear layers (the output layer included). The hooks keep each
  layer's output tensor and read it after the pass: a hidden layer's ReLU works in place in our networks
  (``nets.mlp``, ``nets.DuelingHead``) as in DrM's, so what is read is the unit's activation after the ReLU
  (a dead ReLU unit counts as dormant), and the output layer's raw output. PLASTIC's CReLU head
  (``[relu(x), relu(-x)]``, not in place) is read before its activation.
- **Perturbation** (DrM utils.py:193-208): every linear layer's parameters become
  ``alpha * theta + (1 - alpha) * theta_fresh``, ``theta_fresh`` drawn from the network's own
  initialisation; everything else (convs, LayerNorms) is kept. DrM's factor is
  ``alpha = clip(1 - rate * dormant_ratio, min_factor, max_factor)`` (:func:`perturb_factor`).
- **Expectile loss** (DrM agents/drm.py:243-257): ``mean(|tau - 1[v > q]| * (v - q)^2)``, so with
  ``tau = 0.9`` the fitted ``v`` sits near the top of the values ``q`` takes.

And PLASTIC's (Lee et al. 2023; ``agents/plastic.py``):

- **SAM** (Foret et al. 2021, ``davda54/sam`` as PLASTIC uses it): from the gradient ``g`` of the loss at
  ``theta``, step to ``theta + e``, ``e = rho * g / (||g|| + 1e-12)`` (:func:`sam_ascent`), take the
  gradient there, come back to ``theta`` (:func:`sam_return`) and let the base optimiser step with that
  gradient. PLASTIC on Atari does this for the backbone only (``sam_head=False``): the head steps with
  the plain gradient.

Layer 1: imports only :mod:`nets`.
"""
from __future__ import annotations

import copy
from typing import Callable

import torch
from torch import nn

from .nets import NoisyLinear, weight_init

DORMANT_THRESHOLD = 0.025
"""DrM's threshold (cfgs/agent/drm.yaml:8), used for the dormant ratio every agent logs."""
LINEAR_LAYERS = (nn.Linear, NoisyLinear)
"""What counts as a linear layer for the dormant ratio: ``nn.Linear`` and the Atari heads' noisy layers."""


def linear_layers(module: nn.Module) -> list[tuple[str, nn.Module]]:
    """``module``'s linear layers (:data:`LINEAR_LAYERS`) with their names, in registration order."""
    return [(name, m) for name, m in module.named_modules() if isinstance(m, LINEAR_LAYERS)]


@torch.no_grad()
def dormant_units(module: nn.Module, *inputs, threshold: float = DORMANT_THRESHOLD) -> tuple[int, int]:
    """``(dormant, total)`` units over ``module``'s linear layers on one forward pass of ``inputs``
    (see the module docstring). Nothing is updated and no random number is drawn by the hooks."""
    outputs: list[torch.Tensor] = []
    handles = [m.register_forward_hook(lambda _m, _in, out: outputs.append(out)) for _, m in linear_layers(module)]
    try:
        module(*inputs)
    finally:
        for handle in handles:
            handle.remove()
    dormant = total = 0
    for out in outputs:
        per_unit = out.abs().flatten(0, -2).mean(0)  # batch-mean |output| of each unit
        dormant += int((per_unit < threshold * per_unit.mean()).sum())
        total += per_unit.numel()
    return dormant, total


def dormant_ratio(module: nn.Module, *inputs, threshold: float = DORMANT_THRESHOLD) -> float:
    """The share of dormant units of ``module``'s linear layers on ``inputs`` (0 when it has none)."""
    dormant, total = dormant_units(module, *inputs, threshold=threshold)
    return dormant / total if total else 0.0


def perturb_factor(ratio: float, rate: float, min_factor: float, max_factor: float) -> float:
    """DrM's ``alpha = clip(1 - rate * ratio, min_factor, max_factor)``: how much of the trained weights stays."""
    return min(max(min_factor, 1.0 - rate * ratio), max_factor)


@torch.no_grad()
def perturb(module: nn.Module, alpha: float, init: Callable[[nn.Module], None] = weight_init) -> None:
    """Move every linear layer of ``module`` to ``alpha * theta + (1 - alpha) * theta_fresh`` in place, where
    ``theta_fresh`` is a copy of ``module`` re-initialised by ``init`` (drawing from torch's global RNG)."""
    fresh = copy.deepcopy(module)
    fresh.apply(init)
    fresh_layers = dict(linear_layers(fresh))
    for name, layer in linear_layers(module):
        for p, p_fresh in zip(layer.parameters(recurse=False), fresh_layers[name].parameters(recurse=False)):
            p.mul_(alpha).add_(p_fresh, alpha=1.0 - alpha)


def forget_optimizer_state(optimizer: torch.optim.Optimizer, modules) -> None:
    """Drop ``optimizer``'s state (Adam's moments and step) for the parameters of ``modules``: after a
    perturbation they restart as at the first step. Other parameters' state is kept."""
    for module in modules:
        for p in module.parameters():
            optimizer.state.pop(p, None)


def expectile_loss(v: torch.Tensor, q: torch.Tensor, tau: float) -> torch.Tensor:
    """``mean(w * (v - q)^2)`` with ``w = tau`` where ``v <= q`` and ``1 - tau`` where ``v > q``."""
    err = v - q
    weight = torch.where(err > 0, 1.0 - tau, tau)
    return (weight * err.square()).mean()


@torch.no_grad()
def sam_ascent(params: list[nn.Parameter], rho: float) -> list[torch.Tensor | None]:
    """SAM's first step: move ``params`` by ``e = rho * g / (||g|| + 1e-12)`` in place, ``g`` their gradients
    (the norm over all of them; a parameter without a gradient stays). Returns the weights before, for
    :func:`sam_return` (None where nothing moved)."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return [None] * len(params)
    scale = rho / (torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads])) + 1e-12)
    before = []
    for p in params:
        before.append(None if p.grad is None else p.detach().clone())
        if p.grad is not None:
            p.add_(p.grad * scale)
    return before


@torch.no_grad()
def sam_return(params: list[nn.Parameter], before: list[torch.Tensor | None]) -> None:
    """Put ``params`` back where :func:`sam_ascent` found them (exactly: the weights are copied back)."""
    for p, old in zip(params, before):
        if old is not None:
            p.copy_(old)
