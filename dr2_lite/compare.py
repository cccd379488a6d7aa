"""DR2 against its base, seed by seed, from run folders: the answer with its interval, and what it would cost.

    python -m dr2_lite compare RUNS [RUNS ...] [--metric final|last3] [--effect X] [--out DIR]
    python -m dr2_lite compare --plan data/results/preregistered_cartpole_small/plan.json
    python -m dr2_lite power --agent sac --task cartpole_swingup --effect 40 (--sd 39.5 | --spread-from RUNS)

A *method* is an agent, a variant and any overrides its runs were trained with (``drq_eps+dr2`` or
``drq_eps+dr2[beta_rr=0.01]``). For every agent and task, each non-base method is compared with that agent's
``base`` on the seeds both ran (:func:`dr2_lite.stats.paired_comparison`): the per-seed differences, their mean
with a t and a bootstrap interval over seeds, the sign count, and the seeds an effect needs at 80 % power
from the spread of those differences. One seed in common gives a difference and the line "one seed: no
comparison across seeds", never a verdict. Seeds that only one method ran are named and left out.

A *plan* (a JSON file committed before its runs, as ``data/results/preregistered_cartpole_small/plan.json``)
fixes the grid, the config, the metric and the analysis in advance; ``compare --plan`` refuses, naming the
difference, when the runs do not match it, and otherwise writes what the plan said it would.

Layer: above ``results`` and ``stats`` (it reads run folders and computes); the CLI calls it. Notebook 10
reads it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from . import stats
from .results import load_results, read_json, run_dirs, run_finished, run_wall_time

#: How a run's score is read from its ``eval.csv``: the last evaluation, or the mean of the last three.
METRICS = {"final": "final evaluation return", "last3": "mean of the last three evaluations"}
#: Where the package's committed runs live (a checkout's ``data/results``), read for costs and spreads.
RESULTS_DIR = Path(__file__).resolve().parent.parent / "data" / "results"


class PlanMismatch(ValueError):
    """The runs found are not the grid or the config a plan fixed in advance."""


def _overrides(cfg: dict, which=("agent_args", "dr2_args")) -> str:
    pairs = {k: v for field in which for k, v in (cfg.get(field) or {}).items()}
    return ",".join(f"{k}={pairs[k]}" for k in sorted(pairs))


def run_scores(paths, metric: str = "final") -> pd.DataFrame:
    """One row per *finished* run under ``paths``: ``agent, variant, method, family, task, budget, seed,
    score, env_step, cpu, threads, run_dir``.

    ``metric="final"``: the last evaluation's mean return (``episode_return`` at the largest ``env_step``);
    ``"last3"``: the mean over the last three evaluations. ``method`` is ``agent+variant`` with the run's
    ``--set``/``--dr2-set`` overrides in brackets; ``family`` is the agent with its ``--set`` overrides only
    (``sac[bf16_convs=True]``): a method is compared with the base of its family. Unfinished runs are left out (a half-trained run is not a
    final score)."""
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; choose one of {', '.join(METRICS)}")
    evals = load_results(paths)
    evals = evals[evals["finished"]]
    rows = []
    for run_dir, group in evals.groupby("run_dir"):
        group = group.sort_values("env_step")
        doc = read_json(Path(run_dir) / "config.json", {}, strict=False)
        cfg, prov = doc.get("config") or {}, doc.get("provenance") or {}
        first = group.iloc[0]
        tail = group["episode_return"].iloc[-1:] if metric == "final" else group["episode_return"].iloc[-3:]
        method = f"{first['agent']}+{first['variant']}"
        extra, agent_extra = _overrides(cfg), _overrides(cfg, ("agent_args",))
        rows.append({"agent": first["agent"], "variant": first["variant"],
                     "method": f"{method}[{extra}]" if extra else method,
                     "family": f"{first['agent']}[{agent_extra}]" if agent_extra else first["agent"], "task": first["task"],
                     "budget": first["budget"], "seed": int(first["seed"]), "score": float(tail.mean()),
                     "env_step": int(group["env_step"].iloc[-1]), "cpu": prov.get("cpu", "unknown CPU"),
                     "threads": cfg.get("threads"), "run_dir": run_dir})
    if not rows:
        raise FileNotFoundError(f"no finished run under {', '.join(map(str, np.atleast_1d(paths)))}")
    return pd.DataFrame(rows)


def _duplicates(scores: pd.DataFrame) -> None:
    dup = scores[scores.duplicated(["method", "task", "seed"], keep=False)]
    if len(dup):
        first = dup.iloc[0]
        dirs = dup[(dup["method"] == first["method"]) & (dup["task"] == first["task"])
                   & (dup["seed"] == first["seed"])]["run_dir"]
        raise ValueError(f"{first['method']} on {first['task']} seed {first['seed']} was found twice "
                         f"({', '.join(dirs)}): compare one run per seed")


def compare(scores: pd.DataFrame, effect: float | None = None, power: float = 0.8, reps: int = 10_000,
            seed: int = 0) -> pd.DataFrame:
    """Each non-base method against the base of its family (its agent with the same ``--set`` overrides) on
    each task, paired by seed (one row per comparison).

    ``scores``: :func:`run_scores`'s table. Columns: ``agent, task, base, other, seeds`` (the paired seeds),
    ``unpaired`` (seeds only one of the two ran), ``n``, ``base_mean, other_mean, mean, t_low, t_high,
    boot_low, boot_high, ahead, behind, sd``, ``effect`` (the one asked for, else the observed ``|mean|``) and
    ``seeds_needed`` (paired, at ``power``, from ``sd``); the statistics are NaN where ``n < 2``. Raises
    ValueError when nothing can be paired (no base, or no seed in common), naming what is missing."""
    _duplicates(scores)
    rows, problems = [], []
    for (family, task), group in scores.groupby(["family", "task"]):
        agent = group["agent"].iloc[0]
        base_rows = group[group["variant"] == "base"]
        others = sorted(set(group.loc[group["variant"] != "base", "method"]))
        if base_rows.empty:
            problems.append(f"{family} on {task}: no base run to compare {', '.join(others)} with")
            continue
        base = dict(zip(base_rows["seed"], base_rows["score"]))
        for method in others:
            o = group[group["method"] == method]
            other = dict(zip(o["seed"], o["score"]))
            try:
                common, unpaired = stats.pair_by_seed(base, other)
            except stats.PairingError as err:
                problems.append(f"{method} on {task}: {err}")
                continue
            row = {"agent": agent, "task": task, "base": base_rows["method"].iloc[0], "other": method,
                   "seeds": " ".join(map(str, common)), "unpaired": " ".join(map(str, unpaired)), "n": len(common)}
            if len(common) >= 2:
                c = stats.paired_comparison(base, other, reps=reps, seed=seed)
                want = abs(c.mean) if effect is None else effect
                needed = stats.seeds_needed(want, c.sd, power) if c.sd > 0 and want > 0 else np.nan
                row.update(base_mean=c.base_mean, other_mean=c.other_mean, mean=c.mean, t_low=c.t_low,
                           t_high=c.t_high, boot_low=c.boot_low, boot_high=c.boot_high, ahead=c.ahead,
                           behind=c.behind, sd=c.sd, effect=want, seeds_needed=needed, summary=c.line(),
                           verdict=c.verdict(method))
            else:
                s = common[0]
                row.update(base_mean=base[s], other_mean=other[s], mean=other[s] - base[s], ahead=int(other[s] > base[s]),
                           behind=int(other[s] < base[s]))
            rows.append(row)
    if not rows:
        raise ValueError("nothing to compare: " + "; ".join(problems or ["no method besides base"]))
    table = pd.DataFrame(rows)
    table.attrs["problems"] = problems
    return table


def reading(table: pd.DataFrame, metric: str = "final", power: float = 0.8) -> str:
    """The comparison table as sentences: one per comparison, each fit to its seeds."""
    lines = [f"Paired by seed: other - base, {METRICS[metric]} (95 % intervals over seeds)"]
    for r in table.itertuples(index=False):
        head = f"{r.task}, {r.other} - {r.base}:"
        if r.n < 2:
            lines.append(f"{head} {r.mean:+.1f} on seed {r.seeds} ({r.other_mean:.1f} vs {r.base_mean:.1f}); "
                         "one seed: no comparison across seeds")
        else:
            if np.isnan(r.seeds_needed):
                need = "(no spread: every seed gave the same difference)"
            else:
                need = ("would take more than 100,000 paired seeds" if r.seeds_needed > 100_000
                        else f"would take {int(r.seeds_needed)} paired seeds")
            lines.append(f"{head} {r.summary} ({r.other_mean:.1f} vs {r.base_mean:.1f}). {r.verdict}. "
                         f"Detecting {r.effect:.3g} at {power:.0%} power {need} at this spread"
                         + (f" (a spread from {r.n} seeds is itself very uncertain)." if r.n < 5 else "."))
        if r.unpaired:
            lines.append(f"  left out, ran by one of the two only: seed(s) {r.unpaired}")
    for problem in table.attrs.get("problems", []):
        lines.append(f"not compared: {problem}")
    return "\n".join(lines)


# --- plans --------------------------------------------------------------------------------------------

def load_plan(path: str | Path) -> dict:
    """A plan file (JSON) with at least ``grid`` (agent, variants, task, budget, seeds) and ``runs`` (folders,
    relative to the repository root, i.e. the plan's folder's ``../../..``, or absolute)."""
    plan = read_json(path, None)
    if not isinstance(plan, dict) or not isinstance(plan.get("grid"), dict):
        raise ValueError(f"{path} is not a plan: it needs a 'grid' with agent, variants, task, budget, seeds")
    missing = {"agent", "variants", "task", "budget", "seeds"} - set(plan["grid"])
    if missing or not plan.get("runs"):
        raise ValueError(f"{path}: the plan lacks {', '.join(sorted(missing | ({'runs'} if not plan.get('runs') else set())))}")
    return plan


def plan_runs(plan: dict, plan_path: str | Path) -> list[Path]:
    """The plan's run folders, resolved against the repository that holds the plan."""
    root = Path(plan_path).resolve().parents[3]
    return [Path(p) if Path(p).is_absolute() else root / p for p in plan["runs"]]


