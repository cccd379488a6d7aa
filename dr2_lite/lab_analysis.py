"""Reading the confounder lab (``lab.py``) from its finished runs: their final returns, the per-run readings
of their trained agents, and the report that puts them in words.

- :func:`final_returns`: each run's final return on the training distribution and on the shifted
  evaluation one (spurious dimensions inverted), one row per run; :func:`lab_intervals` turns them
  into rliable IQM point estimates with stratified-bootstrap 95% intervals (``stats.py``), and
  :func:`paired_lines` sets each DR2 variant against the base seed by seed.
- :func:`run_readings`: one run's agent read with the diagnostics of ``lab_diagnostics.py`` (input gain,
  confounder probe, correlations, the mask over training), from its checkpoint and replay (``run_reader.py``).
- :func:`lab_report` writes the tables and figures and prints :func:`reading`, the plain reading of the
  numbers; :func:`reading_from_folder` reads a committed ``lab-report`` folder the same way.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from .lab import is_lab_task
from .lab_diagnostics import (confounder_probe, correlations, effective_weights_over_training, input_gain,
                              mean_abs_offdiagonal, meta_window_by_kind)
from .results import load_results
from .run_reader import load_run_agent, read_run_config, replay_observations
from . import stats
from .stats import interval_estimates, score_matrix


def method_name(variant: str, task: str) -> str:
    """``oracle`` for the base on a task without confounders, else the variant."""
    from .lab import parse_lab_task

    lab = parse_lab_task(task)
    return "oracle" if lab.name == lab.oracle and variant == "base" else variant


def final_returns(*roots) -> pd.DataFrame:
    """One row per run under ``roots`` at its last evaluation, runs that have not reached the longest run's
    env steps left out (a note on stderr names them): ``method`` (see
    :func:`method_name`), ``seed``, ``env_step``, ``eval_return`` (shifted evaluation distribution) and
    ``train_return`` (training distribution)."""
    evals = pd.concat([load_results(r) for r in roots], ignore_index=True)
    evals = evals[evals["task"].map(is_lab_task)]
    last = evals.sort_values("env_step").groupby(["variant", "task", "seed"], as_index=False).tail(1)
    short = last["env_step"] < last["env_step"].max()
    if short.any():  # runs still going (or stopped early) are left out, not read as final
        print(f"note: {int(short.sum())} run(s) not yet at {int(last['env_step'].max())} env steps left out: "
              + ", ".join(f"{v}/{t}/seed{s} ({int(e)})" for v, t, s, e in
                          last.loc[short, ["variant", "task", "seed", "env_step"]].itertuples(index=False)),
              file=sys.stderr)
        last = last[~short]
    return pd.DataFrame({"method": [method_name(v, t) for v, t in zip(last["variant"], last["task"])],
                         "task": last["task"].to_numpy(), "seed": last["seed"].to_numpy(),
                         "env_step": last["env_step"].to_numpy(), "eval_return": last["episode_return"].to_numpy(),
                         "train_return": last["train_dist_return"].to_numpy()}).sort_values(["method", "seed"])


def lab_intervals(final: pd.DataFrame, reps: int = 2000, seed: int = 0) -> pd.DataFrame:
    """IQM of return / 1000 per method on each distribution, with 95% stratified-bootstrap intervals
    (rliable's definitions, ``stats.interval_estimates``), as a table: method, distribution, runs,
    iqm, low, high (in return units, x1000 undone)."""
    rows = []
    for column, dist in (("train_return", "training"), ("eval_return", "shifted evaluation")):
        df = final.assign(score=final[column] / 1000.0, one_task="lab")
        matrices = score_matrix(df, method_cols="method", score_col="score", task_col="one_task")
        points, intervals = interval_estimates(matrices, reps=reps, seed=seed)
        for method, m in matrices.items():
            iqm, (low, high) = points[method][0], intervals[method][:, 0]
            rows.append({"method": method, "distribution": dist, "runs": m.shape[0],
                         "iqm": 1000 * iqm, "low": 1000 * low, "high": 1000 * high})
    return pd.DataFrame(rows)


def _input_site_kinds(run_dir: Path):
    """``(TrainConfig, kinds of its observation dims)`` of a lab run whose mask is on the observation dims
    (``state_encoder=dimwise``); None for any other run."""
    cfg, record = read_run_config(run_dir)
    if record.get("agent_config", {}).get("state_encoder") != "dimwise" or not is_lab_task(cfg.task):
        return None
    from .envs import make_env

    env = make_env(cfg.task)
    try:
        return cfg, env.kinds()
    finally:
        env.close()


def mask_weight_ratios(run_dir: str | Path, site=None) -> pd.DataFrame | None:
    """The input-site mask's final weights (``mask.csv``'s last row) per observation kind of a lab run:
    ``method``, ``seed``, ``kind``, ``weight`` (mean over the kind's dims) and ``ratio`` (that over the state
    dims' mean: below 1, the kind is turned down relative to the state); None without an input-site mask.
    ``site``: the run's ``(TrainConfig, kinds)`` if already read (:func:`_input_site_kinds`)."""
    run_dir = Path(run_dir)
    if not (run_dir / "mask.csv").is_file() or (site := site or _input_site_kinds(run_dir)) is None:
        return None
    cfg, kinds = site
    mask = pd.read_csv(run_dir / "mask.csv").sort_values("env_step").iloc[-1]
    w = np.array([mask[f"w{i}"] for i in range(len(kinds))])
    state = w[kinds == "state"].mean()
    return pd.DataFrame([{"method": method_name(cfg.variant, cfg.task), "seed": cfg.seed,
                          "env_step": int(mask["env_step"]), "kind": str(k), "weight": w[kinds == k].mean(),
                          "ratio": w[kinds == k].mean() / state} for k in dict.fromkeys(kinds)])


def _over_seeds(values: pd.Series, null: float):
    """``values`` (indexed by seed) against ``null`` on every seed: the paired machinery's mean with its 95 % t
    interval (:func:`dr2_lite.stats.paired_comparison`); None under two seeds."""
    return stats.paired_comparison(dict.fromkeys(values.index, null), values.to_dict()) if len(values) >= 2 else None


def ratio_intervals(ratios: pd.DataFrame) -> pd.DataFrame:
    """Per method and confounder kind of :func:`mask_weight_ratios` (several runs concatenated), the final
    weight ratio kind/state over seeds: ``ratio`` (the mean), ``low``, ``high`` (its 95 % t interval; NaN
    under two seeds), ``seeds`` and ``below`` (on how many seeds it is below 1)."""
    rows = []
    for (method, kind), g in ratios[ratios["kind"] != "state"].groupby(["method", "kind"], sort=False):
        r = g.set_index("seed")["ratio"]
        c = _over_seeds(r, 1.0)
        rows.append({"method": method, "kind": kind, "ratio": r.mean(),
                     "low": 1 + c.t_low if c else np.nan, "high": 1 + c.t_high if c else np.nan,
                     "seeds": len(r), "below": int((r < 1).sum())})
    return pd.DataFrame(rows, columns=["method", "kind", "ratio", "low", "high", "seeds", "below"])


def ratio_lines(ratios: pd.DataFrame | None) -> list[str]:
    """:func:`ratio_intervals` in words: per method and confounder kind, the mean ratio with its t interval
    and on how many seeds it is below 1."""
    if ratios is None or ratios.empty:
        return []
    lines = ["  The input-site mask's final weight ratio kind/state (1: not told apart; below 1: turned down):"]
    for r in ratio_intervals(ratios).itertuples(index=False):
        text = f"    {r.method}, {r.kind}/state: {r.ratio:.3f}"
        if r.seeds >= 2:
            text += f" (t [{r.low:.3f}, {r.high:.3f}]) over {r.seeds} seeds; below 1 on {r.below} of {r.seeds}"
        else:
            text += " (one seed: no interval)"
        lines.append(text)
    return lines


def meta_window_over_training(run_dir: str | Path, site=None) -> pd.DataFrame | None:
    """:func:`dr2_lite.lab_diagnostics.meta_window_by_kind` of a run folder's ``meta_grad.csv``, tagged with
    the run's method and seed; None where the run has no such file or its mask is not on the observation
    dimensions (``state_encoder`` other than ``dimwise``). ``site``: as for :func:`mask_weight_ratios`."""
    run_dir = Path(run_dir)
    path = run_dir / "meta_grad.csv"
    if not path.is_file() or (site := site or _input_site_kinds(run_dir)) is None:
        return None
    cfg, kinds = site
    return meta_window_by_kind(pd.read_csv(path), kinds).assign(method=method_name(cfg.variant, cfg.task),
                                                                seed=cfg.seed)


def run_readings(run_dir: str | Path, n: int = 2000) -> dict[str, pd.DataFrame]:
    """The per-run readings of a finished lab run, from its checkpoint and replay: ``gain``
    (:func:`input_gain`) and ``probe`` (:func:`confounder_probe`), each with the run's method and seed."""
    agent = load_run_agent(run_dir)
    try:
        obs = replay_observations(run_dir, n)
        kinds = agent.env.kinds()
        cfg = agent.train_config
        tag = {"method": method_name(cfg.variant, cfg.task), "seed": cfg.seed}
        gain = input_gain(agent, obs).assign(kind=kinds, layout=agent.env.layout, **tag)
        probe = confounder_probe(agent, obs, kinds).assign(**tag)
        mats = correlations(agent, obs)
        over = None
        if (Path(run_dir) / "mask.csv").is_file():
            over = effective_weights_over_training(agent, obs, Path(run_dir) / "mask.csv", kinds).assign(**tag)
        corr = pd.DataFrame([{**tag, "of": name, "dims": c.shape[0], "mean_abs_offdiag": mean_abs_offdiagonal(c)}
                             for name, c in mats.items()])
        return {"gain": gain, "probe": probe, "correlation": corr, "matrices": mats, "mask_over_training": over}
    finally:
        agent.env.close()


def lab_report(roots, out: str | Path, reps: int = 2000, seed: int = 0) -> dict[str, pd.DataFrame]:
    """Write the lab's tables and figures from the run trees ``roots`` into ``out`` and print a reading
    computed from them: ``final_returns.csv``, ``iqm.csv`` (both distributions) and, from every run with a
    checkpoint, ``input_gain.csv``, ``probe.csv``, ``correlation.csv`` and ``mask_over_training.csv``, and from
    every run with an input-site mask ``meta_window.csv`` (:func:`meta_window_over_training`) and
    ``mask_ratio.csv`` (:func:`mask_weight_ratios`); figures
    ``lab_returns.png`` (both distributions), ``lab_mask.png``, ``lab_probe.png``, ``lab_correlations.png``,
    ``lab_meta_window.png``."""
    from .lab_plots import lab_figures
    from .results import run_dirs

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    final = final_returns(*roots)
    final.to_csv(out / "final_returns.csv", index=False)
    iqm = lab_intervals(final, reps=reps, seed=seed)
    iqm.to_csv(out / "iqm.csv", index=False)
    gains, probes, masks, corrs, windows, ratios, first = [], [], [], [], [], [], {}
    for root in roots:
        for d in run_dirs(Path(root)):
            site = _input_site_kinds(d) if (d / "mask.csv").is_file() else None  # read once for both
            if site is not None:
                for found, parts in ((meta_window_over_training(d, site), windows),
                                     (mask_weight_ratios(d, site), ratios)):
                    if found is not None:
                        parts.append(found)
            if (d / "checkpoint" / "agent.pt").is_file():
                r = run_readings(d)
                gains.append(r["gain"])
                probes.append(r["probe"])
                corrs.append(r["correlation"])
                if r["mask_over_training"] is not None:
                    masks.append(r["mask_over_training"])
                method = r["gain"]["method"].iloc[0]
                if method in ("base", "dr2") and method not in first:  # the lowest seed's matrices
                    first[method] = r["matrices"]
    tables = {"final": final, "iqm": iqm}
    for name, parts in (("input_gain", gains), ("probe", probes), ("mask_over_training", masks), ("correlation", corrs),
                        ("meta_window", windows), ("mask_ratio", ratios)):
        if parts:
            tables[name] = pd.concat(parts, ignore_index=True)
            tables[name].to_csv(out / f"{name}.csv", index=False)
    evals = pd.concat([load_results(r) for r in roots], ignore_index=True)
    evals["method"] = [method_name(v, t) for v, t in zip(evals["variant"], evals["task"])]
    figures = lab_figures(evals, tables)
    if first:
        from .plots import correlation_heatmaps

        figures["lab_correlations"] = correlation_heatmaps(
            {f"{m}: {k}": c for m, mats in first.items() for k, c in mats.items()})[0]
    for name, fig in figures.items():
        fig.savefig(out / f"{name}.png", dpi=110, bbox_inches="tight")
    print(reading(tables))
    return tables


def reading(tables: dict[str, pd.DataFrame]) -> str:
    """A plain reading of the lab's numbers (every figure in it computed from ``tables``)."""
    iqm, final = tables["iqm"], tables["final"]
    sizes = final.groupby("method").size()
    runs = str(sizes.min()) if sizes.min() == sizes.max() else f"{sizes.min()}-{sizes.max()}"
    lines = [f"Final return, IQM [95% bootstrap CI] over seeds ({runs} per method, "
             f"{int(final['env_step'].max())} env steps):"]
    for dist, g in iqm.groupby("distribution", sort=False):
        lines.append(f"  {dist}: " + "; ".join(f"{r.method} {r.iqm:.0f} [{r.low:.0f}, {r.high:.0f}]"
                                                  for r in g.itertuples()))
    point = {(r.method, r.distribution): r for r in iqm.itertuples()}
    base = point.get(("base", "shifted evaluation"))
    lines += paired_lines(final)
    oracle = point.get(("oracle", "shifted evaluation"))
    if oracle and base:
        lines.append(f"  The oracle (true state only) scores {oracle.iqm:.0f}: the confounders cost the base "
                     f"{oracle.iqm - base.iqm:.0f} at evaluation time.")
    gain = tables.get("input_gain")
    if gain is not None and (gain["method"] == "dr2").any():
        g = gain[gain["method"] == "dr2"].groupby("kind")["effective_weight"].mean()
        lines.append("  DR2's mask, effective weight per observation kind (mean over dims and seeds): "
                     + ", ".join(f"{k} {v:.2f}" for k, v in g.items()))
    corr = tables.get("correlation")
    if corr is not None:
        c = corr.groupby(["method", "of"])["mean_abs_offdiag"].mean()
        lines.append("  Mean |off-diagonal correlation| (mean over seeds): "
                     + ", ".join(f"{m} {of} {v:.3f}" for (m, of), v in c.items()))
    lines += ratio_lines(tables.get("mask_ratio"))
    lines += meta_window_lines(tables.get("meta_window"))
    probe = tables.get("probe")
    if probe is not None:
        p = probe.groupby(["method", "kind"])["r2_h"].mean().unstack()
        lines.append("  Linear probe R^2 of each kind from h (confounders shuffled; mean over dims and seeds):")
        lines += [f"    {m}: " + ", ".join(f"{k} {v:.2f}" for k, v in row.dropna().items()) for m, row in p.iterrows()]
    return "\n".join(lines)


def window_pushes(window: pd.DataFrame) -> pd.DataFrame:
    """The first and the last evaluation window of every run in ``window`` (:func:`meta_window_over_training`
    of several runs), per method and confounder kind: ``push`` (the mean over seeds of ``push_vs_state``,
    positive turns the kind down relative to the state, the right way for a confounder), ``low``, ``high``
    (its 95 % t interval; NaN under two seeds), ``seeds`` and ``right_way`` (on how many seeds it is positive)."""
    rows = []
    for method, g in window.groupby("method"):
        kinds = [k for k in dict.fromkeys(g["kind"]) if k != "state"]
        for label, pick in (("first", "min"), ("last", "max")):
            rows_at = g[g["env_step"] == g.groupby("seed")["env_step"].transform(pick)]
            for kind in kinds:
                push = rows_at[rows_at["kind"] == kind].set_index("seed")["push_vs_state"]
                c = _over_seeds(push, 0.0)
                rows.append({"method": method, "window": label, "kind": kind, "push": push.mean(),
                             "low": c.t_low if c else np.nan, "high": c.t_high if c else np.nan,
                             "seeds": len(push), "right_way": int((push > 0).sum())})
    return pd.DataFrame(rows, columns=["method", "window", "kind", "push", "low", "high", "seeds", "right_way"])


def meta_window_lines(window: pd.DataFrame | None) -> list[str]:
    """The reading of ``meta_window`` (:func:`meta_window_over_training` of every run): per method with a
    mask, :func:`window_pushes` in words (whether the first and the last window's meta-gradient turned each
    confounder kind down relative to the state, on how many seeds, with the mean and its t interval where
    there are seeds enough), and how far the logits travelled by the end against the travel Adam allows."""
    if window is None or window.empty:
        return []
    lines = ["  What the mask's meta step saw (input-site mask; positive push = turned down relative to the state):"]
    pushes = window_pushes(window)
    for method, g in window.groupby("method"):
        for label in ("first", "last"):
            parts = []
            for r in pushes[(pushes["method"] == method) & (pushes["window"] == label)].itertuples(index=False):
                text = f"{r.kind} {r.right_way}/{r.seeds} seeds the right way"
                if r.seeds >= 2:
                    text += f" (mean push {r.push:+.2g} [{r.low:+.2g}, {r.high:+.2g}])"
                parts.append(text)
            lines.append(f"    {method}, {label} window: " + "; ".join(parts))
        last = g[g["env_step"] == g.groupby("seed")["env_step"].transform("max")]
        travel = last.groupby("kind")["travel"].mean()
        allowed = float(last["allowed_travel"].mean())
        lines.append(f"    {method}, logits' travel by the end: " + ", ".join(f"{k} {v:.2f}" for k, v in travel.items())
                     + f" of {allowed:.2f} allowed")
    return lines


#: The two distributions of a lab run's final evaluation, as ``final_returns`` names their columns.
DISTRIBUTIONS = {"train_return": "training", "eval_return": "shifted evaluation"}


def paired_lines(final: pd.DataFrame) -> list[str]:
    """Each DR2 variant minus the base on both distributions, paired by seed (``final``: :func:`final_returns`):
    the mean difference with its t and bootstrap intervals over seeds and the sign count
    (:func:`dr2_lite.stats.paired_comparison`), or why there is none (one seed, no base). The IQMs above
    compare the variants' distributions, not seed-matched runs; these lines do."""
    lines = []
    base = final[final["method"] == "base"]
    others = [m for m in sorted(set(final["method"])) if m.startswith("dr2")]
    if base.empty or not others:
        return lines
    lines.append("  Paired by seed, variant - base (95 % intervals over seeds):")
    for method in others:
        o = final[final["method"] == method]
        for column, dist in DISTRIBUTIONS.items():
            b, d = dict(zip(base["seed"], base[column])), dict(zip(o["seed"], o[column]))
            try:
                c = stats.paired_comparison(b, d)
            except stats.PairingError as err:
                lines.append(f"    {method}, {dist}: {err}")
                continue
            lines.append(f"    {method}, {dist}: {c.line('+.0f')}; {c.verdict(method)}")
    return lines


def reading_from_folder(folder: str | Path) -> str:
    """:func:`reading` from a ``lab-report`` folder's CSVs (``final_returns.csv``, ``iqm.csv`` and, where they
    are, ``input_gain.csv``, ``correlation.csv``, ``probe.csv``): the reading of committed runs whose
    checkpoints were not committed."""
    folder = Path(folder)
    tables = {"final": pd.read_csv(folder / "final_returns.csv"), "iqm": pd.read_csv(folder / "iqm.csv")}
    for name in ("input_gain", "correlation", "probe", "meta_window", "mask_ratio"):
        if (folder / f"{name}.csv").is_file():
            tables[name] = pd.read_csv(folder / f"{name}.csv")
    return reading(tables)
