"""Results as data: the long-format CSVs a run writes, and loading them back.

Every run folder holds ``config.json``, ``train.csv`` (one row per training episode) and ``eval.csv``
(one row per evaluation: ``agent,variant,task,seed,env_step,episode_return,...``), and
``status.json`` once it finished. ``env_step`` always counts environment steps (agent steps x action
repeat).

Reading results back, from the bottom up: :func:`list_runs` (one row per run folder, finished or
not), :func:`load_results` (every evaluation, or training episode, of every run, long format; the one
loader: :func:`load_run` reads one folder's CSV), :func:`final_returns` (one
row per run), :func:`final_score_table` (mean and std over seeds), :func:`format_score_table` (the
``mean±std`` layout of the paper's Table 2) and :func:`compare_with_paper` (ours beside the paper's
numbers). Ground floor; the only module of ours it reads is :mod:`dr2_lite.paper`, itself ground
floor and pure data, for the Human/Random scores of the HNS and the paper's tables.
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
#: (agent, variant) here -> the paper's method name. Plain SAC (and any other pair) has no
#: counterpart in the paper's tables.
PAPER_METHODS = {("playvirtual", "dr2"): "DR2", ("playvirtual", "base"): "PlayVirtual",
                 ("curl", "base"): "CURL"}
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
LOG_KINDS = ("eval", "train")
LOG_ROWS = {"eval": "evaluation", "train": "training episode"}


def load_results(paths, kind: str = "eval") -> pd.DataFrame:
    """Every row of every run's ``eval.csv`` (``kind="eval"``, the default) or ``train.csv``
    (``kind="train"``) under ``paths``, as one long DataFrame: the one loader of run folders.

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


def final_returns(df: pd.DataFrame, step: int | None = None) -> pd.DataFrame:
    """One row per run: its last evaluation, or the one at ``env_step == step``.

    ``df``: long format as from :func:`load_results` (runs told apart by ``run_dir`` when present,
    else by ``RUN_KEY``). Adds ``normalized`` (:func:`normalized_score`) and, for Atari games,
    ``hns``. With ``step``, runs that were never evaluated there are left out.
    """
    key = ["run_dir"] if "run_dir" in df.columns else [k for k in RUN_KEY if k in df.columns]
    if step is None:
        last = df.loc[df.groupby(key, sort=False)["env_step"].idxmax()]
    else:
        last = df[df["env_step"] == step]
        if last.empty:
            raise ValueError(f"no evaluation at env_step {step}; evaluated at {sorted(df['env_step'].unique())}")
    last = last.assign(normalized=normalized_score(last["episode_return"], last["task"]))
    atari = last["task"].map(is_atari)
    if atari.any():
        last["hns"] = last["normalized"].where(atari)
    return last.sort_values(RUN_KEY).reset_index(drop=True)


def final_score_table(df: pd.DataFrame, step: int | None = None) -> pd.DataFrame:
    """Final evaluation return per (agent, variant, task, budget, env_step): mean and std over seeds.

    ``df``: long format (:func:`load_results`). Each run contributes its last evaluation (or the
    one at ``step``). Runs that stopped at different env steps land in separate rows, so a number is
    never an average over different training lengths. Columns ``agent, variant, task, budget,
    env_step, seeds`` (count), ``runs`` (more than ``seeds`` when two run folders repeat a seed),
    ``seed_list``, ``mean``, ``std`` (sample std, NaN for one seed),
    ``finished`` (how many of those runs finished, when ``df`` says), and for Atari games
    ``hns_mean, hns_std``.
    """
    last = final_returns(df, step)
    group = ["agent", "variant", "task", "budget", "env_step"]
    aggs = dict(seeds=("seed", "nunique"), runs=("seed", "size"), seed_list=("seed", lambda s: ",".join(map(str, sorted(s)))),
                mean=("episode_return", "mean"), std=("episode_return", "std"))
    if "finished" in last.columns:
        aggs.update(finished=("finished", "sum"))
    if "hns" in last.columns:
        aggs.update(hns_mean=("hns", "mean"), hns_std=("hns", "std"))
    table = last.groupby(group, sort=True).agg(**aggs).reset_index()
    table["env_step"] = table["env_step"].astype(int)
    return table


def score_gap(base, other) -> tuple[float, float]:
    """``other``'s final score minus ``base``'s, and two standard errors of that difference.

    ``base``, ``other``: rows (or mappings) with ``score`` (mean evaluation return), ``score_std`` and
    ``eval_episodes`` (how many games the mean is over), as in ``comparison.csv``. The standard error
    treats the two evaluations as independent: ``sqrt(std_b^2 / n_b + std_o^2 / n_o)``. A gap inside
    the two standard errors means this evaluation does not tell the runs apart; it says nothing of
    seeds, which the evaluation's games do not sample.
    """
    gap = float(other["score"]) - float(base["score"])
    se = (float(base["score_std"]) ** 2 / float(base["eval_episodes"])
          + float(other["score_std"]) ** 2 / float(other["eval_episodes"])) ** 0.5
    return gap, 2 * se