def check_plan(plan: dict, scores: pd.DataFrame) -> None:
    """Refuse (:class:`PlanMismatch`, naming each difference) unless ``scores`` is exactly the plan's grid:
    its agent, variants, task, budget and seeds, one finished run each, every run's recorded config as the
    plan fixed it (``config``: TrainConfig fields, ``bf16_convs`` from the agent config, ``device`` as run),
    and both runs of a seed on one CPU kind. Thread counts listed in ``counted_existing_runs.departure``
    are the plan's own stated exceptions and are not refused."""
    g = plan["grid"]
    want = {(f"{g['agent']}+{v}", int(s)) for v in g["variants"] for s in g["seeds"]}
    have = scores[scores["task"] == g["task"]]
    got = {(m, int(s)) for m, s in zip(have["method"], have["seed"])}
    problems = []
    absent = sorted(want - got)
    if absent:
        by_method = {}
        for m, s in absent:
            by_method.setdefault(m, []).append(s)
        problems += [f"{m} lacks seed(s) {', '.join(map(str, s))}" for m, s in by_method.items()]
    extra = sorted(got - want)
    if extra:
        problems.append("runs outside the plan: " + ", ".join(f"{m} seed {s}" for m, s in extra))
    if set(scores["task"]) - {g["task"]}:
        problems.append(f"runs on tasks the plan does not name: {', '.join(sorted(set(scores['task']) - {g['task']}))}")
    if set(scores["budget"]) - {g["budget"]}:
        problems.append(f"runs at budget(s) {', '.join(sorted(set(scores['budget']) - {g['budget']}))}, not {g['budget']}")
    exempt = plan.get("counted_existing_runs", {})
    for r in have.itertuples(index=False):
        doc = read_json(Path(r.run_dir) / "config.json", {}, strict=False)
        cfg, acfg, prov = doc.get("config") or {}, doc.get("agent_config") or {}, doc.get("provenance") or {}
        for key, value in (plan.get("config") or {}).items():
            seen = (acfg.get(key) if key == "bf16_convs" else prov.get("device") if key == "device" else cfg.get(key))
            if key == "threads" and r.seed in exempt.get("seeds", []) and "thread" in exempt.get("departure", ""):
                continue
            if seen != value:
                problems.append(f"{r.method} seed {r.seed}: {key} is {seen!r}, the plan fixed {value!r}")
    for s, group in have.groupby("seed"):
        if group["cpu"].nunique() > 1:
            problems.append(f"seed {s}'s runs were on different CPU kinds ({', '.join(sorted(group['cpu']))})")
    if problems:
        raise PlanMismatch(f"the runs do not match the plan ({len(problems)} difference(s)): " + "; ".join(problems))


