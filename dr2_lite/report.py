"""``python -m dr2_lite report RUNS_DIR --out report/``: a reproduction report from whatever has run.

:func:`write_report` reads every run folder under ``RUNS_DIR`` and writes ``report.md`` with PNG
figures and the CSVs behind every table (``final_scores.csv``, ``paper_vs_here.csv``,
``aggregates.csv``). Every number of ours stands beside its budget and env steps; the paper's numbers
stand beside ours only where the method has a counterpart (:data:`dr2_lite.tables.PAPER_METHODS`),
with both step counts spelled out. It works on partial results and says what is missing:
unfinished runs (no ``status.json``), seeds that one method has and another lacks, tasks a method
never ran. Sits above ``results``, ``stats`` and ``plots``; the CLI wires :func:`add_parser` and
:func:`main`.
"""
from __future__ import annotations

import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from . import plots, results, stats, tables

STEP_NOTE = ("Env steps are environment (simulator) steps = agent steps x action repeat, the unit of "
             "DMC-100k; the paper's DMC numbers are at 100,000 (DMC-100k) or 500,000 (DMC-500k) env steps.")


def _md_table(df: pd.DataFrame) -> str:
    """``df`` as a GitHub markdown table (index dropped)."""
    head = "| " + " | ".join(map(str, df.columns)) + " |"
    rule = "|" + "---|" * len(df.columns)
    body = ["| " + " | ".join("" if pd.isna(v) else str(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join([head, rule, *body])


def _pm(mean, std, digits=1) -> str:
    return f"{mean:.{digits}f}" + ("" if pd.isna(std) else f" ± {std:.{digits}f}")


def _rel(run_dir: str, root: Path) -> str:
    try:
        return str(Path(run_dir).relative_to(root.resolve()))
    except ValueError:
        return run_dir


def _steps(n) -> str:
    return "?" if n is None or pd.isna(n) else f"{int(n):,}"


def missing_runs(runs: pd.DataFrame) -> list[str]:
    """What a partial runs tree lacks, one sentence each, from :func:`dr2_lite.results.list_runs`.

    Per budget, every method (agent+variant) is expected on every task seen with every seed seen;
    also lists seeds run twice (two folders, one identity), unfinished runs (no finished
    ``status.json``) and runs with no evaluation yet.
    """
    lines = []
    for budget, b in runs.groupby("budget", sort=True):
        seeds, tasks = sorted(b["seed"].unique()), sorted(b["task"].unique())
        for (agent, variant), m in b.groupby(["agent", "variant"], sort=True):
            name = tables.method_label(agent, variant)
            for task in tasks:
                have = set(m.loc[m["task"] == task, "seed"])
                if not have:
                    lines.append(f"{name} never ran {task} (budget {budget}).")
                elif set(seeds) - have:
                    lines.append(f"{name} on {task} (budget {budget}): {len(have)} of {len(seeds)} seeds; "
                                 f"missing seed(s) {', '.join(map(str, sorted(set(seeds) - have)))}.")
    for key, g in runs.groupby(results.RUN_KEY, sort=True):
        if len(g) > 1:
            agent, variant, task, budget, seed = key
            lines.append(f"{tables.method_label(agent, variant)} on {task} (budget {budget}) seed {seed} has "
                         f"{len(g)} run folders ({', '.join(g['run_dir'])}); all are counted.")
    for r in runs.itertuples(index=False):
        if r.evals == 0:
            lines.append(f"{r.run_dir}: unfinished, no evaluation yet ({_steps(r.env_steps)} env steps planned).")
        elif not r.finished:
            lines.append(f"{r.run_dir}: unfinished (no status.json); last evaluation at "
                         f"{int(r.last_env_step):,} of {_steps(r.env_steps)} planned env steps.")
    return lines


def _scores_section(table: pd.DataFrame) -> list[str]:
    t = pd.DataFrame({
        "method": [tables.method_label(a, v) for a, v in zip(table["agent"], table["variant"])],
        "task": table["task"], "budget": table["budget"],
        "final return (mean ± std over seeds)": [
            f"{_pm(m, s)} at {e:,} env steps ({b}, {n} seed{'s' * (n != 1)}" + (f", {k} runs)" if k != n else ")")
            for m, s, e, b, n, k in zip(table["mean"], table["std"], table["env_step"], table["budget"],
                                        table["seeds"], table["runs"])]})
    if "finished" in table.columns:
        t["finished"] = [f"{int(f)} of {k}" for f, k in zip(table["finished"], table["runs"])]
    if "hns_mean" in table.columns:
        t["HNS"] = [("" if pd.isna(m) else _pm(m, s, 3)) for m, s in zip(table["hns_mean"], table["hns_std"])]
    wide = tables.format_score_table(table).reset_index()
    return ["## Final scores here", "",
            "Each run's last evaluation (mean of its evaluation episodes), then mean ± sample std over seeds. "
            "Runs that stopped at different env steps are separate rows.", "", _md_table(t), "",
            "The same in the layout of the paper's Table 2 (rows tasks, columns methods):", "",
            _md_table(wide), ""]


def _paper_section(table: pd.DataFrame, out: Path) -> list[str]:
    comp = tables.compare_with_paper(table)
    comp.to_csv(out / "paper_vs_here.csv", index=False)
    lines = ["## Paper vs here", ""]
    methods = sorted({(a, v) for a, v in zip(table["agent"], table["variant"])})
    for agent, variant in methods:
        name = tables.paper_counterpart(agent, variant)
        label = tables.method_label(agent, variant)
        if name is None:
            lines.append(f"- {label}: no counterpart in the paper's tables (the paper reports DR2 on "
                         "PlayVirtual, and its baselines; not this agent/variant), so no paper number beside it.")
        else:
            ran = set(table.loc[(table.agent == agent) & (table.variant == variant), "task"])
            matched = set(comp.loc[(comp.agent == agent) & (comp.variant == variant), "task"])
            extra = f"; not in the paper for {', '.join(sorted(ran - matched))}" if ran - matched else ""
            lines.append(f"- {label} is the paper's {name}{extra}.")
    lines.append("")
    if comp.empty:
        return lines + ["No run here has a paper counterpart yet.", ""]
    rows = []
    for (task, method, agent, variant, budget), g in comp.groupby(["task", "method", "agent", "variant", "budget"],
                                                                  sort=True):
        for h in g[g.source == "here"].itertuples(index=False):
            p = g[g.source == "paper"].iloc[0]
            note = (f"ours at {h.env_step:,} env steps vs paper at {p.env_step:,}" if h.env_step != p.env_step
                    else f"both at {h.env_step:,} env steps")
            rows.append({"task": task, "paper method": method, "ours": tables.method_label(agent, variant),
                         "ours (mean ± std)": f"{_pm(h.mean, h.std)} ({budget}, {int(h.seeds)} seeds)",
                         "paper (mean ± std)": f"{_pm(p['mean'], p['std'], 0)} ({p['benchmark']})", "steps": note})
    fig, _ = plots.paper_vs_here(comp, title="final return: here vs the paper")
    fig.savefig(out / "paper_vs_here.png", dpi=120)
    plt.close(fig)
    return lines + [_md_table(pd.DataFrame(rows)), "", "![paper vs here](paper_vs_here.png)", ""]


def _steps_list(steps) -> str:
    """``[16000, 40000]`` -> ``"16,000 and 40,000"``."""
    words = [f"{int(e):,}" for e in sorted(steps)]
    return ", ".join(words[:-1]) + " and " + words[-1] if len(words) > 1 else words[0]


def _aggregates_section(runs_df: pd.DataFrame, out: Path, reps: int, seed: int) -> list[str]:
    lines = ["## Aggregates over tasks (rliable)", "",
             "IQM, mean, median and optimality gap (gamma = 1) of normalised final scores (DMC: return / "
             "1000; Atari: human-normalised score) over finished runs, with 95% stratified-bootstrap "
             f"percentile intervals ({reps} replicates, seed {seed}). Only runs that end at the same env step "
             "are aggregated together. Methods with fewer than 2 finished seeds on every task, or missing a "
             "task, are left out.", ""]
    finished = runs_df[runs_df["finished"]]
    if finished.empty:
        return lines + ["No finished run yet.", ""]
    final = tables.final_returns(finished)
    final["method"] = [tables.method_label(a, v) for a, v in zip(final["agent"], final["variant"])]
    rows = []
    for budget, b in final.groupby("budget", sort=True):
        several = b["env_step"].nunique() > 1
        if several:  # a run stopped early (or run shorter) would drag an average over longer ones
            lines += [f"Runs of budget {budget} end at {_steps_list(b['env_step'].unique())} env steps; "
                      "aggregated separately.", ""]
        for step, g in b.groupby("env_step", sort=True):
            rows += _aggregate_group(g, budget, int(step), several, out, reps, seed, lines)
    if rows:
        agg = pd.DataFrame(rows)
        agg.to_csv(out / "aggregates.csv", index=False)
        shown = agg.assign(**{"value [95% CI]": [f"{v:.3f} [{lo:.3f}, {hi:.3f}]" for v, lo, hi in
                                                 zip(agg["value"], agg["ci_low"], agg["ci_high"])]})
        lines += [_md_table(shown[["budget", "method", "metric", "value [95% CI]", "runs", "tasks", "env_steps"]]), ""]
    return lines


def _aggregate_group(g: pd.DataFrame, budget: str, step: int, several: bool, out: Path, reps: int, seed: int,
                     lines: list[str]) -> list[dict]:
    """Aggregates of one budget's final returns ``g``, all at env step ``step``: rows of ``aggregates.csv``;
    appends its figure and sentence to ``lines``."""
    where = f"Budget {budget}" + (f" at {step:,} env steps" if several else "")
    seeds = g.groupby(["method", "task"])["seed"].nunique()
    ok = [m for m in sorted(g["method"].unique()) if seeds[m].min() >= 2]
    if not ok:
        lines += [f"{where}: no method has >= 2 finished seeds on every task; no aggregates.", ""]
        return []
    few = sorted(set(g["method"]) - set(ok))
    tasks = sorted(set.intersection(*(set(g.loc[g["method"] == m, "task"]) for m in ok)))
    dropped = sorted(set(g.loc[g["method"].isin(ok), "task"]) - set(tasks))
    sub = g[g["method"].isin(ok) & g["task"].isin(tasks)]
    matrices = stats.score_matrix(sub, method_cols="method", score_col="normalized", drop_incomplete=True,
                                  tasks=tasks)
    points, intervals = stats.interval_estimates(matrices, reps=reps, seed=seed)
    rows = [{"budget": budget, "method": m, "metric": metric, "value": points[m][k],
             "ci_low": intervals[m][0, k], "ci_high": intervals[m][1, k], "runs": matrices[m].shape[0],
             "tasks": len(tasks), "env_steps": step}
            for m in matrices for k, metric in enumerate(stats.METRIC_NAMES)]
    name = f"aggregates_{budget}_{step}" if several else f"aggregates_{budget}"
    fig, _ = plots.aggregate_intervals(points, intervals, stats.METRIC_NAMES,
                                       xlabel=f"normalised score, budget {budget} at {step:,} env steps")
    fig.savefig(out / f"{name}.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    taus = np.linspace(0.0, max(1.0, float(sub["normalized"].max())), 41)
    profiles, bands = stats.performance_profile(matrices, taus, reps=reps, seed=seed)
    fig, _ = plots.performance_profiles(profiles, taus, bands,
                                        xlabel=rf"normalised score $\tau$, budget {budget} at {step:,} env steps")
    profile_name = name.replace("aggregates", "profiles", 1)
    fig.savefig(out / f"{profile_name}.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    lines += [f"Budget {budget}, {len(tasks)} task(s) ({', '.join(tasks)}) at {step:,} env steps"
              + (f"; left out task(s) not run by every method: {', '.join(dropped)}" if dropped else "")
              + (f"; left out with fewer than 2 finished seeds on a task: {', '.join(few)}" if few else "")
              + ".", "", f"![aggregates {budget}]({name}.png)", "",
              "Performance profiles (fraction of runs x tasks scoring above each threshold, 95% bootstrap "
              "band): a curve above another at every threshold is better everywhere, not just on average.", "",
              f"![profiles {budget}]({profile_name}.png)", ""]
    return rows


def _curves_section(df: pd.DataFrame, out: Path) -> list[str]:
    several = df["budget"].nunique() > 1
    d = df.assign(method=[tables.method_label(a, v) + (f" [{b}]" if several else "")
                          for a, v, b in zip(df["agent"], df["variant"], df["budget"])])
    lines = ["## Learning curves", "", "Mean over seeds, band = range over seeds.", ""]
    for task, g in d.groupby("task", sort=True):
        fig, _ = plots.learning_curves(g, hue="method", title=task)
        fig.savefig(out / f"learning_curves_{task}.png", dpi=120)
        plt.close(fig)
        lines += [f"![{task}](learning_curves_{task}.png)", ""]
    return lines


def _paired_section(root: Path, out: Path) -> list[str]:
    """DR2 (and its ablations) against the base, paired by seed (``dr2_lite.compare``), with the seeds the
    spread seen would need; ``paired.csv``."""
    from . import compare

    lines = ["## DR2 against its base, seed by seed", "",
             "Each variant minus its base per seed at the final evaluation, the mean with a 95 % t interval over "
             "the seeds both ran (and a bootstrap beside it), the sign count, and the seeds that spread would need "
             "to detect the difference seen at 80 % power. One seed gives a difference and no comparison.", ""]
    try:
        table = compare.compare(compare.run_scores(root))
    except (ValueError, FileNotFoundError) as err:
        return lines + [f"No comparison: {err}.", ""]
    table.to_csv(out / "paired.csv", index=False)
    return lines + ["```", compare.reading(table), "```", ""]


def readable_runs(root: Path) -> list[Path]:
    """The run folders under ``root`` whose ``config.json`` (if any) is a valid run config
    (:func:`dr2_lite.run_reader.read_run_config`); each broken one is skipped with one line on stderr naming it."""
    from .run_reader import read_run_config

    keep, runs = [], results.run_dirs(root)
    if not runs:
        return [root]  # no run folder at all: results says so, naming the tree
    for run in runs:
        if (run / "config.json").exists():
            try:
                read_run_config(run)
            except ValueError as err:
                print(f"skipped: {err}", file=sys.stderr)
                continue
        keep.append(run)
    if not keep:
        raise FileNotFoundError(f"no readable run folder under {root} (each skipped line above says why)")
    return keep


def write_report(runs_dir, out_dir, reps: int = 2000, seed: int = 0) -> Path:
    """Write ``out_dir/report.md`` (plus PNGs and CSVs) about every run under ``runs_dir``; return its path.

    ``reps``/``seed``: bootstrap replicates and seed of the aggregate intervals. Raises
    FileNotFoundError when ``runs_dir`` holds no run folder or no evaluation.
    """
    if reps < 1:  # the bootstrap of no replicate has no interval
        raise ValueError(f"--reps must be at least 1, got {reps}")
    root, out = Path(runs_dir), Path(out_dir)
    readable = readable_runs(root)  # a broken run (a config.json of the wrong type) is skipped, named
    runs = results.list_runs(readable)
    df = results.load_results(readable)
    out.mkdir(parents=True, exist_ok=True)
    runs = runs.assign(run_dir=[_rel(r, root) for r in runs["run_dir"]])
    table = tables.final_score_table(df)
    table.to_csv(out / "final_scores.csv", index=False)
    lines = ["# dr2_lite reproduction report", "",
             f"From `{root}`: {len(runs)} run folder(s), {int(runs['finished'].sum())} finished. {STEP_NOTE}", ""]
    lines += _scores_section(table)
    lines += _paper_section(table, out)
    lines += _aggregates_section(df, out, reps, seed)
    lines += _paired_section(readable, out)
    lines += _curves_section(df, out)
    missing = missing_runs(runs)
    lines += ["## What is missing", ""] + ([f"- {m}" for m in missing] or ["Nothing: every method ran every task "
                                                                          "with every seed, and every run finished."])
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def add_parser(subparsers):
    """Add the ``report`` subcommand (positional ``runs``, ``--out``) to an argparse ``subparsers``."""
    p = subparsers.add_parser("report", help="write report.md + figures from a runs tree (partial results are fine)")
    p.add_argument("runs", help="a run folder or a tree of them, e.g. runs/small")
    p.add_argument("--out", default="report", help="output folder (default: report)")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap replicates for the aggregate intervals")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    return p


def main(args) -> int:
    """Run the ``report`` subcommand on parsed ``args``; errors propagate for the CLI to print."""
    path = write_report(args.runs, args.out, reps=args.reps, seed=args.seed)
    print(f"wrote {path}")
    return 0
