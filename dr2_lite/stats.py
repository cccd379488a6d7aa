"""Aggregate statistics over runs and tasks, as rliable (Agarwal et al., 2021) computes them.

Layout. A score matrix is a numpy array of shape ``(runs, tasks)``: ``scores[n, m]`` is the final
score of run ``n`` (one seed) on task ``m``. A method's matrix has the same number of runs on every
task; different methods may have different numbers of runs but must share the tasks, in the same
column order. ``score_matrix`` builds ``{method: (runs, tasks)}`` from a long DataFrame. Aggregate
metrics should see scores on a common scale (DMC return / 1000, Atari human-normalised score), or
the optimality gap's threshold ``gamma`` and the mean over tasks mean little.

    m = score_matrix(final, method_cols=("agent", "variant"), score_col="normalized")
    points, intervals = interval_estimates(m, reps=2000, seed=0)   # IQM, mean, median, opt. gap

The metrics (``METRICS``) are rliable's own (``rliable.metrics``, which needs only numpy and
scipy). ``rliable.library`` (``get_interval_estimates``, ``create_performance_profile``) cannot be
used with this environment's pins, so the stratified bootstrap and the score distributions of
performance profiles are written here on numpy, following rliable's definitions:

- ``rliable.library`` imports ``arch``; every arch before 8.0 fails to import under pandas 3
  (``pandas.util._decorators.deprecate_kwarg`` changed its signature): TypeError at import;
- arch 8.0 imports, but rliable 1.2.0 (the newest release) passes ``random_state=`` to arch's
  ``IIDBootstrap``, which arch 8.0 dropped (it takes ``seed=`` and treats other keywords as data):
  TypeError on every interval; and every rliable release requires ``arch<8``, so pinning arch 8.0
  makes ``pip install -r environment.txt`` unresolvable. ``environment.txt`` keeps arch 7.2.0;
- rliable draws its resampling indices from numpy's global generator, so its ``random_state`` never
  seeded them anyway; here every draw comes from the ``seed`` (or ``RandomState``) you pass.

The resampling is rliable's default (``task_bootstrap=False``): each replicate redraws, for every
task separately, ``runs`` runs with replacement from that task's column; intervals are percentile
intervals (rliable's default ``method="percentile"``) of the metric over the replicates.
Ground floor: imports nothing of ours.
"""
from __future__ import annotations

from typing import Callable, Mapping

import numpy as np
from rliable import metrics as rly_metrics  # rliable.metrics imports numpy and scipy only

#: Metric name -> function of a score matrix (runs, tasks) -> float, in rliable's plotting order.
METRICS: dict[str, Callable[[np.ndarray], float]] = {
    "IQM": rly_metrics.aggregate_iqm,  # mean of the middle 50% of all runs x tasks scores
    "Mean": rly_metrics.aggregate_mean,  # mean over tasks of the per-task mean over runs
    "Median": rly_metrics.aggregate_median,  # median over tasks of the per-task mean over runs
    "Optimality Gap": rly_metrics.aggregate_optimality_gap,  # gamma - mean(min(score, gamma)), gamma=1
}
METRIC_NAMES = tuple(METRICS)


def score_distribution(scores, taus) -> np.ndarray:
    """Fraction of all runs x tasks scores above each ``tau``: ``(T,)`` (rliable's score distribution)."""
    scores = _check(scores)
    return (scores.reshape(-1, 1) > np.asarray(taus, dtype=float).reshape(1, -1)).mean(axis=0)


def average_score_distribution(scores, taus) -> np.ndarray:
    """Fraction of tasks whose mean over runs is above each ``tau``: ``(T,)`` (rliable's average
    score distribution)."""
    task_means = _check(scores).mean(axis=0)
    return (task_means.reshape(-1, 1) > np.asarray(taus, dtype=float).reshape(1, -1)).mean(axis=0)


def _rng(seed) -> np.random.RandomState:
    return seed if isinstance(seed, np.random.RandomState) else np.random.RandomState(seed)


def _check(scores) -> np.ndarray:
    scores = np.asarray(scores, dtype=float)
    if scores.ndim != 2 or 0 in scores.shape:
        raise ValueError(f"a score matrix is (runs, tasks) with at least one of each; got shape {scores.shape}")
    return scores


def aggregate_metrics(scores, gamma: float = 1.0) -> np.ndarray:
    """IQM, mean, median and optimality gap (``METRIC_NAMES`` order) of ``scores: (runs, tasks)``.

    Returns a float array of shape ``(4,)``. ``gamma`` is the optimality-gap threshold (1 for
    scores normalised so that 1 means solved / human level).
    """
    scores = _check(scores)
    return np.array([rly_metrics.aggregate_iqm(scores), rly_metrics.aggregate_mean(scores),
                     rly_metrics.aggregate_median(scores),
                     rly_metrics.aggregate_optimality_gap(scores, gamma)], dtype=float)