def analyse_plan(plan_path: str | Path, out: str | Path | None = None, reps: int = 10_000) -> str:
    """Check the runs against the plan, then compute and write exactly what it said: ``analysis.csv`` (both
    metrics, all pairs and the pairs of the most common CPU kind), ``paired.csv`` (each seed's pair) and
    ``analysis.txt`` (the reading). Returns the reading."""
    plan = load_plan(plan_path)
    paths = [p for p in plan_runs(plan, plan_path) if p.exists()]
    if not paths:
        raise PlanMismatch(f"none of the plan's run folders exists yet ({', '.join(plan['runs'])}): no run to analyse")
    final = run_scores(paths, "final")
    check_plan(plan, final)
    power = float(plan.get("power", {}).get("power", 0.8))
    effect = float(plan["power"]["effect"]) if plan.get("power", {}).get("effect") else None
    sections, frames = [], []
    for metric, role in (("final", "primary"), ("last3", "secondary")):
        scores = final if metric == "final" else run_scores(paths, metric)
        table = compare(scores, effect=effect, power=power, reps=reps).assign(metric=metric, pairs="all")
        frames.append(table)
        sections.append(f"{role} metric: {reading(table, metric, power)}")
    cpu_of_seed = final.groupby("seed")["cpu"].first()
    common_cpu = cpu_of_seed.value_counts().idxmax()
    same = final[final["seed"].isin(cpu_of_seed[cpu_of_seed == common_cpu].index)]
    try:
        table = compare(same, effect=effect, power=power, reps=reps).assign(metric="final", pairs=common_cpu)
        frames.append(table)
        sections.append(f"sensitivity, the pairs on {common_cpu} only: {reading(table, 'final', power)}")
    except ValueError as err:
        sections.append(f"sensitivity, the pairs on {common_cpu} only: {err}")
    text = (f"Pre-registered analysis of {Path(plan_path).name} ({plan.get('name', '')}): "
            f"{plan['grid']['agent']} {' vs '.join(plan['grid']['variants'])} on {plan['grid']['task']} at "
            f"{plan['grid']['budget']}, seeds {', '.join(map(str, plan['grid']['seeds']))}\n" + "\n\n".join(sections))
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        pd.concat(frames, ignore_index=True).to_csv(out / "analysis.csv", index=False)
        wide = final.pivot_table(index="seed", columns="variant", values="score")
        wide.assign(diff=wide[plan["grid"]["variants"][1]] - wide[plan["grid"]["variants"][0]],
                    cpu=cpu_of_seed).to_csv(out / "paired.csv")
        (out / "analysis.txt").write_text(text + "\n")
    return text


