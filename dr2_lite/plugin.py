"""The DR2 plug-in: what any pixel agent adds to become "agent + DR2".

An agent with an encoder, a representation ``h`` that its policy/critic read, and an RL loss adds DR2
in four lines (see ``agents/sac.py``)::

    h_masked = self.dr2.masked(h)                      # Eq. 3, omega frozen: the policy/critic read this
    loss = rl_loss + self.dr2.rr_loss(h, h_target_view) # Eq. 4: L_RL + beta * L_RR on theta
    ...optimiser step on theta...
    self.dr2.meta_step(rl_loss_fn, params)              # Eq. 5-6: omega from L_RL only

The mask is never trained by ``L_RR``: ``masked`` uses detached weights, the RR loss does not read the
mask, and only ``meta_step`` (driven by ``L_RL``) moves them.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from torch import nn

from .config import typed_overrides
from .mask import META_MODES, DimensionalMask, mask_meta_grad
from .redundancy import cross_correlation, mean_abs_offdiag, rr_terms_from_c

META_SCOPES = ("head", "all")
VARIANTS = {
    "base": None,
    "dr2": dict(use_rr=True, use_mask=True),
    "dr2_no_rr": dict(use_rr=False, use_mask=True),
    "dr2_no_mask": dict(use_rr=True, use_mask=False),
}


@dataclass
class DR2Config:
    """DR2 hyper-parameters. The paper gives none of their values; each default says where it is from."""

    use_rr: bool = True
    """Add the redundancy-reduction loss (Eq. 1). False gives the paper's "DR2 w/o RR" ablation."""
    use_mask: bool = True
    """Learn the dimensional mask (Eq. 3, 5-6). False gives "DR2 w/o dimensional mask"."""
    beta_rr: float = 0.1
    """beta of Eq. 4. Paper silent; our choice, so that beta * L_RR starts near the critic loss' scale."""
    lambda_offdiag: float | None = None
    """lambda of Eq. 1. None means 1/D (D = projector width): the 1/D scaling of Barlow Twins' lambda."""
    center: bool = False
    """Centre embeddings before Eq. 2. False follows the paper's Eq. 2; Barlow Twins/MetaMask centre."""
    proj_hidden: int = 256
    """Hidden width of the projector MLP producing z^A / z^B. Paper silent; small for CPU."""
    proj_dim: int = 50
    """Projector output width D. Paper silent; equal to the 50-d representation of the SAC line."""
    target_tau: float = 0.05
    """EMA rate of the target projector. PlayVirtual's tau for its target projection (0.05)."""
    mask_lr: float = 1e-3
    """Adam learning rate of the mask logits. MetaMask uses SGD(1e-3, momentum 0.9); we use Adam like every other part."""
    meta_lr: float = 1e-3
    """l_theta of Eq. 6 (trial step size). MetaMask uses the model's learning rate; ours is 1e-3."""
    meta_every: int = 1
    """Run the meta step every k updates. 1 is the paper (every update); larger amortises its cost."""
    meta_mode: str = "second_order"
    """'second_order' (exact, the paper), 'first_order', or 'finite_difference' (MetaMask's DARTS)."""
    fd_eps: float = 0.01
    """Finite-difference step r = fd_eps / ||v|| for meta_mode='finite_difference' (DARTS, MetaMask)."""
    meta_scope: str = "head"
    """Which of theta the trial step (Eq. 6) moves. 'all': every weight before the RL loss (encoder
    convs included; the paper's theta_E). 'head': everything after the conv stack (trunk, LayerNorm,
    critic), reading this update's conv features as constants: ~5x cheaper on CPU, our default."""
    meta_batch: int | None = None
    """Evaluate the meta objective on the first ``meta_batch`` samples of the batch (None: all)."""

    def __post_init__(self):
        if self.meta_mode not in META_MODES:
            raise ValueError(f"meta_mode must be one of {', '.join(META_MODES)}, got {self.meta_mode!r}")
        if self.meta_scope not in META_SCOPES:
            raise ValueError(f"meta_scope must be one of {', '.join(META_SCOPES)}, got {self.meta_scope!r}")
        if self.meta_batch is not None and self.meta_batch < 2:
            raise ValueError(f"meta_batch must be >= 2 or None, got {self.meta_batch}")
        if self.meta_every < 1:
            raise ValueError(f"meta_every must be >= 1, got {self.meta_every}")
        for name in ("beta_rr", "mask_lr", "meta_lr", "fd_eps", "target_tau"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @classmethod
    def for_variant(cls, variant: str, **overrides) -> DR2Config | None:
        """The config of a named variant (``base`` gives None), with field overrides (converted to the
        fields' types, :func:`dr2_lite.config.typed_overrides`)."""
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; choose one of {', '.join(VARIANTS)}")
        switches = VARIANTS[variant]
        return None if switches is None else cls(**{**typed_overrides(cls, overrides), **switches})


class Projector(nn.Module):
    """Online projector ``g``: representation ``h (B, F)`` -> ``z (B, D)``; Linear-LayerNorm-ReLU-Linear."""

    def __init__(self, in_dim: int, hidden: int, out_dim: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, hidden), nn.LayerNorm(hidden), nn.ReLU(),
                                 nn.Linear(hidden, out_dim))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.net(h)


