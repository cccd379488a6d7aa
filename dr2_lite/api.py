"""The notebook user's entry points, exported at the top level: ``dr2.train(...)`` and ``dr2.load_run(path)``.

    import dr2_lite as dr2
    run = dr2.train(agent="sac", task="cartpole_swingup-states+noise8", variant="dr2", budget="ci")
    run.eval                      # eval.csv as a DataFrame; run.train, run.mask likewise
    agent = run.agent()           # the trained agent, from the checkpoint (or an exported policy.pt)
    dr2.plots.learning_curves(run.eval)

Both are thin: :func:`dr2_lite.loop.train_loop` is the one training loop, :mod:`dr2_lite.run_reader` reads a run
folder back (``load_run``, ``Run``) with :mod:`dr2_lite.results` for the CSVs, :mod:`dr2_lite.ship` and
:mod:`dr2_lite.pretrained` rebuild agents.
"""
from __future__ import annotations

from pathlib import Path

from .config import TrainConfig
from .loop import train_loop
from .resolve import check_config
from .run_reader import Run, load_run


def default_out(config: TrainConfig) -> Path:
    """Where a run goes when no folder is given (``train`` from Python and the CLI alike):
    ``runs/AGENT-VARIANT/TASK/seedN``."""
    return Path("runs") / f"{config.agent}-{config.variant}" / config.task / f"seed{config.seed}"


def train(config: TrainConfig | None = None, out: str | Path | None = None, progress: bool = True,
          tensorboard: bool = False, **fields) -> Run:
    """Train (or resume, or skip if finished) one run and return it read back (:func:`load_run`).

    Give a :class:`TrainConfig`, or its fields as keywords (``agent="sac", task=..., variant="dr2", seed=1,
    budget="ci", dr2_args={"beta": 1.0}``), not both. ``out`` defaults to the CLI's
    ``runs/AGENT-VARIANT/TASK/seedN``. ``tensorboard``: also log for TensorBoard (:mod:`dr2_lite.tblog`).
    Bad settings raise :class:`dr2_lite.ConfigError` before anything is built.
    """
    if config is not None and fields:
        raise TypeError(f"give a TrainConfig or its fields as keywords, not both (got {', '.join(sorted(fields))})")
    config = check_config(config if config is not None else TrainConfig.from_dict(fields))
    out = Path(out) if out is not None else default_out(config)
    train_loop(config, out, progress=progress, tensorboard=tensorboard)
    return load_run(out)
