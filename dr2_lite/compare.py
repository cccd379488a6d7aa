"""DR2 against its base, seed by seed, from run folders: the answer with its interval.

    python -m dr2_lite compare RUNS [RUNS ...] [--metric final|last3] [--effect X] [--out DIR]

A *method* is an agent, a variant and any overrides its runs were trained with (``drq_eps+dr2`` or
``drq_eps+dr2[beta_rr=0.01]``; a relative-beta run always names it, :func:`override_label`). For every
agent and task, each non-base method is compared with that agent's ``base`` on the seeds both ran
(:func:`dr2_lite.stats.paired_comparison`): the per-seed differences, their mean with a t and a bootstrap
interval over seeds, the sign count, and the seeds an effect needs at 80 % power from the spread of those
differences. One seed in common gives a difference and the line "one seed: no comparison across seeds",
never a verdict. Seeds that only one method ran are named and left out.

What a comparison would take before its runs is :mod:`dr2_lite.power`; a pre-registered plan's analysis,
:mod:`dr2_lite.plans`; the README's table of the committed comparisons, :mod:`dr2_lite.committed`.

Layer: above ``results`` and ``stats`` (it reads run folders and computes); the CLI calls it. Notebooks 06,
07 and 10 read it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from . import stats
from .results import load_results, read_json

#: How a run's score is read from its ``eval.csv``: the last evaluation, or the mean of the last three.
METRICS = {"final": "final evaluation return", "last3": "mean of the last three evaluations"}
#: Where the package's committed runs live (a checkout's ``data/results``), read for costs and the README's table.
RESULTS_DIR = Path(__file__).resolve().parent.parent / "data" / "results"


def override_label(doc: dict, which=("agent_args", "dr2_args")) -> str:
    """The settings a run's method name brackets, from its ``config.json`` ``doc``, as ``key=value`` pairs
    sorted by key and joined by commas (``""`` for none): its ``--set`` (``agent_args``) and ``--dr2-set``
    (``dr2_args``) overrides by default and, with ``dr2_args``, ``beta_mode`` and ``rr_share`` whenever the
    run used the relative beta (recorded in ``dr2_config``), asked for or the default. The relative beta
    became the default after runs with the absolute one were committed (issue 55): named this way, a run
    from before and one from after never share a method name, and both keep the name they had."""
    cfg = doc.get("config") or {}
    pairs = {k: v for field in which for k, v in (cfg.get(field) or {}).items()}
    dr2 = doc.get("dr2_config") or {}
    if "dr2_args" in which and dr2.get("beta_mode") == "relative":
        pairs = {"beta_mode": "relative", "rr_share": dr2["rr_share"], **pairs}
    return ",".join(f"{k}={pairs[k]}" for k in sorted(pairs))


def run_scores(paths, metric: str = "final") -> pd.DataFrame:
    """One row per *finished* run under ``paths``: ``agent, variant, method, family, task, budget, seed,
    score, env_step, cpu, threads, run_dir``.

    ``metric="final"``: the last evaluation's mean return (``episode_return`` at the largest ``env_step``);
    ``"last3"``: the mean over the last three evaluations. ``method`` is ``agent+variant`` with the run's
    ``--set``/``--dr2-set`` overrides in brackets; ``family`` is the agent with its ``--set`` overrides only
    (``sac[bf16_convs=True]``): a method is compared with the base of its family. Unfinished runs are left
    out (a half-trained run is not a final score)."""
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
        extra, agent_extra = override_label(doc), override_label(doc, ("agent_args",))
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