class DR2(nn.Module):
    """Redundancy reduction (Eq. 1-2, 4) and the meta-learned dimensional mask (Eq. 3, 5-6) for one agent.

    ``feature_dim`` is the width of the representation the agent's policy and critic read; the mask
    has one weight per such dimension. Built from a :class:`DR2Config`.
    """

    def __init__(self, feature_dim: int, cfg: DR2Config):
        super().__init__()
        self.cfg = cfg
        self.mask = DimensionalMask(feature_dim) if cfg.use_mask else None
        self.projector = self.target_projector = None
        if cfg.use_rr:
            self.projector = Projector(feature_dim, cfg.proj_hidden, cfg.proj_dim)
            self.target_projector = copy.deepcopy(self.projector).requires_grad_(False)
        self.lambda_offdiag = cfg.lambda_offdiag if cfg.lambda_offdiag is not None else 1.0 / cfg.proj_dim
        self.mask_optimizer = torch.optim.Adam(self.mask.parameters(), lr=cfg.mask_lr) if self.mask else None
        self.updates = 0

    # ---- Eq. 3, with omega frozen (the regular theta step) ----
    def masked(self, h: torch.Tensor) -> torch.Tensor:
        """``h * omega`` with ``omega`` detached (Eq. 3 inside Eq. 4); ``h`` unchanged without a mask."""
        return h if self.mask is None else h * self.mask.weights().detach()

    def mask_weights(self, logits: torch.Tensor) -> torch.Tensor:
        """``omega`` as a function of the logits handed to a functional RL loss by :meth:`meta_step`."""
        return self.mask.weights(logits)

    def theta_parameters(self) -> list[nn.Parameter]:
        """Parameters trained with theta (the online projector); give them to the agent's optimiser."""
        return [] if self.projector is None else list(self.projector.parameters())

    # ---- Eq. 1-2, the beta * L_RR part of Eq. 4 ----
    def rr_loss(self, h_online: torch.Tensor, h_target: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """``beta * L_RR`` between ``z^A = projector(h_online)`` and ``z^B = target_projector(h_target)``.

        ``h_online: (B, F)`` is the online encoder's representation of one augmented view (with
        gradient), ``h_target: (B, F)`` the target encoder's of another view. Returns the weighted loss
        (0 without RR) and a dict of floats for logging.
        """
        if self.projector is None:
            return h_online.new_zeros(()), {}
        z_a = self.projector(h_online)
        with torch.no_grad():
            z_b = self.target_projector(h_target)
        c = cross_correlation(z_a, z_b, center=self.cfg.center)
        invariance, redundancy = rr_terms_from_c(c)
        rr = invariance + self.lambda_offdiag * redundancy
        logs = {"rr_loss": rr.item(), "rr_invariance": invariance.item(), "rr_redundancy": redundancy.item(),
                "rr_mean_abs_offdiag": mean_abs_offdiag(c.detach()).item()}
        return self.cfg.beta_rr * rr, logs

    @torch.no_grad()
    def update_target(self) -> None:
        """EMA step of the target projector (call with the agent's other target updates)."""
        if self.projector is not None:
            tau = self.cfg.target_tau
            for p, tp in zip(self.projector.parameters(), self.target_projector.parameters()):
                tp.lerp_(p, tau)

    # ---- Eq. 5-6 ----
    def meta_step(self, loss_fn, params: dict[str, torch.Tensor]) -> dict:
        """One mask update from the RL loss only (Eq. 5-6), every ``meta_every`` calls.

        ``loss_fn(params, logits)`` must evaluate the agent's RL loss at weights ``params`` with mask
        weights ``self.mask_weights(logits)``. Returns logging floats (empty when skipped).
        """
        if self.mask is None:
            return {}
        self.updates += 1
        if (self.updates - 1) % self.cfg.meta_every:
            return {}
        grad = mask_meta_grad(loss_fn, params, self.mask.logits, self.cfg.meta_lr,
                              mode=self.cfg.meta_mode, fd_eps=self.cfg.fd_eps)
        self.mask_optimizer.zero_grad(set_to_none=True)
        self.mask.logits.grad = grad
        self.mask_optimizer.step()
        return {"meta_grad_norm": grad.norm().item(), **self.mask_summary()}

    @torch.no_grad()
    def mask_summary(self) -> dict:
        """min / mean / max of omega and how many weights are below half the largest."""
        if self.mask is None:
            return {}
        w = self.mask.weights()
        return {"mask_min": w.min().item(), "mask_mean": w.mean().item(), "mask_max": w.max().item(),
                "mask_below_half_max": int((w < 0.5 * w.max()).sum())}
