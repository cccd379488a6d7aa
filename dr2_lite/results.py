"""Results as data: the long-format CSVs a run writes, and loading them back.

Every run folder holds ``config.json``, ``train.csv`` (one row per training episode) and ``eval.csv``
(one row per evaluation: ``agent,variant,task,seed,env_step,episode_return,...``), and
``status.json`` once it finished. ``env_step`` always counts environment steps (agent steps x action
repeat).

Reading results back, from the bottom up: :func:`list_runs` (one row per run folder, finished or
not), :func:`load_results` (every evaluation, or training episode, of every run, long format; the one
loader: :func:`load_run` reads one folder's CSV), :func:`normalized_score` (HNS for Atari, return /
1000 for DMC) and :func:`rr_share_by_block` (how large a DR2 run's RR term is beside its RL loss).
The tables built on these (one row per run, mean and std over seeds, ours beside the paper's) are
in :mod:`dr2_lite.tables`. Ground floor; the only module of ours it reads is :mod:`dr2_lite.paper`,
itself ground floor and pure data, for the Human/Random scores of the HNS.
"""
from __future__ import annotations

import csv
import io
import json
import os
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from . import paper


class CsvLog:
    """Append-only CSV whose rows survive interruption.

    Each row is flushed and fsynced. A new column (a loss that first appears later) rewrites the
    file atomically with the wider header. :meth:`truncate` drops torn rows and rows past a step,
    so a resumed run appends without duplicates. ``mirror``, if given, is called with every row once
    it is written (the optional TensorBoard log, :mod:`dr2_lite.tblog`).
    """

    def __init__(self, path: Path, mirror=None):
        self.path = Path(path)
        self.mirror = mirror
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

    def rows(self) -> list[dict]:
        """The file's complete rows (a torn last line left out), as dicts of strings."""
        return self._read()[1]

    def _rewrite(self, columns: list[str], rows: list[dict]) -> None:
        def write(tmp: Path) -> None:
            with open(tmp, "w", newline="") as f:
                writer = csv.DictWriter(f, columns, extrasaction="ignore")
                writer.writeheader()
                writer.writerows(rows)

        write_atomic(self.path, write)
        self.columns = columns

    def append(self, row: dict) -> None:
        new = [k for k in row if k not in self.columns]
        if new or not self.path.exists():
            self._rewrite(self.columns + new, self._read()[1])
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, self.columns, extrasaction="ignore").writerow(row)
            f.flush()
            os.fsync(f.fileno())
        if self.mirror is not None:
            self.mirror(row)

    def truncate(self, max_env_step: int) -> None:
        """Keep only complete rows with ``env_step <= max_env_step``."""
        if not self.path.exists():
            return
        columns, rows = self._read()
        keep = [r for r in rows if r.get("env_step", "") != "" and int(float(r["env_step"])) <= max_env_step]
        self._rewrite(columns, keep)


def read_csv(path: str | Path) -> pd.DataFrame:
    """A run's CSV as a DataFrame; an empty file (no row written yet) is an empty frame.

    The one reader of ``eval.csv``/``train.csv`` for every loader here and for ``sweep-status``, so
    that a file cut short before its header reads as "nothing yet" and a corrupt one is named."""
    path = Path(path)
    try:
        return pd.read_csv(path)
    except pd.errors.EmptyDataError:  # 0 bytes (or blank lines): the run was stopped before writing a row
        return pd.DataFrame()
    except (pd.errors.ParserError, UnicodeDecodeError) as err:
        reason = str(err).strip().splitlines()[-1] if str(err).strip() else type(err).__name__
        raise ValueError(f"{path} is not a readable CSV ({reason}); move it away or delete it") from None


def load_run(run_dir: str | Path, kind: str = "eval") -> pd.DataFrame:
    """``eval.csv`` (or ``train.csv``) of one run folder as a DataFrame (empty if no row yet)."""
    path = Path(run_dir) / f"{kind}.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist; is {run_dir} a run folder?")
    return read_csv(path)


def load_runs(root: str | Path, kind: str = "eval") -> pd.DataFrame:
    """Deprecated alias of :func:`load_results` (the one loader); kept so that old notebooks run."""
    warnings.warn("results.load_runs is deprecated; use results.load_results(paths, kind=...)",
                  DeprecationWarning, stacklevel=2)
    return load_results(root, kind)