def stratified_bootstrap(scores, func: Callable[[np.ndarray], np.ndarray], reps: int = 2000,
                         seed=0) -> np.ndarray:
    """``func`` on ``reps`` stratified bootstrap replicates of ``scores: (runs, tasks)``.

    Replicate ``r`` is ``scores[idx[r, n, m], m]`` with ``idx`` drawn uniformly from ``range(runs)``
    independently for every (run, task) cell, i.e. runs resampled within each task (rliable's
    ``StratifiedBootstrap``). ``func`` maps a matrix to a scalar or a 1-D array of ``K`` values;
    returns ``(reps, K)``. ``seed``: an int or a ``numpy.random.RandomState`` (advanced in place).
    """
    scores = _check(scores)
    runs, tasks = scores.shape
    idx = _rng(seed).randint(0, runs, size=(reps, runs, tasks))
    cols = np.arange(tasks)
    return np.stack([np.atleast_1d(np.asarray(func(scores[idx[r], cols]), dtype=float))
                     for r in range(reps)])


def interval_estimates(score_dict: Mapping[str, np.ndarray], func: Callable | None = None,
                       reps: int = 2000, confidence: float = 0.95, seed=0, gamma: float = 1.0):
    """Point estimates and stratified-bootstrap percentile intervals, per method.

    ``score_dict``: ``{method: (runs, tasks)}``. ``func`` maps a matrix to ``K`` values (default:
    :func:`aggregate_metrics`, ``K = 4``, with ``gamma``). Returns ``(points, intervals)``:
    ``points[method]`` has shape ``(K,)``, ``intervals[method]`` shape ``(2, K)`` (row 0 lower, row 1
    upper bound), the layout of ``rliable.library.get_interval_estimates``. One ``RandomState``
    made from ``seed`` serves the methods in ``score_dict`` order, so a fixed seed fixes every
    interval.
    """
    func = func or (lambda s: aggregate_metrics(s, gamma))
    rng = _rng(seed)
    tail = 100 * (1 - confidence) / 2
    points, intervals = {}, {}
    for method, scores in score_dict.items():
        points[method] = np.atleast_1d(np.asarray(func(_check(scores)), dtype=float))
        boot = stratified_bootstrap(scores, func, reps, rng)
        intervals[method] = np.percentile(boot, [tail, 100 - tail], axis=0)
    return points, intervals


def performance_profile(score_dict: Mapping[str, np.ndarray], taus, use_score_distribution: bool = True,
                        reps: int = 2000, confidence: float = 0.95, seed=0):
    """Performance profiles (rliable's ``create_performance_profile``) with bootstrap intervals.

    For each threshold ``tau`` in ``taus: (T,)`` the profile is the fraction of all runs x tasks
    scores above ``tau`` (``use_score_distribution=True``, rliable's default) or the fraction of
    tasks whose mean over runs is above ``tau``. Returns ``(profiles, intervals)``:
    ``profiles[method]`` of shape ``(T,)``, ``intervals[method]`` of shape ``(2, T)``.
    """
    taus = np.asarray(taus, dtype=float)
    dist = score_distribution if use_score_distribution else average_score_distribution
    return interval_estimates(score_dict, func=lambda s: dist(s, taus), reps=reps,
                              confidence=confidence, seed=seed)


def score_matrix(df, method_cols=("agent", "variant"), score_col: str = "episode_return",
                 task_col: str = "task", run_col: str = "seed", drop_incomplete: bool = False,
                 tasks=None) -> dict[str, np.ndarray]:
    """``{method: (runs, tasks)}`` from a long DataFrame of final scores (one row per run and task).

    ``method_cols`` names the columns that make a method (joined with ``+``, e.g. ``sac+dr2``);
    ``run_col`` values (seeds) are the runs, in sorted order; tasks are the columns, in sorted order
    (or the order of ``tasks``). Every method must have every task: a missing (method, task) raises
    ValueError naming it. Within a method every task needs the same seeds; a seed missing on some
    task raises, naming it, unless ``drop_incomplete`` keeps only the seeds present on every task.
    Several rows for one (method, task, seed) raise: pass one final score per run.
    """
    method_cols = [method_cols] if isinstance(method_cols, str) else list(method_cols)
    need = set(method_cols) | {score_col, task_col, run_col}
    if need - set(df.columns):
        raise ValueError(f"score_matrix needs columns {sorted(need)}; missing {sorted(need - set(df.columns))}")
    keys = [task_col, run_col]
    label = df[method_cols].astype(str).agg("+".join, axis=1)
    dup = df.assign(_method=label).duplicated(["_method", *keys], keep=False)
    if dup.any():
        first = df[dup].iloc[0]
        raise ValueError(f"several rows for one run ({label[dup].iloc[0]}, {first[task_col]}, "
                         f"{run_col} {first[run_col]}); pass one final score per run")
    tasks = sorted(df[task_col].unique()) if tasks is None else list(tasks)
    problems, out = [], {}
    for method in sorted(label.unique()):
        rows = df[label == method]
        seeds_by_task = {t: set(rows.loc[rows[task_col] == t, run_col]) for t in tasks}
        absent = [t for t in tasks if not seeds_by_task[t]]
        if absent:
            problems.append(f"{method} has no run on task(s) {', '.join(map(str, absent))}")
            continue
        common = set.intersection(*seeds_by_task.values())
        if not common:
            problems.append(f"{method} has no {run_col} that ran on every task")
            continue
        for t in tasks:
            if seeds_by_task[t] - common and not drop_incomplete:
                others = sorted(seeds_by_task[t] - common)
                problems.append(f"{method}: {run_col} {others} ran on {t} but not on every task")
        wide = rows.pivot(index=run_col, columns=task_col, values=score_col)
        out[method] = wide.loc[sorted(common), tasks].to_numpy(float)
    if problems:
        raise ValueError("score matrices do not align: " + "; ".join(problems))
    return out
