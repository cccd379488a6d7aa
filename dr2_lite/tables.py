"""Tables of final scores: one row per run, mean and std over seeds, and ours beside the paper's.

From the bottom up: :func:`final_returns` (one row per run: its last evaluation, with the
normalised score), :func:`final_score_table` (mean and std over seeds per method and task),
:func:`format_score_table` (the ``mean±std`` layout of the paper's Table 2) and
:func:`compare_with_paper` (ours beside the paper's numbers, matched through
:data:`PAPER_METHODS`). Each takes the long-format evaluations of
:func:`dr2_lite.results.load_results`. Reads :mod:`dr2_lite.results` (run keys, normalised
scores) and :mod:`dr2_lite.paper` (the paper's tables); nothing else of ours.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from . import paper
from .results import RUN_KEY, is_atari, normalized_score

#: (agent, variant) here -> the paper's method name. Plain SAC (and any other pair) has no
#: counterpart in the paper's tables.
PAPER_METHODS = {("playvirtual", "dr2"): "DR2", ("playvirtual", "base"): "PlayVirtual",
                 ("curl", "base"): "CURL"}


def final_returns(df: pd.DataFrame, step: int | None = None) -> pd.DataFrame:
    """One row per run: its last evaluation, or the one at ``env_step == step``.

    ``df``: long format as from :func:`dr2_lite.results.load_results` (runs told apart by
    ``run_dir`` when present, else by ``RUN_KEY``). Adds ``normalized``
    (:func:`dr2_lite.results.normalized_score`) and, for Atari games, ``hns``. With ``step``, runs that were never evaluated there are left out.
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

    ``df``: long format (:func:`dr2_lite.results.load_results`). Each run contributes its last
    evaluation (or the one at ``step``). Runs that stopped at different env steps land in separate
    rows, so a number is never an average over different training lengths. Columns ``agent, variant, task, budget,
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