def run_wall_time(run_dir: str | Path, upto_env_step: int | None = None) -> dict:
    """Measured wall-clock time of one run folder, from its CSVs: ``total_s`` (every training
    episode's ``wall_s``, which includes the evaluations run during it, plus the evaluation at step 0),
    ``eval_s`` (every evaluation's ``eval_s``), ``eval_fraction`` and ``updates``. A resumed run adds up
    the time of each of its pieces. Runs written before ``eval_s`` existed give NaN for the eval figures.

    ``upto_env_step``: count only the episodes and evaluations up to that env step, so that an unfinished
    run and a finished one can be compared over the same stretch (``env_steps`` is then where it stops).
    """
    train, evals = load_run(run_dir, "train"), load_run(run_dir, "eval")
    if upto_env_step is not None:
        train, evals = train[train["env_step"] <= upto_env_step], evals[evals["env_step"] <= upto_env_step]
        if train.empty:
            raise ValueError(f"{run_dir} has no training episode up to env step {upto_env_step}")
    has_eval_s = "eval_s" in evals and evals["eval_s"].notna().all()
    eval_s = float(evals["eval_s"].sum()) if has_eval_s else np.nan
    at_start = float(evals.loc[evals["env_step"] == 0, "eval_s"].sum()) if has_eval_s else 0.0
    total = float(train["wall_s"].sum()) + at_start
    return {"run_dir": str(run_dir), "env_steps": int(train["env_step"].max()), "updates": int(train["updates"].sum()),
            "total_s": round(total, 1), "eval_s": round(eval_s, 1), "eval_fraction": round(eval_s / total, 4)}


#: Columns that identify one run.
RUN_KEY = ["agent", "variant", "task", "budget", "seed"]
#: Episode return of a perfect DMC episode (1000 steps, reward <= 1 each): the scale of ``normalized``.
DMC_MAX_RETURN = 1000.0


def _as_paths(paths) -> list[Path]:
    return [Path(p) for p in ([paths] if isinstance(paths, (str, os.PathLike)) else paths)]


def _is_run_dir(d: Path) -> bool:
    return (d / "eval.csv").is_file() or "config" in read_json(d / "config.json", {}, strict=False)


def read_json(path: str | Path, default=None, strict: bool = True):
    """The JSON in ``path``, or ``default`` if there is no such file.

    ``strict`` (a sweep's ``sweep.json``/``jobs.json``, which are never guessed at: a corrupt one would
    lose the grid or the job ids) raises ``ValueError`` naming the file when it does not parse; otherwise
    (a run folder's ``config.json``/``status.json`` while looking for runs) an unreadable or non-object
    file gives ``default`` too."""
    path = Path(path)
    if not path.exists():  # also a path below a regular file (NotADirectoryError): the caller says what is wrong
        return default
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        if strict:
            raise ValueError(f"{path} is not valid JSON ({err}); restore it or move its folder away") from None
        return default
    return data if strict or isinstance(data, dict) else default


