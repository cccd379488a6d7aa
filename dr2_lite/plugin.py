"""The DR2 plug-in: what any pixel agent adds to become "agent + DR2".

Every agent holds one :class:`DR2` as ``self.dr2``; a base agent holds the no-op plug-in
(``DR2(feature_dim, None)``), so an agent's code has no "is DR2 on?" branches. The update that calls it
is written once, in ``agents/base.py`` (``Agent.update_once``); the calls, in order::

    self.dr2 = DR2(feature_dim, dr2_config)                # dr2_config None: the no-op plug-in
    optimiser = Adam([*theta, *self.dr2.theta_parameters()])    # the online projector trains with theta
    optimisers = {"q": optimiser, **self.dr2.optimizers()}       # DR2's own (the mask's), for checkpoints
    extra_state = {..., **self.dr2.get_state()}                   # and self.dr2.set_state(extra_state)

    # one update
    h_next, view2 = self.dr2.target_views(target_encoder, next_obs, lambda: aug(obs))  # z^B's input, if RR
    out = head(self.dr2.masked(h))                          # Eq. 3, omega frozen: what the RL head reads
    loss = self.dr2.add_rr(rl_loss, h, view2, logs)         # Eq. 4: L_RL + beta * L_RR on theta
    ...optimiser step on theta...
    logs.update(self.dr2.meta_step(MetaObjective(...)))     # Eq. 5-6: omega from L_RL only
    self.dr2.update_target()                                # with the agent's own target updates

A :class:`MetaObjective` hands DR2 the agent's RL loss as a function of theta and omega: a module
``net(x, mask, from_features, *net_args)`` (the layers from the input to the RL head's output, applying
``mask`` (Eq. 3 at the trial logits) to the representation), the batch's inputs and the ``features``
after the layers that ``meta_scope="head"`` leaves out of the trial step, the parameter-name prefix of
those layers, and ``loss(out, *loss_args)``. DR2 alone reads its settings: ``meta_batch`` (how many
rows), ``meta_scope`` (inputs or features), ``meta_every``, ``meta_mode``, the trial step size.
:meth:`DR2.meta_gradient` is the one place the meta-gradient is computed: by the meta step, and by the
measurements of trained agents (``lab_diagnostics.meta_gradients``, ``scripts/measure_*.py``).

Its settings, :class:`DR2Config` and the named variants, are :mod:`dr2_lite.dr2_config` (re-exported here).
The maths it runs is the library's named maths: Eq. 1-2 is :func:`dr2_lite.redundancy.rr_loss_terms`,
Eq. 3 is :class:`dr2_lite.mask.DimensionalMask`, Eq. 5-6 is :func:`dr2_lite.mask.mask_meta_grad`.
The mask is never trained by ``L_RR``: ``masked`` uses detached weights, the RR loss does not read the
mask, and only ``meta_step`` (driven by ``L_RL``) moves them.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Callable

import torch
from torch import nn
from torch.func import functional_call

from .dr2_config import BETA_MODES, MASK_OPTIMIZERS, META_SCOPES, VARIANTS, DR2Config
from .mask import DimensionalMask, mask_meta_grad
from .nets import soft_update
from .redundancy import mean_abs_offdiag, rr_loss_terms

__all__ = ["BETA_MODES", "MASK_OPTIMIZERS", "META_SCOPES", "VARIANTS", "DR2", "DR2Config", "MetaObjective",
           "Projector"]

class Projector(nn.Module):
    """Online projector ``g``: representation ``h (B, F)`` -> ``z (B, D)``; Linear-LayerNorm-ReLU-Linear."""

    def __init__(self, in_dim: int, hidden: int, out_dim: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, hidden), nn.LayerNorm(hidden), nn.ReLU(),
                                 nn.Linear(hidden, out_dim))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.net(h)


@dataclass
class MetaObjective:
    """The agent's RL loss for DR2's meta step (Eq. 5-6), as a function of theta and the mask weights.

    ``net(x, mask, from_features, *net_args)`` maps the batch to the RL head's output, applying ``mask``
    (a function ``h -> h * omega``) to the representation;
    ``x`` is ``inputs`` (``meta_scope="all"``) or ``features`` (``"head"``: the activations after the
    layers whose parameter names start with ``feature_prefix``, which the trial step then leaves out).
    ``loss(out, *loss_args)`` is L_RL. DR2 takes the first ``meta_batch`` rows of every tensor here.
    """

    net: nn.Module
    inputs: torch.Tensor
    features: torch.Tensor
    feature_prefix: str
    loss: Callable[..., torch.Tensor]
    net_args: tuple = field(default_factory=tuple)
    loss_args: tuple = field(default_factory=tuple)


class DR2(nn.Module):
    """Redundancy reduction (Eq. 1-2, 4) and the meta-learned dimensional mask (Eq. 3, 5-6) for one agent.

    ``feature_dim`` is the width of the representation the agent's policy and critic read; the mask
    has one weight per such dimension. Built from a :class:`DR2Config`; ``cfg=None`` gives the no-op
    plug-in of a base agent (every method a no-op: no mask, no RR, no optimiser, no meta step).
    """

    def __init__(self, feature_dim: int, cfg: DR2Config | None):
        super().__init__()
        self.cfg = cfg
        self.mask = DimensionalMask(feature_dim, scale=cfg.mask_scale) if cfg is not None and cfg.use_mask else None
        self.projector = self.target_projector = None
        if cfg is not None and cfg.use_rr:
            self.projector = Projector(feature_dim, cfg.proj_hidden, cfg.proj_dim)
            self.target_projector = copy.deepcopy(self.projector).requires_grad_(False)
        self.lambda_offdiag = None if cfg is None else (cfg.lambda_offdiag if cfg.lambda_offdiag is not None
                                                         else 1.0 / cfg.proj_dim)
        self.mask_optimizer = None
        if self.mask is not None and cfg.mask_optimizer == "sgd":
            self.mask_optimizer = torch.optim.SGD(self.mask.parameters(), lr=cfg.mask_lr, momentum=cfg.mask_momentum)
        elif self.mask is not None:
            self.mask_optimizer = torch.optim.Adam(self.mask.parameters(), lr=cfg.mask_lr)
        self.updates = 0
        self.grad_norms: list[float] | None = None
        """Running averages ``[other terms, unweighted L_RR]`` of the gradient norms at ``h`` (relative beta)."""
        self._last_view, self._beta_now = None, None
        self._window_sums: torch.Tensor | None = None
        """``(3, mask dims)`` float64 since the last :meth:`drain_meta_window`: the meta-gradient's sum, sum of
        squares and count of positive entries per dim (``meta_grad.csv``, what the meta step sees)."""
        self._window_steps = 0
        self.meta_steps = 0

    @property
    def enabled(self) -> bool:
        """False for the no-op plug-in of a base agent."""
        return self.cfg is not None

    @property
    def needs_target_view(self) -> bool:
        """Whether :meth:`add_rr` reads the target encoder's view of a second augmentation (Eq. 1's z^B)."""
        return self.projector is not None

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """DR2's own optimisers by checkpoint name (the mask's), for the agent's ``optimizers()``."""
        return {} if self.mask_optimizer is None else {"mask": self.mask_optimizer}

    def get_state(self) -> dict:
        """DR2's counters for the agent's extra state (checkpoints); :meth:`set_state` reads them back."""
        window = None if self._window_sums is None else {"steps": self._window_steps,
                                                         "sums": self._window_sums.tolist()}
        return {"dr2_updates": self.updates, "dr2_grad_norms": self.grad_norms,
                "dr2_meta_window": window, "dr2_meta_steps": self.meta_steps}

    def set_state(self, state: dict) -> None:
        self.updates = state.get("dr2_updates", 0)
        self.grad_norms = state.get("dr2_grad_norms")
        window = state.get("dr2_meta_window")
        self._window_steps = 0 if window is None else window["steps"]
        self._window_sums = None if window is None else torch.tensor(window["sums"], dtype=torch.float64)
        self.meta_steps = state.get("dr2_meta_steps", 0)

    # ---- Eq. 3, with omega frozen (the regular theta step) ----
    def masked(self, h: torch.Tensor) -> torch.Tensor:
        """``h * omega`` with ``omega`` detached (Eq. 3 inside Eq. 4); ``h`` unchanged without a mask."""
        return h if self.mask is None else self.mask(h, frozen=True)

    @torch.no_grad()
    def weights(self) -> torch.Tensor | None:
        """omega now, ``(feature_dim,)`` (a copy, no gradient); None without a mask."""
        return None if self.mask is None else self.mask.weights().clone()

    @torch.no_grad()
    def logits(self) -> torch.Tensor | None:
        """The mask's logits now (a copy, no gradient); None without a mask."""
        return None if self.mask is None else self.mask.logits.detach().clone()

    @torch.no_grad()
    def project(self, h: torch.Tensor) -> torch.Tensor | None:
        """The online projector's ``z^A`` for representations ``h`` (no gradient); None without RR."""
        return None if self.projector is None else self.projector(h)

    def target_views(self, target_encoder: nn.Module, next_obs: torch.Tensor,
                     second_view: Callable[[], torch.Tensor], agent_needs: bool = False):
        """``(h_next, h_view2)``: the target encoder on ``next_obs`` and, in the same pass, on a second
        augmented view of the batch (``second_view()``, drawn only when needed) where the RR loss needs
        z^B or the agent's own loss asks for it (``agent_needs``: CURL's key); ``h_view2`` None otherwise.
        Call without gradient."""
        if not (self.needs_target_view or agent_needs):
            return target_encoder(next_obs), None
        n = next_obs.shape[0]
        h = target_encoder(torch.cat([next_obs, second_view()]))
        return h[:n], h[n:]

    def theta_parameters(self) -> list[nn.Parameter]:
        """Parameters trained with theta (the online projector); give them to the agent's optimiser."""
        return [] if self.projector is None else list(self.projector.parameters())

    # ---- Eq. 1-2, the beta * L_RR part of Eq. 4 ----
    def add_rr(self, loss: torch.Tensor, h_online: torch.Tensor, h_target: torch.Tensor | None,
               logs: dict) -> torch.Tensor:
        """``loss + beta * L_RR`` (:meth:`rr_loss`), its terms added to ``logs``; ``loss`` itself without RR
        (then ``h_target`` may be None: see :attr:`needs_target_view`)."""
        if self.projector is None:
            return loss
        first = h_target is not self._last_view  # a second pass of the same update (SAM) has the same view
        if first:
            self._last_view, self._beta_now = h_target, self.beta()
        h_rr = h_online.view_as(h_online)  # its own node, so a hook sees the RR term's gradient alone
        rr, rr_logs = self.rr_loss(h_rr, h_target, beta=self._beta_now)
        logs.update(rr_logs)
        if first and h_online.requires_grad:
            self._watch_gradients(h_online, h_rr, logs, self._beta_now)
        return loss + rr

    def beta(self) -> float:
        """The RR term's weight now: ``beta_rr``, or with ``beta_mode="relative"`` ``rr_share`` times the
        ratio of the running averages of the other terms' and the unweighted L_RR's gradient norms at ``h``."""
        cfg = self.cfg
        if cfg.beta_mode == "absolute" or self.grad_norms is None:
            return cfg.beta_rr
        rest, rr = self.grad_norms
        return cfg.rr_share * rest / rr if rr > 0 else cfg.beta_rr

    def _watch_gradients(self, h: torch.Tensor, h_rr: torch.Tensor, logs: dict, beta: float) -> None:
        """Hooks on ``h`` (every term's gradient) and ``h_rr`` (the RR term's) that, during the update's one
        backward pass, log the norms at ``h`` of ``beta * grad L_RR`` (``grad_rr``) and of every other term's
        gradient (``grad_rest``: L_RL and the base's own loss), their ratio and cosine, and feed the relative
        beta's running averages. Nothing is added to the backward; each hook reads once."""
        seen: dict = {}

        def on_rr(grad):
            seen.setdefault("rr", grad.detach())

        def on_total(grad):
            if "rr" not in seen or "done" in seen:
                return
            seen["done"] = True
            g_rr = seen["rr"].flatten()
            g_rest = grad.detach().flatten() - g_rr
            n_rr, n_rest = float(g_rr.norm()), float(g_rest.norm())
            logs.update(grad_rr=n_rr, grad_rest=n_rest, grad_rr_share=n_rr / max(n_rest, 1e-30),
                        grad_cos=float(g_rr @ g_rest) / max(n_rr * n_rest, 1e-30))
            self._average_gradient_norms(n_rest, n_rr / beta if beta > 0 else 0.0)

        h_rr.register_hook(on_rr)
        h.register_hook(on_total)
        logs["beta_rr"] = beta

    def _average_gradient_norms(self, rest: float, rr_unit: float) -> None:
        m = self.cfg.rr_share_momentum
        if self.grad_norms is None:
            self.grad_norms = [rest, rr_unit]
        else:
            self.grad_norms = [m * self.grad_norms[0] + (1 - m) * rest, m * self.grad_norms[1] + (1 - m) * rr_unit]

    def rr_loss(self, h_online: torch.Tensor, h_target: torch.Tensor,
                beta: float | None = None) -> tuple[torch.Tensor, dict]:
        """``beta * L_RR`` between ``z^A = projector(h_online)`` and ``z^B = target_projector(h_target)``
        (``beta`` None: :meth:`beta`).

        ``h_online: (B, F)`` is the online encoder's representation of one augmented view (with
        gradient), ``h_target: (B, F)`` the target encoder's of another view. Returns the weighted loss
        (0 without RR) and a dict of floats for logging.
        """
        if self.projector is None:
            return h_online.new_zeros(()), {}
        z_a = self.projector(h_online)
        with torch.no_grad():
            z_b = self.target_projector(h_target)
        rr = rr_loss_terms(z_a, z_b, self.lambda_offdiag, center=self.cfg.center)
        logs = {"rr_loss": rr.loss.item(), "rr_invariance": rr.invariance.item(),
                "rr_redundancy": rr.redundancy.item(), "rr_mean_abs_offdiag": mean_abs_offdiag(rr.c.detach()).item()}
        return (self.beta() if beta is None else beta) * rr.loss, logs

    @torch.no_grad()
    def update_target(self) -> None:
        """EMA step of the target projector (call with the agent's other target updates)."""
        if self.projector is not None:
            soft_update(self.projector, self.target_projector, self.cfg.target_tau)

    # ---- Eq. 5-6 ----
    def meta_loss(self, objective: MetaObjective):
        """``(loss_fn(params, logits), params)``: L_RL of ``objective`` on its first ``meta_batch`` rows as a
        function of the trial weights and the mask logits, and the weights the trial step moves (all of
        ``objective.net``'s, or with ``meta_scope="head"`` all but ``feature_prefix``'s, reading
        ``objective.features`` as constants)."""
        cfg = self.cfg
        m = cfg.meta_batch or objective.inputs.shape[0]
        head = cfg.meta_scope == "head"
        x = objective.features[:m].detach() if head else objective.inputs[:m]
        net_args = tuple(a[:m] for a in objective.net_args)
        loss_args = tuple(a[:m] for a in objective.loss_args)

        def loss_fn(params, logits):
            mask = lambda h: self.mask(h, logits=logits)  # noqa: E731  (Eq. 3 at the trial logits)
            out = functional_call(objective.net, params, (x, mask, head, *net_args))
            return objective.loss(out, *loss_args)
        params = {k: v for k, v in objective.net.named_parameters()
                  if not (head and k.startswith(objective.feature_prefix))}
        return loss_fn, params

    def meta_gradient(self, objective: MetaObjective, lr: float | None = None, mode: str | None = None,
                      fd_eps: float | None = None) -> torch.Tensor:
        """``d L_RL(theta'(omega), omega) / d logits`` (Eq. 5-6) for ``objective`` at the current weights,
        nothing updated: what :meth:`meta_step` descends. ``lr``, ``mode`` and ``fd_eps`` replace the
        config's trial step size (``meta_lr``), ``meta_mode`` and ``fd_eps`` (for measurements)."""
        if self.mask is None:
            raise ValueError("this DR2 has no mask (a base agent, or the dr2_no_mask variant): no meta-gradient")
        cfg = self.cfg
        loss_fn, params = self.meta_loss(objective)
        return mask_meta_grad(loss_fn, params, self.mask.logits, cfg.meta_lr if lr is None else lr,
                              mode=mode or cfg.meta_mode, fd_eps=cfg.fd_eps if fd_eps is None else fd_eps)

    def meta_step(self, objective: MetaObjective) -> dict:
        """One mask update from the RL loss only (Eq. 5-6), every ``meta_every`` calls.

        Returns logging floats (empty when skipped, and always for the no-op plug-in or without a mask).
        """
        if self.mask is None:
            return {}
        self.updates += 1
        if (self.updates - 1) % self.cfg.meta_every:
            return {}
        grad = self.meta_gradient(objective)
        self._record_meta_gradient(grad)
        self.mask_optimizer.zero_grad(set_to_none=True)
        self.mask.logits.grad = grad
        self.mask_optimizer.step()
        return {"meta_grad_norm": grad.norm().item(), **self.mask_summary()}

    def _record_meta_gradient(self, grad: torch.Tensor) -> None:
        g = grad.detach().double()
        step = torch.stack([g, g * g, (g > 0).double()])
        self._window_sums = step if self._window_sums is None else self._window_sums + step
        self._window_steps += 1
        self.meta_steps += 1

    @torch.no_grad()
    def drain_meta_window(self) -> dict:
        """What the meta step saw since the last call, per mask dimension ``i``, and empties the window:
        ``g<i>`` the mean meta-gradient (positive pushes ``omega_i`` down), ``gsd<i>`` its standard deviation
        over the window's steps, ``agree<i>`` the share of steps whose sign agrees with that mean, ``travel<i>``
        how far logit ``i`` has moved from its start; ``meta_steps`` in the window, ``meta_steps_total``, and
        ``allowed_travel``: ``mask_lr`` times all meta steps so far, how far Adam moves a logit whose
        gradient keeps its sign and size (a step can reach 3.16x ``mask_lr`` when the size jumps; empty for
        SGD). Empty dict without a mask or before the window's first meta step."""
        if self.mask is None or self._window_sums is None:
            return {}
        n = self._window_steps
        total, squares, positive = self._window_sums
        mean = total / n
        sd = (squares / n - mean ** 2).clamp_min(0).sqrt()
        agree = torch.where(mean > 0, positive / n, torch.where(mean < 0, 1 - positive / n, torch.zeros_like(mean)))
        travel = (self.mask.logits.detach().double() - self.mask.init_logit).abs()
        self._window_sums, self._window_steps = None, 0
        row = {"meta_steps": n, "meta_steps_total": self.meta_steps,
               "allowed_travel": self.cfg.mask_lr * self.meta_steps if self.cfg.mask_optimizer == "adam" else float("nan")}
        for name, values in (("g", mean), ("gsd", sd), ("agree", agree), ("travel", travel)):
            row.update({f"{name}{i}": float(v) for i, v in enumerate(values)})
        return row

    @torch.no_grad()
    def mask_summary(self) -> dict:
        """min / mean / max of omega and how many weights are below half the largest."""
        if self.mask is None:
            return {}
        w = self.mask.weights()
        return {"mask_min": w.min().item(), "mask_mean": w.mean().item(), "mask_max": w.max().item(),
                "mask_below_half_max": int((w < 0.5 * w.max()).sum())}