# --- planning a comparison before spending compute ------------------------------------------------------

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
                    or cfg.get("variant") not in variants or _overrides(cfg) or not run_finished(d)):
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


# --- the committed comparisons, as the README's one results table -------------------------------------

#: Every committed DR2-vs-base experiment: (experiment, run folders under ``data/results``, how scores pool).
#: ``pool`` "hns" pools every game x seed pair on the human-normalised scale (an Atari experiment's one row).
COMMITTED = (
    ("cartpole_small", ("cartpole_small/runs",), None),
    ("bf16_decision (fp32 arm)", ("bf16_decision/runs/amd-epyc-avx2-avx512f-avx512-bf16/fp32",), None),
    ("ablations_small", ("ablations_small/runs",), None),
    ("curl_small", ("curl_small/runs",), None),
    ("svea_small (clean)", ("svea_small/runs",), None),
    ("lab_small (shifted distribution)", ("lab_small/runs",), None),
    ("atari_small", ("atari_small/runs",), "hns"),
    ("atari_base_choice", ("atari_base_choice/runs", "atari_beta_rr/runs"), "hns"),
    ("atari_pv", ("atari_pv/runs",), "hns"),
)
PREREGISTERED = "preregistered_cartpole_small"


def pooled_hns(scores: pd.DataFrame) -> pd.DataFrame:
    """``scores`` with every Atari game x seed pair as one unit: ``score`` in HNS, ``task`` "N games (HNS)",
    ``seed`` "Game:seed" (so pairs stay paired by game and seed)."""
    from .results import normalized_score

    games = sorted(set(scores["task"]))
    return scores.assign(score=normalized_score(scores["score"], scores["task"]),
                         seed=[f"{t}:{s}" for t, s in zip(scores["task"], scores["seed"])],
                         task=f"{len(games)} game{'s' * (len(games) != 1)} (HNS)")