def write_atomic(path: str | Path, write):
    """Write ``path`` whole or not at all: ``write(tmp)`` fills a temporary file of this process's own
    beside it, which is fsynced and renamed over ``path``, so a reader sees the old file or the whole new
    one, never an empty or torn one, and two processes writing one file at once each rename a whole one.
    Returns what ``write`` returned; a write that fails leaves no temporary file behind."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        out = write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out


def write_json_atomic(path: str | Path, data) -> None:
    """Write ``data`` as JSON to ``path`` through :func:`write_atomic`."""
    write_atomic(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2)))


def run_finished(run_dir: str | Path) -> bool:
    """Whether the run in ``run_dir`` finished: its ``status.json`` parses and says ``finished``.

    The one test of "finished" for ``train``, ``sweep``, ``summarize`` and :func:`list_runs`: an empty
    or torn ``status.json`` (a crash while it was written) means unfinished, so the run resumes from
    its last checkpoint and writes it again."""
    return read_json(Path(run_dir) / "status.json", {}, strict=False).get("finished") is True


def run_dirs(paths) -> list[Path]:
    """Every run folder in ``paths`` (one folder, a tree, or a list of either), sorted, no repeats.

    A run folder holds ``eval.csv`` or a ``config.json`` written by the training loop.
    """
    found = set()
    for root in _as_paths(paths):
        if not root.exists():
            raise FileNotFoundError(f"{root} does not exist")
        candidates = [root] + [p.parent for name in ("eval.csv", "config.json") for p in root.rglob(name)]
        found |= {d.resolve() for d in candidates if d.is_dir() and _is_run_dir(d)}
    return sorted(found)


def list_runs(paths) -> pd.DataFrame:
    """One row per run folder under ``paths``: ``agent, variant, task, budget, seed, env_steps``
    (planned, from ``config.json``), ``finished`` (``status.json`` says so), ``last_env_step`` (of
    its last evaluation, NaN before the first), ``evals`` (rows of ``eval.csv``) and ``run_dir``."""
    rows = []
    for d in run_dirs(paths):
        cfg = read_json(d / "config.json", {}, strict=False).get("config", {})
        evals = read_csv(d / "eval.csv") if (d / "eval.csv").is_file() else pd.DataFrame()
        first = evals.iloc[0] if len(evals) else {}
        row = {k: cfg.get(k, first.get(k, None) if len(evals) else None) for k in RUN_KEY}
        row.update(env_steps=cfg.get("env_steps"),
                   finished=run_finished(d),
                   last_env_step=float(evals["env_step"].max()) if len(evals) else np.nan,
                   evals=len(evals), run_dir=str(d))
        rows.append(row)
    if not rows:
        raise FileNotFoundError(f"no run folder (eval.csv or config.json) under {', '.join(map(str, _as_paths(paths)))}")
    return pd.DataFrame(rows)


#: The per-run logs :func:`load_results` reads: evaluations and training episodes.
LOG_KINDS = ("eval", "train", "distraction_eval")
LOG_ROWS = {"eval": "evaluation", "train": "training episode",
            "distraction_eval": "evaluation under a distraction (`python -m dr2_lite evaluate RUN --distraction ...`)"}


def load_results(paths, kind: str = "eval") -> pd.DataFrame:
    """Every row of every run's ``eval.csv`` (``kind="eval"``, the default), ``train.csv``
    (``kind="train"``) or ``distraction_eval.csv`` (``kind="distraction_eval"``, ``generalization.py``)
    under ``paths``, as one long DataFrame: the one loader of run folders.

    ``paths``: a run folder, a tree of them, or a list of either. Columns: those of the CSV (for
    ``eval``: ``agent, variant, task, seed, env_step, episode_return, return_std, eval_episodes,
    budget``), the run's identity (``agent, variant, task, budget, seed``) filled in from
    ``config.json`` where the CSV lacks it, ``finished``, ``target_env_steps`` (planned length) and
    ``run_dir``. Raises FileNotFoundError when no run folder or no row is found, ValueError for an
    unknown ``kind`` or an unreadable CSV.
    """
    if kind not in LOG_KINDS:
        raise ValueError(f"unknown log kind {kind!r}; choose one of {', '.join(LOG_KINDS)}")
    runs = list_runs(paths)
    frames = []
    for run in runs.itertuples(index=False):
        if not (Path(run.run_dir) / f"{kind}.csv").is_file():
            continue
        rows = load_run(run.run_dir, kind)
        if rows.empty:
            continue
        for k in RUN_KEY:
            if k not in rows.columns:
                rows[k] = getattr(run, k)
        frames.append(rows.assign(finished=run.finished, target_env_steps=run.env_steps, run_dir=run.run_dir))
    if not frames:
        raise FileNotFoundError(f"{len(runs)} run folder(s) under {', '.join(map(str, _as_paths(paths)))} "
                                f"but no {LOG_ROWS[kind]} yet (every {kind}.csv is empty or absent)")
    df = pd.concat(frames, ignore_index=True)
    lead = [c for c in ("agent", "variant", "task", "seed", "env_step", "episode_return", "budget") if c in df.columns]
    return df[lead + [c for c in df.columns if c not in lead]]


def is_atari(task) -> bool:
    """Whether ``task`` names an Atari-100k game of the paper's Table 1 (``"Alien"``, ``"MsPacman"``)."""
    return task in set(paper.atari_games())


def normalized_score(returns, tasks) -> np.ndarray:
    """Scores on one scale for aggregates: HNS for Atari games (Table 1), return / 1000 for DMC.

    ``returns``, ``tasks``: equal-length sequences; returns a float array of the same length.
    """
    returns, tasks = np.asarray(returns, dtype=float), np.asarray(tasks, dtype=object)
    out = returns / DMC_MAX_RETURN
    for game in set(tasks) & set(paper.atari_games()):
        out[tasks == game] = paper.human_normalized_score(returns[tasks == game], game)
    return out


