"""What a DR2-vs-base comparison would take, before spending the compute: paired seeds and CPU-hours.

    python -m dr2_lite power --agent sac --task cartpole_swingup --effect 40 (--sd 39.5 | --spread-from RUNS)
    python -m dr2_lite power --paper [--out DIR]

The seeds an effect needs at a power follow from the spread of the per-seed differences (given, or measured
in run folders with :mod:`dr2_lite.compare`); their cost, from the committed runs' measured wall times.
``--paper`` asks the same of the paper's own DR2-vs-base gaps (Tables 2 and 3).

Layer: above ``compare``, ``stats`` and ``paper``; the CLI calls it. Notebook 10 reads it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from . import stats
from .compare import RESULTS_DIR, compare, override_label, run_scores
from .results import read_json, run_dirs, run_finished, run_wall_time


def committed_wall_times(agent: str, task: str, budget: str, variants=("base", "dr2"),
                         root: str | Path | None = None) -> pd.DataFrame:
    """Measured wall time of every finished committed run of ``agent`` on ``task`` at ``budget`` (one row per
    run: ``variant, seed, cpu, threads, hours, run_dir``) under ``root`` (default: the checkout's
    ``data/results``); empty where none is committed (an installed package has no ``data/results``)."""
    root = Path(RESULTS_DIR if root is None else root)
    rows = []
    if root.is_dir():
        for d in run_dirs(root):
            doc = read_json(d / "config.json", {}, strict=False)
            cfg = doc.get("config") or {}
            if ((cfg.get("agent"), cfg.get("task"), cfg.get("budget")) != (agent, task, budget)
                    or cfg.get("variant") not in variants or override_label(doc) or not run_finished(d)):
                continue
            try:
                hours = run_wall_time(d)["total_s"] / 3600
            except (FileNotFoundError, KeyError, ValueError):
                continue
            rows.append({"variant": cfg["variant"], "seed": cfg.get("seed"),
                         "cpu": (doc.get("provenance") or {}).get("cpu", "unknown CPU"),
                         "threads": cfg.get("threads"), "hours": hours, "run_dir": str(d)})
    return pd.DataFrame(rows, columns=["variant", "seed", "cpu", "threads", "hours", "run_dir"])


def plan_comparison(agent: str, task: str, budget: str, effect: float, sd: float, other: str = "dr2",
                    power: float = 0.8, cpu: str | None = None, root: str | Path | None = None) -> str:
    """What detecting ``effect`` between ``agent+base`` and ``agent+other`` on ``task`` at ``budget`` takes:
    the paired seeds at ``power`` given the spread ``sd`` of the per-seed differences, and their cost in
    CPU-hours from the committed runs' measured wall times (those of CPU kind ``cpu`` where there are some)."""
    n = stats.seeds_needed(effect, sd, power)
    lines = [f"{agent} vs {agent}+{other} on {task} at {budget}: detecting a mean difference of {effect:g} "
             f"with per-seed differences of sd {sd:g} (standardised {effect / sd:.2f}) at {power:.0%} power, "
             f"two-sided alpha 0.05, takes {n} paired seeds ({n} runs of each)."]
    walls = committed_wall_times(agent, task, budget, ("base", other), root)
    if walls.empty:
        lines.append(f"No committed {budget} run of {agent} on {task} to cost it from: time one run first "
                     "(`python -m dr2_lite bench` gives update speeds).")
        return "\n".join(lines)
    mine = walls[walls["cpu"] == cpu] if cpu is not None and (walls["cpu"] == cpu).any() else walls
    per = mine.groupby("variant")["hours"].agg(["mean", "count"])
    if len(per) < 2:
        lines.append(f"Committed wall times cover {', '.join(per.index)} only: no cost for a pair.")
        return "\n".join(lines)
    pair = float(per["mean"].sum())
    kinds = ", ".join(sorted(mine["cpu"].unique()))
    lines.append(f"Cost: a pair is {pair:.1f} h of one-thread wall time on {kinds} (mean of "
                 + ", ".join(f"{int(c)} committed {v} run(s) at {m:.2f} h" for v, (m, c) in per.iterrows())
                 + f"), so {n} pairs are about {n * pair:.0f} run-hours: {n * pair / 2:.0f} h on a 2-core machine "
                 "running two one-thread runs at a time (wall times of runs that shared the cores, as these did).")
    return "\n".join(lines)


