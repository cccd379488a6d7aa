"""The dimensional mask (Eq. 3) and its meta-learning (Eq. 5-6).

Derived step by step in ``notebooks/04_dimensional_mask_and_meta_learning.ipynb``.

``params`` below is a ``dict[str, Tensor]`` of network weights ``theta`` (for example
``dict(module.named_parameters())``), and ``loss_fn(params, omega)`` is a *functional* RL loss: it
evaluates the network at the given weights (``torch.func.functional_call``) with the mask tensor
``omega`` applied, and returns a scalar.
"""
from __future__ import annotations

from typing import Callable

import torch
from torch import nn

Params = dict[str, torch.Tensor]
META_MODES = ("second_order", "first_order", "finite_difference")


class DimensionalMask(nn.Module):
    """One weight per latent dimension, ``z~ = z * omega`` (Eq. 3).

    ``omega = scale * sigmoid(logits)``, with ``logits`` initialised to ``init_logit`` (default 0, so
    no dimension is preferred). ``scale`` 1 (the default) is MetaMask's sigmoid mask (Li et al. 2022):
    every weight starts at 0.5 and stays in ``(0, 1)``. ``scale`` 2 starts every weight at 1, so the
    masked features equal the unmasked ones at the start, and lets a weight amplify up to 2. Either
    way a dimension can be suppressed but never flipped.
    """

    def __init__(self, dim: int, init_logit: float = 0.0, scale: float = 1.0):
        super().__init__()
        if dim < 1:
            raise ValueError(f"mask dimension must be >= 1, got {dim}")
        if scale <= 0:
            raise ValueError(f"mask scale must be > 0, got {scale}")
        self.scale = float(scale)
        self.logits = nn.Parameter(torch.full((dim,), float(init_logit)))
        self.init_logit = float(init_logit)

    def weights(self, logits: torch.Tensor | None = None) -> torch.Tensor:
        """Effective weights ``omega``, shape ``(D,)``; from ``logits`` if given (for the meta step)."""
        w = torch.sigmoid(self.logits if logits is None else logits)
        return w if self.scale == 1.0 else self.scale * w

    def forward(self, z: torch.Tensor, logits: torch.Tensor | None = None, frozen: bool = False) -> torch.Tensor:
        """``z * omega`` (Eq. 3), broadcasting over any leading dimensions of ``z: (..., D)``. ``logits``:
        omega from these instead (the meta step's trial logits); ``frozen``: omega detached, so no gradient
        reaches the mask (the theta step of Eq. 4)."""
        w = self.weights(logits)
        return z * (w.detach() if frozen else w)


def _grads(loss: torch.Tensor, tensors: list[torch.Tensor], create_graph: bool = False) -> list[torch.Tensor]:
    """``d loss / d t`` for each tensor, zeros where a tensor does not reach the loss."""
    grads = torch.autograd.grad(loss, tensors, create_graph=create_graph, allow_unused=True)
    return [torch.zeros_like(t) if g is None else g for t, g in zip(tensors, grads)]


def trial_weights(loss_fn: Callable[[Params], torch.Tensor], params: Params, lr: float,
                  create_graph: bool = True) -> Params:
    """Trial weights of Eq. (6): ``theta' = theta - lr * grad_theta loss_fn(theta)``.

    With ``create_graph=True`` the result stays differentiable through the gradient step, which is
    what the second-order meta-gradient of Eq. (5) needs. ``params`` is left untouched and no
    ``.grad`` is written.
    """
    names = list(params)
    tensors = [params[n] for n in names]
    grads = _grads(loss_fn(params), tensors, create_graph=create_graph)
    return {n: t - lr * g for n, t, g in zip(names, tensors, grads)}


def mask_meta_grad(loss_fn: Callable[[Params, torch.Tensor], torch.Tensor], params: Params,
                   omega: torch.Tensor, lr: float, mode: str = "second_order",
                   fd_eps: float = 0.01) -> torch.Tensor:
    """Gradient in ``omega`` of the meta objective ``L_RL(theta'(omega), omega)`` of Eq. (5),
    with ``theta'(omega) = theta - lr * grad_theta L_RL(theta, omega)`` (Eq. 6).

    Modes:

    - ``"second_order"``: exact; differentiates through the trial step (a Hessian-vector product).
    - ``"first_order"``: treats ``theta'`` as a constant, i.e. returns ``d/d omega L_RL(theta', omega)``
      at fixed ``theta'``. The paper's remark that back-propagation is excluded while computing the
      trial weights can be read this way.
    - ``"finite_difference"``: the DARTS approximation used by MetaMask,
      ``g1 - lr * (grad_omega L(theta + r v) - grad_omega L(theta - r v)) / (2 r)`` with
      ``v = grad_theta' L(theta', omega)``, ``g1`` the first-order gradient, ``r = fd_eps / ||v||``.

    ``omega`` can be any tensor that ``loss_fn`` reads (the mask's logits, say); the returned
    gradient has its shape. Neither ``params`` nor ``omega`` is modified and no ``.grad`` is written.
    """
    if mode not in META_MODES:
        raise ValueError(f"unknown meta_mode {mode!r}; choose one of {', '.join(META_MODES)}")
    omega = omega.detach().requires_grad_(True)
    theta = {n: p.detach().requires_grad_(True) for n, p in params.items()}
    inner = lambda p: loss_fn(p, omega)  # noqa: E731  (L_RL at fixed omega, as a function of theta)
    if mode == "second_order":
        trial = trial_weights(inner, theta, lr, create_graph=True)
        return torch.autograd.grad(loss_fn(trial, omega), omega)[0]

    trial = {n: t.detach().requires_grad_(True)
             for n, t in trial_weights(inner, theta, lr, create_graph=False).items()}
    names = list(trial)
    g_omega, *v = _grads(loss_fn(trial, omega), [omega] + [trial[n] for n in names])
    if mode == "first_order":
        return g_omega

    v_norm = torch.sqrt(sum((x * x).sum() for x in v))
    if float(v_norm) == 0.0:
        return g_omega
    r = fd_eps / v_norm

    def grad_omega_at(sign: float) -> torch.Tensor:
        shifted = {n: (theta[n] + sign * r * vn).detach() for n, vn in zip(names, v)}
        return _grads(loss_fn(shifted, omega), [omega])[0]

    hessian_vector = (grad_omega_at(+1.0) - grad_omega_at(-1.0)) / (2.0 * r)
    return g_omega - lr * hessian_vector
