"""dr2_lite: DR2 (Dimensional Rational Representation) for pixel-based RL, small enough to read.

Use it as ``import dr2_lite as dr2``. From the ground up:

- ``redundancy``: the cross-correlation (Eq. 2) and redundancy-reduction loss (Eq. 1);
- ``mask``: the dimensional mask (Eq. 3), trial weights (Eq. 6) and the meta-gradient (Eq. 5);
- ``plugin``: ``DR2Config`` / ``DR2`` / ``MetaObjective``, what an agent adds to become agent + DR2 (Eq. 4 then Eq. 5);
- ``envs``, ``replay``, ``augment``, ``nets``: the pixel-RL pipeline; ``agents``: the agents;
- ``train``: the one training loop; ``cli``: ``python -m dr2_lite``;
- ``paper``: the paper's Tables 1-3 (from ``data/paper/``) and the human-normalised score.
"""
from .version import __version__

from . import paper
from .config import BUDGETS, ConfigError, TrainConfig, budget
from .mask import DimensionalMask, mask_meta_grad, trial_weights
from .plugin import DR2, VARIANTS, DR2Config, MetaObjective
from .paper import human_normalized_score, paper_table
from .redundancy import cross_correlation, mean_abs_offdiag, rr_loss, rr_terms

__all__ = [
    "__version__", "BUDGETS", "ConfigError", "TrainConfig", "budget",
    "DimensionalMask", "mask_meta_grad", "trial_weights",
    "DR2", "VARIANTS", "DR2Config", "MetaObjective",
    "cross_correlation", "mean_abs_offdiag", "rr_loss", "rr_terms",
    "paper", "human_normalized_score", "paper_table",
]
