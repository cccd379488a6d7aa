"""Pre-registered comparisons: a plan fixes the grid, the config, the metric and the analysis before its runs.

    python -m dr2_lite compare --plan data/results/preregistered_cartpole_small/plan.json

A *plan* (a JSON file committed before its runs, as ``data/results/preregistered_cartpole_small/plan.json``)
fixes the grid, the config, the metric and the analysis in advance; ``compare --plan`` refuses, naming the
difference, when the runs do not match it, and otherwise writes what the plan said it would: the paired
comparison of :mod:`dr2_lite.compare`, on both metrics and on the pairs of one CPU kind.

Layer: above ``compare`` (it runs the comparison the plan names); the CLI calls it. Notebook 10 reads it.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from .compare import compare, reading, run_scores
from .results import read_json


class PlanMismatch(ValueError):
    """The runs found are not the grid or the config a plan fixed in advance."""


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
        problems += [f"{m} lacks seed(s) {', '.join(map(str, s))}{_named_twins(m, got - want)}"
                     for m, s in by_method.items()]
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


def _named_twins(method: str, others) -> str:
    """A hint where runs of ``method`` with settings in brackets are there instead (a relative-beta run is always
    named so, ``compare.override_label``): a plan listing ``dr2`` means the runs named ``...+dr2``."""
    twins = sorted({m for m, _ in others if m.startswith(method + "[")})
    return (f" (runs named {', '.join(twins)} are there: a plan names such a method in full in its variants, "
            f"e.g. {twins[0].split('+', 1)[1]!r})" if twins else "")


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
