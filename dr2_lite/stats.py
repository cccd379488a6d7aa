"""Aggregate statistics over runs and tasks, as rliable (Agarwal et al., 2021) computes them.

Layout. A score matrix is a numpy array of shape ``(runs, tasks)``: ``scores[n, m]`` is the final
score of run ``n`` (one seed) on task ``m``. A method's matrix has the same number of runs on every
task; different methods may have different numbers of runs but must share the tasks, in the same
column order. ``score_matrix`` builds ``{method: (runs, tasks)}`` from a long DataFrame. Aggregate
metrics should see scores on a common scale (DMC return / 1000, Atari human-normalised score), or
the optimality gap's threshold ``gamma`` and the mean over tasks mean little.

    m = score_matrix(final, method_cols=("agent", "variant"), score_col="normalized")
    points, intervals = interval_estimates(m, reps=2000, seed=0)   # IQM, mean, median, opt. gap

The metrics (``METRICS``) are rliable's own (``rliable.metrics``); the intervals and performance
profiles are ``rliable.library``'s (``get_interval_estimates``, ``create_performance_profile``: a
stratified bootstrap through ``arch``, percentile intervals by default). Two things this module adds:

- seeding. rliable draws its resampling indices with ``np.random.choice``, i.e. from numpy's
  *global* generator; the ``random_state`` it passes to ``arch`` never reaches those draws. So each
  call here seeds the global generator with ``seed`` for the duration of the call and puts the
  caller's global state back afterwards: a fixed ``seed`` fixes every interval, and nobody else's
  random stream moves;
- checks. A score matrix must be 2-D with at least one run and one task (rliable would fail later
  with an index error).

For two single runs, where there is no matrix to bootstrap, :func:`score_gap` gives the gap of two
evaluation means with two standard errors of it.

Pins. ``rliable.library`` imports ``arch``, and every arch before 8.0 fails to import under
pandas 3 (``pandas.util._decorators.deprecate_kwarg`` changed its signature), while arch 8.0 drops
the ``random_state=`` keyword that rliable 1.2.0 passes and every rliable release requires
``arch<8``. ``environment.txt`` therefore pins pandas 2.3.3 (the last 2.x) with arch 7.2.0.
Ground floor: imports nothing of ours.
"""
from __future__ import annotations

import contextlib
from typing import Callable, Mapping

import numpy as np
from rliable import library as rly_library
from rliable import metrics as rly_metrics

#: Metric name -> function of a score matrix (runs, tasks) -> float, in rliable's plotting order.
METRICS: dict[str, Callable[[np.ndarray], float]] = {
    "IQM": rly_metrics.aggregate_iqm,  # mean of the middle 50% of all runs x tasks scores
    "Mean": rly_metrics.aggregate_mean,  # mean over tasks of the per-task mean over runs
    "Median": rly_metrics.aggregate_median,  # median over tasks of the per-task mean over runs
    "Optimality Gap": rly_metrics.aggregate_optimality_gap,  # gamma - mean(min(score, gamma)), gamma=1
}
METRIC_NAMES = tuple(METRICS)


@contextlib.contextmanager
def _global_seed(seed: int):
    """numpy's global generator seeded with ``seed`` inside the block, the caller's state after it."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an int (rliable draws from numpy's global generator); got {seed!r}")
    saved = np.random.get_state()
    np.random.seed(int(seed))
    try:
        yield
    finally:
        np.random.set_state(saved)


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


def interval_estimates(score_dict: Mapping[str, np.ndarray], func: Callable | None = None,
                       reps: int = 2000, confidence: float = 0.95, seed: int = 0, gamma: float = 1.0,
                       method: str = "percentile"):
    """Point estimates and stratified-bootstrap intervals per method: ``rliable.library.get_interval_estimates``.

    ``score_dict``: ``{method: (runs, tasks)}``. ``func`` maps a matrix to ``K`` values (default:
    :func:`aggregate_metrics`, ``K = 4``, with ``gamma``). Each replicate redraws, for every task
    separately, ``runs`` runs with replacement from that task's column (rliable's default,
    ``task_bootstrap=False``); ``method`` is rliable's interval method (``percentile``, ``basic``,
    ``bc``, ``bca``). Returns ``(points, intervals)``: ``points[method]`` of shape ``(K,)``,
    ``intervals[method]`` of shape ``(2, K)`` (row 0 lower, row 1 upper bound). ``seed`` seeds the
    whole call (methods in ``score_dict`` order), so a fixed seed fixes every interval.
    """
    func = func or (lambda s: aggregate_metrics(s, gamma))
    checked = {name: _check(scores) for name, scores in score_dict.items()}
    with _global_seed(seed):
        points, intervals = rly_library.get_interval_estimates(
            checked, lambda s: np.atleast_1d(np.asarray(func(s), dtype=float)), method=method,
            reps=reps, confidence_interval_size=confidence)
    return ({k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in points.items()},
            {k: np.asarray(v, dtype=float).reshape(2, -1) for k, v in intervals.items()})


def performance_profile(score_dict: Mapping[str, np.ndarray], taus, use_score_distribution: bool = True,
                        reps: int = 2000, confidence: float = 0.95, seed: int = 0):
    """Performance profiles with bootstrap intervals: ``rliable.library.create_performance_profile``.

    For each threshold ``tau`` in ``taus: (T,)`` the profile is the fraction of all runs x tasks
    scores above ``tau`` (``use_score_distribution=True``, rliable's default) or the fraction of
    tasks whose mean over runs is above ``tau``. Returns ``(profiles, intervals)``:
    ``profiles[method]`` of shape ``(T,)``, ``intervals[method]`` of shape ``(2, T)``.
    """
    checked = {name: _check(scores) for name, scores in score_dict.items()}
    with _global_seed(seed):
        profiles, intervals = rly_library.create_performance_profile(
            checked, np.asarray(taus, dtype=float), use_score_distribution=use_score_distribution,
            reps=reps, confidence_interval_size=confidence)
    return ({k: np.asarray(v, dtype=float) for k, v in profiles.items()},
            {k: np.asarray(v, dtype=float) for k, v in intervals.items()})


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