def spread_from(paths, other: str = "dr2", metric: str = "final") -> tuple[float, int]:
    """The standard deviation of the per-seed ``other - base`` differences in finished runs under ``paths``
    (one agent and task), with the number of pairs it rests on."""
    scores = run_scores(paths, metric)
    table = compare(scores)
    rows = table[table["other"].str.endswith(f"+{other}")]
    if rows.empty or rows["n"].max() < 2:
        raise ValueError(f"no two seeds of base and {other} to measure a spread from under "
                         f"{', '.join(map(str, np.atleast_1d(paths)))}")
    if len(rows) > 1:
        raise ValueError("the runs hold several agents or tasks; point --spread-from at one: "
                         + ", ".join(f"{r.agent} on {r.task}" for r in rows.itertuples()))
    return float(rows["sd"].iloc[0]), int(rows["n"].iloc[0])


#: The paper runs five seeds per task (§5.1, "we run five random seeds and report the mean and standard
#: deviation").
PAPER_SEEDS = 5
#: Each paper table with a DR2-vs-base pairing and a spread: (file, the column naming the half, its base).
PAPER_COMPARISONS = (("dmc", "benchmark", "dmc100k", "PlayVirtual"), ("dmc", "benchmark", "dmc500k", "PlayVirtual"),
                     ("dmcgb", "setting", "video_easy", "SVEA"), ("dmcgb", "setting", "video_hard", "SVEA"))


def paper_power_table(power: float = 0.8, alpha: float = 0.05) -> pd.DataFrame:
    """Seeds per arm the paper's own DR2-vs-base gaps need, at their stated standard deviations.

    One row per task of Table 2 (DR2 vs PlayVirtual, DMC-100k and -500k) and Table 3 (DR2 vs SVEA, video
    easy/hard): ``table, setting, task, base, base_mean, base_std, dr2_mean, dr2_std, gap, pooled_sd``
    (``sqrt((s_base^2 + s_dr2^2) / 2)``), ``seeds_per_arm`` (two-sample two-sided t test at ``power`` and
    ``alpha``: the paper's runs are independent arms with a mean and a std over seeds, not pairs) and
    ``power_at_5`` (the power its five seeds per arm had). Table 1 (Atari-100k) prints one score per game and
    no spread, so no seed count follows from it. A gap of 0 needs infinitely many seeds (``seeds_per_arm``
    is then NaN)."""
    from .paper import paper_table

    rows = []
    for name, column, half, base in PAPER_COMPARISONS:
        cells = paper_table(name)
        cells = cells[cells[column] == half]
        for task, r in cells.groupby("task", sort=False):
            r = r.set_index("method")
            if not {base, "DR2"} <= set(r.index):
                continue
            b, d = r.loc[base], r.loc["DR2"]
            gap, sd = float(d["mean"] - b["mean"]), float(np.sqrt((b["std"] ** 2 + d["std"] ** 2) / 2))
            n = stats.seeds_needed(abs(gap), sd, power, alpha, paired=False) if gap else np.nan
            rows.append({"table": "Table 2" if name == "dmc" else "Table 3", "setting": half, "task": task,
                         "base": base, "base_mean": float(b["mean"]), "base_std": float(b["std"]),
                         "dr2_mean": float(d["mean"]), "dr2_std": float(d["std"]), "gap": gap, "pooled_sd": sd,
                         "seeds_per_arm": n,
                         "power_at_5": stats.two_sample_power(abs(gap), sd, PAPER_SEEDS, alpha) if gap else alpha})
    return pd.DataFrame(rows)


def paper_power_reading(table: pd.DataFrame, power: float = 0.8) -> str:
    """:func:`paper_power_table` as a table a reader can scan, then how many rows five seeds could separate."""
    lines = [f"The paper's DR2-vs-base gaps, and the seeds per arm each needs at {power:.0%} power (two-sided two-sample "
             f"t test, alpha 0.05, pooled sd of the two stated stds; the paper ran {PAPER_SEEDS} seeds per task):",
             f"{'table':8} {'setting':11} {'task':18} {'base':12} {'gap':>6} {'pooled sd':>9} {'seeds/arm':>9} "
             f"{'power at 5':>10}"]
    for r in table.itertuples(index=False):
        need = "-" if np.isnan(r.seeds_per_arm) else f"{int(r.seeds_per_arm)}"
        lines.append(f"{r.table:8} {r.setting:11} {r.task:18} {r.base:12} {r.gap:>+6.0f} {r.pooled_sd:>9.1f} "
                     f"{need:>9} {r.power_at_5:>10.2f}")
    for setting, group in table.groupby("setting", sort=False):
        enough = int((group["seeds_per_arm"] <= PAPER_SEEDS).sum())
        lines.append(f"{setting}: {enough} of {len(group)} gaps are detectable at {power:.0%} power with "
                     f"{PAPER_SEEDS} seeds per arm (median seeds needed {group['seeds_per_arm'].median():.0f}).")
    return "\n".join(lines)
