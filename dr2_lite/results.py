"""Results as data: the long-format CSVs a run writes, and loading them back.

Every run folder holds ``config.json``, ``train.csv`` (one row per training episode) and ``eval.csv``
(one row per evaluation: ``agent,variant,task,seed,env_step,episode_return,...``). ``env_step``
always counts environment steps (agent steps x action repeat).
"""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import pandas as pd


class CsvLog:
    """Append-only CSV whose rows survive interruption.

    Each row is flushed and fsynced. A new column (a loss that first appears later) rewrites the
    file atomically with the wider header. :meth:`truncate` drops torn rows and rows past a step,
    so a resumed run appends without duplicates.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.columns: list[str] = []
        if self.path.exists():
            self.columns = self._read()[0]

    def _read(self) -> tuple[list[str], list[dict]]:
        text = self.path.read_text() if self.path.exists() else ""
        if not text.endswith("\n"):  # a torn last line
            text = text[: text.rfind("\n") + 1]
        reader = csv.reader(io.StringIO(text))
        rows = list(reader)
        if not rows:
            return [], []
        header, body = rows[0], rows[1:]
        return header, [dict(zip(header, r)) for r in body if len(r) == len(header)]

    def _rewrite(self, columns: list[str], rows: list[dict]) -> None:
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, columns, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        self.columns = columns

    def append(self, row: dict) -> None:
        new = [k for k in row if k not in self.columns]
        if new or not self.path.exists():
            self._rewrite(self.columns + new, self._read()[1])
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, self.columns, extrasaction="ignore").writerow(row)
            f.flush()
            os.fsync(f.fileno())

    def truncate(self, max_env_step: int) -> None:
        """Keep only complete rows with ``env_step <= max_env_step``."""
        if not self.path.exists():
            return
        columns, rows = self._read()
        keep = [r for r in rows if r.get("env_step", "") != "" and int(float(r["env_step"])) <= max_env_step]
        self._rewrite(columns, keep)


def load_run(run_dir: str | Path, kind: str = "eval") -> pd.DataFrame:
    """``eval.csv`` (or ``train.csv``) of one run folder as a DataFrame."""
    path = Path(run_dir) / f"{kind}.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist; is {run_dir} a run folder?")
    return pd.read_csv(path)


def load_runs(root: str | Path, kind: str = "eval") -> pd.DataFrame:
    """All run folders under ``root`` (any depth) concatenated into one long DataFrame."""
    frames = [load_run(p.parent, kind) for p in sorted(Path(root).rglob(f"{kind}.csv"))]
    if not frames:
        raise FileNotFoundError(f"no {kind}.csv under {root}")
    return pd.concat(frames, ignore_index=True)