def rr_share_by_block(run_dir: str | Path, block: int,
                      train: pd.DataFrame | None = None) -> tuple[float, pd.Series] | None:
    """``beta * L_RR / L_RL`` of a DR2 run per ``block`` env steps of its training log, with ``beta``.

    Each block's ratio is of the block's mean losses (``rr_loss``, ``rl_loss`` columns of
    ``train.csv``); ``beta`` is ``dr2_config.beta_rr`` of the run's ``config.json``. With the relative
    beta (``beta_mode="relative"``) the weight changes over the run: each row's RR loss is then weighted
    by the weight it logged (``beta_rr`` of ``train.csv``, the row's mean over its updates) and ``beta``
    is that column's median. The ratio is how much larger the RR term of Eq. 4 is than the RL loss the
    encoder also learns from. ``train``: the run's ``train.csv`` when the caller has read it already.
    Returns None for a run without a DR2 config or without both loss columns (a base run); ValueError for
    a relative-beta log without the ``beta_rr`` column (its weights are unknown).
    """
    run_dir = Path(run_dir)
    dr2_config = read_json(run_dir / "config.json", default={}).get("dr2_config")
    train = read_csv(run_dir / "train.csv") if train is None else train
    if not dr2_config or not {"rr_loss", "rl_loss"} <= set(train.columns):
        return None
    if dr2_config.get("beta_mode", "absolute") == "relative":
        if "beta_rr" not in train.columns:
            raise ValueError(f"{run_dir} ran with beta_mode='relative' and its train.csv has no beta_rr column: "
                             "the RR term's weight per row is unknown")
        beta, weighted = float(train["beta_rr"].median()), train["beta_rr"] * train["rr_loss"]
    else:
        beta = dr2_config["beta_rr"]
        weighted = beta * train["rr_loss"]
    blocks = train["env_step"] // block
    return beta, weighted.groupby(blocks).mean() / train["rl_loss"].groupby(blocks).mean()


def grad_share(run_dir: str | Path, train: pd.DataFrame | None = None) -> dict | None:
    """How strongly a DR2 run's RR term reaches the representation ``h`` beside every other term, from its
    ``train.csv``: the median, quartiles and count over the logged rows (each an episode's, or an Atari
    life's, mean over its updates; rows before the first update have none) of ``grad_rr_share`` (the norm
    of ``beta * grad L_RR`` at ``h`` over that of the rest, ``DR2._watch_gradients``), the median
    ``grad_cos`` (their cosine) and ``beta_rr``. None for a run that logged no gradient share (a base run,
    a run without RR, or one from before the column existed)."""
    train = read_csv(Path(run_dir) / "train.csv") if train is None else train
    if "grad_rr_share" not in train.columns:
        return None
    rows = train[np.isfinite(train["grad_rr_share"].astype(float))]
    if rows.empty:
        return None
    share = rows["grad_rr_share"].astype(float)
    return {"median": float(share.median()), "q25": float(share.quantile(0.25)), "q75": float(share.quantile(0.75)),
            "rows": int(len(rows)), "cos_median": float(rows["grad_cos"].astype(float).median()),
            "beta_median": float(rows["beta_rr"].astype(float).median())}


#: A mean ``|C_ij|`` (i != j) over this means every dimension of the RR term's C points the same way over the
#: batch: there the RR gradient vanishes (a cosine is flat at 1), so the term does nothing.
SATURATED_OFFDIAG = 0.99


def agent_step_parts(train: pd.DataFrame, parts: int = 5) -> pd.Series:
    """Each row's part (0 to ``parts - 1``) of a run's agent steps: ``agent_step * parts // (last + 1)``, so
    the parts split ``0..last`` (the last row's ``agent_step``) into ``parts`` equal ranges."""
    return train["agent_step"] * parts // (int(train["agent_step"].max()) + 1)


def rr_saturation(run_dir: str | Path, parts: int = 5, train: pd.DataFrame | None = None) -> pd.DataFrame | None:
    """Whether a DR2 run's RR term was saturated, in ``parts`` parts of its agent steps (rows with
    ``updates > 0`` of its ``train.csv``; :func:`agent_step_parts`): per part its ``first`` agent step, the
    ``median`` of the logged ``rr_mean_abs_offdiag`` and ``saturated`` (that median over
    :data:`SATURATED_OFFDIAG`). None for a run that logged no RR loss (a base run, too short a run)."""
    train = read_csv(Path(run_dir) / "train.csv") if train is None else train
    if "rr_mean_abs_offdiag" not in train.columns:
        return None
    train = train[train["updates"] > 0]
    if train.empty:
        return None
    part = agent_step_parts(train, parts)
    out = pd.DataFrame({"first": train["agent_step"].groupby(part).min(),
                        "median": train["rr_mean_abs_offdiag"].astype(float).groupby(part).median()})
    return out.assign(saturated=out["median"] > SATURATED_OFFDIAG)


def one_significant_figure(x: float) -> float:
    """``x`` rounded to one significant figure (0.0437 -> 0.04, 1.6 -> 2.0): how the relative beta's
    ``rr_share`` is set from a calibration median (``data/results/relative_beta_small/README.md``)."""
    if not np.isfinite(x) or x <= 0:
        raise ValueError(f"a calibration share must be finite and positive, got {x!r}")
    return float(f"{x:.0e}")
