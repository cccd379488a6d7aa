"""The notebook user's entry points, exported at the top level: ``dr2.train(...)`` and ``dr2.load_run(path)``.

    import dr2_lite as dr2
    run = dr2.train(agent="sac", task="cartpole_swingup-states+noise8", variant="dr2", budget="ci")
    run.eval                      # eval.csv as a DataFrame; run.train, run.mask likewise
    agent = run.agent()           # the trained agent, from the checkpoint (or an exported policy.pt)
    dr2.plots.learning_curves(run.eval)

Both are thin: :func:`dr2_lite.loop.train_loop` is the one training loop, :mod:`dr2_lite.results` reads the CSVs,
:mod:`dr2_lite.ship` and :mod:`dr2_lite.pretrained` rebuild agents.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from .config import ConfigError, TrainConfig
from .results import read_csv, read_json, run_finished
from .loop import train_loop
from .resolve import check_config

POLICY_FILE = "policy.pt"


@dataclass
class Run:
    """One run folder, read: its :class:`TrainConfig`, ``config.json`` as written (``record``: the agent and
    DR2 settings in force, the code and machine), its logs, and whether it finished."""

    path: Path
    config: TrainConfig
    record: dict
    eval: pd.DataFrame
    train: pd.DataFrame
    mask: pd.DataFrame | None
    finished: bool

    def agent(self):
        """The trained agent in eval mode: from the run's last checkpoint, else from a ``policy.pt`` exported
        into the folder (:func:`dr2_lite.pretrained.export_policy`); FileNotFoundError if it has neither."""
        from .checkpoint import checkpoint_dir

        if checkpoint_dir(self.path) is not None:
            from .ship import checkpoint_agent

            return checkpoint_agent(self.path, self.config.resolved())
        if (self.path / POLICY_FILE).is_file():
            from .pretrained import load_policy

            return load_policy(self.path / POLICY_FILE)
        raise FileNotFoundError(f"{self.path} has no checkpoint/ and no {POLICY_FILE}: its logs are all there is "
                                f"(a committed copy under data/results keeps no weights)")

    def __repr__(self) -> str:
        c = self.config
        last = f"last eval {self.eval['episode_return'].iloc[-1]:.1f} at {int(self.eval['env_step'].iloc[-1])} " \
               f"env steps" if len(self.eval) else "no evaluation yet"
        return (f"Run({str(self.path)!r}: {c.agent}/{c.variant} on {c.task}, seed {c.seed}, budget {c.budget}; "
                f"{last}; {'finished' if self.finished else 'not finished'})")


def default_out(config: TrainConfig) -> Path:
    """Where a run goes when no folder is given (``train`` from Python and the CLI alike):
    ``runs/AGENT-VARIANT/TASK/seedN``."""
    return Path("runs") / f"{config.agent}-{config.variant}" / config.task / f"seed{config.seed}"


def read_run_config(path: str | Path) -> tuple[TrainConfig, dict]:
    """``(TrainConfig, config.json as written)`` of the run folder ``path``, the config checked as a command's
    would be (every field of its type and in its range). FileNotFoundError without ``config.json``; a
    :class:`ConfigError` naming the file when it does not parse or is not a valid run config."""
    path = Path(path)
    record = read_json(path / "config.json")
    if record is None:
        raise FileNotFoundError(f"{path / 'config.json'} does not exist; is {path} a run folder?")
    if not isinstance(record, dict) or not isinstance(record.get("config"), dict):
        raise ConfigError(f"{path / 'config.json'} is not a run's config (no 'config' block)")
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    try:
        config = TrainConfig.from_dict({k: v for k, v in record["config"].items() if k in fields})
        check_config(config)
    except (ValueError, TypeError) as err:  # ConfigError, an unknown agent or task: all mean a broken record
        raise ConfigError(f"{path / 'config.json'} is not a valid run config ({err})") from None
    return config, record


def load_run(path: str | Path) -> Run:
    """Read the run folder ``path`` (one that :func:`train` or ``python -m dr2_lite train`` wrote).

    A folder without ``config.json`` is a FileNotFoundError, one whose ``config.json`` is not a valid run
    config (a field of the wrong type, out of its range) a :class:`ConfigError` naming the file
    (:func:`read_run_config`); logs not written yet are empty DataFrames; ``mask`` is None for a run
    without a mask."""
    path = Path(path)
    config, record = read_run_config(path)

    def log(name: str) -> pd.DataFrame:
        return read_csv(path / f"{name}.csv") if (path / f"{name}.csv").exists() else pd.DataFrame()

    mask = log("mask")
    return Run(path, config, record, log("eval"), log("train"), mask if len(mask) else None, run_finished(path))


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