def rr_share_by_block(run_dir: str | Path, block: int) -> tuple[float, pd.Series] | None:
    """``beta * L_RR / L_RL`` of a DR2 run per ``block`` env steps of its training log, with ``beta``.

    Each block's ratio is of the block's mean losses (``rr_loss``, ``rl_loss`` columns of
    ``train.csv``); ``beta`` is ``dr2_config.beta_rr`` of the run's ``config.json``. The ratio is how
    much larger the RR term of Eq. 4 is than the RL loss the encoder also learns from. Returns None
    for a run without a DR2 config or without both loss columns (a base run).
    """
    run_dir = Path(run_dir)
    dr2_config = read_json(run_dir / "config.json", default={}).get("dr2_config")
    train = read_csv(run_dir / "train.csv")
    if not dr2_config or not {"rr_loss", "rl_loss"} <= set(train.columns):
        return None
    beta = dr2_config["beta_rr"]
    blocks = train.groupby(train["env_step"] // block)
    return beta, beta * blocks["rr_loss"].mean() / blocks["rl_loss"].mean()


def method_label(agent, variant) -> str:
    """How a method is named in our tables: ``agent+variant`` (``playvirtual+dr2``)."""
    return f"{agent}+{variant}"


def _cell(mean, std, digits) -> str:
    if pd.isna(mean):
        return ""
    return f"{mean:.{digits}f}" + (" (1 seed)" if pd.isna(std) else f"±{std:.{digits}f}")


def format_score_table(table: pd.DataFrame, value: str = "mean", digits: int = 0) -> pd.DataFrame:
    """``mean±std`` strings, tasks as rows and methods as columns, like the paper's Table 2.

    ``table``: from :func:`final_score_table`. ``value="hns"`` shows ``hns_mean±hns_std`` (Atari).
    Methods are ``agent+variant``, with ``[budget]`` when the table holds several budgets. Where a
    method has rows at several env steps for one task (unfinished seeds) the furthest one is shown,
    and every cell ends in ``@ N env steps`` whenever the cells shown are not all at one env step.
    A single seed shows ``mean (1 seed)``; an absent (task, method) is ``""``.
    """
    mean_col, std_col = ("mean", "std") if value == "mean" else (f"{value}_mean", f"{value}_std")
    t = table.sort_values("env_step").copy()
    several_budgets = t["budget"].nunique() > 1
    t["method"] = [method_label(a, v) + (f" [{b}]" if several_budgets else "")
                   for a, v, b in zip(t["agent"], t["variant"], t["budget"])]
    t = t.drop_duplicates(["task", "method"], keep="last")
    steps_differ = t["env_step"].nunique() > 1
    t["cell"] = [_cell(m, s, digits) + (f" @ {e:,} env steps" if steps_differ and not pd.isna(m) else "")
                 for m, s, e in zip(t[mean_col], t[std_col], t["env_step"])]
    wide = t.pivot(index="task", columns="method", values="cell").fillna("")
    wide.columns.name = None
    return wide


def paper_counterpart(agent: str, variant: str) -> str | None:
    """The paper's name for our (agent, variant), e.g. ``("playvirtual", "dr2") -> "DR2"``; None if
    the paper reports no such method (plain SAC, our ablations)."""
    return PAPER_METHODS.get((agent, variant))


def compare_with_paper(table: pd.DataFrame) -> pd.DataFrame:
    """Ours beside the paper, long format: one ``here`` and one ``paper`` row per matched cell.

    ``table``: from :func:`final_score_table`. A row of ours is matched when its method has a paper
    counterpart (:data:`PAPER_METHODS`) and the paper has that task: DMC tasks against Table 2's
    DMC-500k when ours ran >= 500k env steps, else DMC-100k; Atari games against Table 1 (100k agent
steps = 400k env steps at frame skip 4; Table 1 prints no std). Columns
    ``task, method`` (the paper's name), ``source`` (``here``/``paper``), ``mean, std, env_step``
    (the paper's benchmark steps on its rows), ``seeds``, ``benchmark``, ``agent, variant, budget``.
    The env steps differ whenever ours ran shorter than the paper: read them, never assume them.
    """
    dmc, atari = paper.paper_table("dmc"), paper.paper_table("atari100k")
    rows = []
    for r in table.itertuples(index=False):
        name = paper_counterpart(r.agent, r.variant)
        if name is None:
            continue
        if is_atari(r.task):
            cell = atari[(atari.game == r.task) & (atari.method == name)]
            bench, steps = "atari100k", 400_000  # 100k agent steps x frame skip 4, counted as env steps
            p_mean, p_std = (cell.score.iloc[0], np.nan) if len(cell) else (None, None)
        else:
            bench, steps = ("dmc500k", 500_000) if r.env_step >= 500_000 else ("dmc100k", 100_000)
            cell = dmc[(dmc.benchmark == bench) & (dmc.task == r.task) & (dmc.method == name)]
            p_mean, p_std = (cell["mean"].iloc[0], cell["std"].iloc[0]) if len(cell) else (None, None)
        if p_mean is None:
            continue
        common = dict(task=r.task, method=name, benchmark=bench, agent=r.agent, variant=r.variant, budget=r.budget)
        rows.append(dict(common, source="here", mean=r.mean, std=r.std, env_step=int(r.env_step), seeds=r.seeds))
        rows.append(dict(common, source="paper", mean=float(p_mean), std=float(p_std), env_step=steps, seeds=np.nan))
    cols = ["task", "method", "source", "mean", "std", "env_step", "seeds", "benchmark", "agent", "variant", "budget"]
    # A method whose runs end at two env steps has two rows of ours, but one paper number to match.
    return pd.DataFrame(rows, columns=cols).drop_duplicates(ignore_index=True)
