"""DR2's settings: :class:`DR2Config` (every hyper-parameter, its range and where its default is from) and the
named variants (:data:`VARIANTS`: ``dr2`` and the paper's two ablations). The plug-in that runs them is
:mod:`dr2_lite.plugin`, which re-exports both.
"""
from __future__ import annotations

from dataclasses import dataclass

from .mask import META_MODES
from .overrides import typed_overrides
from .ranges import ConfigError, bounded, check_fields, one_of

META_SCOPES = ("head", "all")
MASK_OPTIMIZERS = ("adam", "sgd")
BETA_MODES = ("auto", "absolute", "relative")
VARIANTS = {
    "base": None,
    "dr2": dict(use_rr=True, use_mask=True),
    "dr2_no_rr": dict(use_rr=False, use_mask=True),
    "dr2_no_mask": dict(use_rr=True, use_mask=False),
}


@dataclass
class DR2Config:
    """DR2 hyper-parameters. The paper gives none of their values; each default says where it is from and,
    where one was made, which measurement kept it (all listed in ``docs/implementation-details.md``).
    Each field's valid values are declared beside it (:mod:`dr2_lite.ranges`) and checked when it is built."""

    use_rr: bool = True
    """Add the redundancy-reduction loss (Eq. 1). False gives the paper's "DR2 w/o RR" ablation."""
    use_mask: bool = True
    """Learn the dimensional mask (Eq. 3, 5-6). False gives "DR2 w/o dimensional mask"."""
    beta_rr: float = bounded(0.1, ge=0)
    """beta of Eq. 4. Paper silent; our choice, so that beta * L_RR starts near the critic loss' scale. On
    the Atari base ``drq_eps`` it drowns the Huber TD loss and 0.01 helps two of three games
    (``data/results/atari_beta_rr``, one seed): no single value fits every base (issue 55). Under the
    relative beta (the default, ``beta_mode``) it is only the first update's weight."""
    beta_mode: str = one_of("auto", BETA_MODES)
    """``absolute``: the RR term is ``beta_rr * L_RR`` (Eq. 4 as written). ``relative``: its weight is set on
    the fly so that the norm of the RR term's gradient at the representation ``h`` is ``rr_share`` times
    that of every other term's (L_RL and the base's own loss), from running averages of both norms over
    past updates (``rr_share_momentum``); ``beta_rr`` is then only the weight of the first update.
    ``auto`` (the default) is resolved when the config is built: ``relative`` where there is an RR term,
    ``absolute`` where there is none (``use_rr=False``, ``dr2_no_rr``); ``config.json`` records the result.
    Relative is the default since issue 55's measurement (``data/results/relative_beta_small``,
    ``docs/implementation-details.md``); every run before it was absolute."""
    rr_share: float = bounded(0.03, gt=0)
    """``beta_mode="relative"`` only: the RR gradient's norm at ``h`` as a share of the other terms'. 0.03 is
    what the absolute ``beta_rr`` 0.1 gives on ``sac`` (median of the calibration run, issue 55 step 0), so
    that every base weighs RR as ``sac`` did at 0.1."""
    rr_share_momentum: float = bounded(0.99, ge=0, lt=1)
    """``beta_mode="relative"`` only: the running averages' momentum (0.99: about the last 100 updates)."""
    lambda_offdiag: float | None = bounded(None, ge=0)
    """lambda of Eq. 1. None means 1/D (D = projector width): the 1/D scaling of Barlow Twins' lambda."""
    center: bool = False
    """Centre embeddings before Eq. 2. False follows the paper's Eq. 2 (the agents train uncentred); Barlow
    Twins/MetaMask centre, as notebook 03's toy does to show what an uncentred C sees."""
    proj_hidden: int = bounded(256, ge=1)
    """Hidden width of the projector MLP producing z^A / z^B. Paper silent; small for CPU."""
    proj_dim: int = bounded(50, ge=1)
    """Projector output width D. Paper silent; equal to the 50-d representation of the SAC line."""
    target_tau: float = bounded(0.05, ge=0, le=1)
    """EMA rate of the target projector. PlayVirtual's tau for its target projection (0.05)."""
    mask_lr: float = bounded(1e-3, ge=0)
    """Learning rate of the mask logits. MetaMask uses SGD(1e-3, momentum 0.9); our default is Adam at 1e-3,
    kept after ``data/results/mask_design`` found no design that beats it on the lab."""
    mask_optimizer: str = one_of("adam", MASK_OPTIMIZERS)
    """``adam`` (moves each logit by about ``mask_lr`` per step whatever the meta-gradient's size) or
    ``sgd`` (SGD with momentum ``mask_momentum``, MetaMask's: steps in proportion to the meta-gradient)."""
    mask_momentum: float = bounded(0.9, ge=0, le=1)
    """Momentum of ``mask_optimizer="sgd"`` (MetaMask 0.9)."""
    mask_scale: float = bounded(1.0, gt=0)
    """``omega = mask_scale * sigmoid(logits)``, logits from 0: 1 starts every weight at 0.5 (MetaMask's
    sigmoid mask; the masked features are half the base's at the start), 2 starts them at 1 (the
    features equal the base's; a weight may rise to 2). 1 kept after ``data/results/mask_design``."""
    meta_lr: float = bounded(1e-3, ge=0)
    """l_theta of Eq. 6 (trial step size). MetaMask uses the model's learning rate; ours is 1e-3, which on the
    lab is already the size of the critic's Adam step (``data/results/trial_step``)."""
    meta_every: int = bounded(1, ge=1)
    """Run the meta step every k updates. 1 is the paper (every update); larger amortises its cost."""
    meta_mode: str = one_of("second_order", META_MODES)
    """'second_order' (exact, the paper), 'first_order', or 'finite_difference' (MetaMask's DARTS). On trained
    agents first-order points against the exact meta-gradient (median cosine -0.48 pixel, -0.96 lab) and
    finite differences come within 2 % of it (``data/results/meta_modes``)."""
    fd_eps: float = bounded(0.01, gt=0)
    """Finite-difference step r = fd_eps / ||v|| for meta_mode='finite_difference' (DARTS, MetaMask)."""
    meta_scope: str = one_of("head", META_SCOPES)
    """Which of theta the trial step (Eq. 6) moves. 'all': every weight before the RL loss (encoder
    convs included; the paper's theta_E). 'head': everything after the conv stack (trunk, LayerNorm,
    critic), reading this update's conv features as constants: a DR2 update costs 1.43 base updates against
    3.2 with 'all' (``docs/implementation-details.md``, ``docs/performance.md``), our default."""
    meta_batch: int | None = bounded(None, ge=2)
    """Evaluate the meta objective on the first ``meta_batch`` samples of the batch (None: all)."""

    def __post_init__(self):
        if self.beta_mode == "auto":  # a bad use_rr is named by check_fields below
            self.beta_mode = "absolute" if self.use_rr is False else "relative"
        check_fields(self)
        if self.beta_mode == "relative" and not self.use_rr:
            raise ConfigError("DR2Config.beta_mode='relative' scales the RR loss, and this variant has none "
                              "(use_rr=False, dr2_no_rr): use beta_mode='absolute'")

    @classmethod
    def for_variant(cls, variant: str, **overrides) -> DR2Config | None:
        """The config of a named variant (``base`` gives None), with field overrides (converted to the
        fields' types, :func:`dr2_lite.overrides.typed_overrides`)."""
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; choose one of {', '.join(VARIANTS)}")
        switches = VARIANTS[variant]
        return None if switches is None else cls(**{**typed_overrides(cls, overrides), **switches})
