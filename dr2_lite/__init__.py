"""dr2_lite: DR2 (Dimensional Rational Representation) for pixel-based RL, small enough to read.

Use it as ``import dr2_lite as dr2``. From the ground up:

- ``redundancy``: the cross-correlation (Eq. 2) and redundancy-reduction loss (Eq. 1);
- ``mask``: the dimensional mask (Eq. 3), trial weights (Eq. 6) and the meta-gradient (Eq. 5);
- ``plugin``: ``DR2Config`` / ``DR2`` / ``MetaObjective``, what an agent adds to become agent + DR2 (Eq. 4 then Eq. 5);
- ``envs``, ``replay``, ``augment``, ``nets``: the pixel-RL pipeline; ``agents``: the agents;
- ``resolve``: a run's configuration, resolved in one place; ``loop``: the one training loop; ``cli``:
  ``python -m dr2_lite``;
- ``paper``: the paper's Tables 1-3 (from ``data/paper/``) and the human-normalised score.

For notebooks, at the top level: ``dr2.train(...)`` trains one run and returns it read back,
``dr2.load_run(path)`` reads a run folder (config, logs, the agent), ``dr2.plots`` draws,
``dr2.report`` writes the report, ``dr2.compare`` sets a variant against its base seed by seed,
``dr2.power`` says how many seeds (and CPU-hours) a comparison would take and ``dr2.committed`` tabulates
the committed comparisons (all five imported on first use). Importing the package registers every
task with Gymnasium (``gymnasium.make("dr2_lite/cartpole_swingup-v0")``, ``dr2_lite/envs.py``).
"""
import importlib

from .version import __version__

from . import envs, paper  # envs: registers the Gymnasium ids
from .run_reader import Run, load_run
from .api import train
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
    "Run", "load_run", "train", "envs", "plots", "report", "compare", "power", "committed",
]
# matplotlib, seaborn and scipy load when first used, not on ``import dr2_lite``
_LAZY = ("plots", "report", "compare", "power", "committed")


def __getattr__(name: str):
    if name in _LAZY:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
