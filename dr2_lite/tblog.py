"""Optional TensorBoard logging (``train --tensorboard``; the ``tensorboard`` extra): the scalars of
``train.csv`` and ``eval.csv`` again, under ``RUN/tensorboard/``. The CSVs stay the source of truth (every
reader of this package reads them); TensorBoard is for watching a run while it trains.

Each numeric column of a row becomes the scalar ``train/<column>`` or ``eval/<column>`` at the row's
``env_step``; the identity columns (agent, variant, task, seed, budget) and the step counters are left
out. A resumed run writes the rows after its checkpoint again, so TensorBoard can show two points at one
step where the CSV, truncated on resume, has one.
"""
from __future__ import annotations

import numbers
from pathlib import Path

from .config import ConfigError

SKIP = {"agent", "variant", "task", "seed", "budget", "env_step"}
EXTRA = "pip install 'dr2_lite[tensorboard]' (or: pip install tensorboard)"


def require_tensorboard():
    """torch's ``SummaryWriter``, or a one-line :class:`ConfigError` saying how to install what it needs."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # torch's writer needs the tensorboard package
        raise ConfigError(f"--tensorboard needs the tensorboard package: {EXTRA}") from None
    return SummaryWriter


class TensorBoardLog:
    """A ``SummaryWriter`` in ``out/tensorboard``; :meth:`mirror` gives the row sink of one CSV."""

    def __init__(self, out: str | Path):
        self.writer = require_tensorboard()(log_dir=str(Path(out) / "tensorboard"))

    def mirror(self, prefix: str):
        """A function that writes one CSV row's numbers as ``prefix/<column>`` scalars at its ``env_step``."""
        def write(row: dict) -> None:
            step = int(row["env_step"])
            for key, value in row.items():
                if key not in SKIP and isinstance(value, numbers.Real) and not isinstance(value, bool):
                    self.writer.add_scalar(f"{prefix}/{key}", float(value), step)
            self.writer.flush()
        return write

    def close(self) -> None:
        self.writer.close()