def _cell(r) -> str:
    if r.n < 2:
        return f"{r.mean:+.3g} on one seed: no interval"
    return f"{r.mean:+.3g} [{r.t_low:+.3g}, {r.t_high:+.3g}]"


def committed_comparisons(root: str | Path | None = None) -> pd.DataFrame:
    """Every committed experiment's DR2-vs-base comparisons (:func:`compare`'s columns plus ``experiment``,
    ``folder`` and ``pooled``: Atari experiments pool every game x seed pair in HNS), under ``root``
    (default: the checkout's ``data/results``)."""
    root = Path(RESULTS_DIR if root is None else root)
    frames = []
    for name, folders, pool in COMMITTED:
        scores = run_scores([root / f for f in folders])
        if pool == "hns":
            scores = pooled_hns(scores)
        frames.append(compare(scores, reps=2000).assign(experiment=name, folder=f"data/results/{folders[0].split('/')[0]}/",
                                                         pooled=bool(pool)))
    return pd.concat(frames, ignore_index=True)


def results_table(root: str | Path | None = None) -> str:
    """The README's results table (markdown), computed from the committed runs: one row per DR2-vs-base
    comparison of each committed experiment (:func:`committed_comparisons`), with its seeds and the paired
    difference's 95 % t interval over seeds (or "no interval"), then the pre-registered comparison's progress
    (no numbers before its end, as its plan says)."""
    root = Path(RESULTS_DIR if root is None else root)
    rows = ["| experiment | agent | task | comparison | seeds | DR2 - base: final return (Atari: HNS) [95 % t interval over seeds] | folder |",
            "|---|---|---|---|---|---|---|"]
    for r in committed_comparisons(root).itertuples(index=False):
        seeds = f"{r.n} game x seed pairs" if r.pooled else f"{r.n}"
        rows.append(f"| {r.experiment} | `{r.agent}` | {r.task} | {r.other.split('+', 1)[1]} vs base | {seeds} | "
                    f"{_cell(r)} | `{r.folder}` |")
    plan_path = root / PREREGISTERED / "plan.json"
    if plan_path.is_file():
        plan = load_plan(plan_path)
        have = [p for p in plan_runs(plan, plan_path) if p.exists()]
        done = run_scores(have) if have else pd.DataFrame(columns=["variant", "seed"])
        pairs = len(set(done.loc[done["variant"] == "base", "seed"]) & set(done.loc[done["variant"] == "dr2", "seed"]))
        rows.append(f"| pre-registered ({PREREGISTERED}) | `{plan['grid']['agent']}` | {plan['grid']['task']} | dr2 vs "
                    f"base | {pairs} of {len(plan['grid']['seeds'])} pairs in | analysed once all are in (`plan.json`) | "
                    f"`data/results/{PREREGISTERED}/` |")
    return "\n".join(rows)


#: The README's results table lies between these two lines; ``scripts/results_table.py`` rewrites it.
TABLE_BEGIN, TABLE_END = "<!-- results-table: python scripts/results_table.py -->", "<!-- /results-table -->"


def with_results_table(text: str, table: str) -> str:
    """``text`` (the README) with the block between ``TABLE_BEGIN`` and ``TABLE_END`` replaced by ``table``."""
    if TABLE_BEGIN not in text or TABLE_END not in text:
        raise ValueError(f"no results-table markers ({TABLE_BEGIN} ... {TABLE_END}) in the text")
    head, rest = text.split(TABLE_BEGIN, 1)
    return head + TABLE_BEGIN + "\n" + table + "\n" + TABLE_END + rest.split(TABLE_END, 1)[1]
