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
import dataclasses
from typing import Callable, Mapping

import numpy as np
from rliable import library as rly_library
from rliable import metrics as rly_metrics
from scipy import stats as scipy_stats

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


# --- Paired seed-level comparison and power (issue 49) ------------------------------------------------
# Two variants trained on the same (task, seed) grid are compared by the per-seed difference of their
# final scores: the seed is the unit of replication, never one run's evaluation episodes (those measure
# evaluation noise: see :func:`score_gap`). The interval is over seeds.


@dataclasses.dataclass(frozen=True)
class PairedComparison:
    """``other - base`` per seed, summarised over seeds (what :func:`paired_comparison` returns).

    ``seeds`` and ``diffs`` are aligned, in sorted seed order. ``t_low, t_high``: the 95 % t interval of
    the mean difference (``confidence`` in general); ``boot_low, boot_high``: the percentile bootstrap
    over seeds (``scipy.stats.bootstrap``). ``ahead`` / ``behind`` / ``ties``: the sign count.
    ``base_mean``, ``other_mean``: each variant's mean over the same seeds.
    """

    seeds: tuple
    diffs: tuple
    base_mean: float
    other_mean: float
    mean: float
    sd: float
    t_low: float
    t_high: float
    boot_low: float
    boot_high: float
    ahead: int
    behind: int
    ties: int
    confidence: float = 0.95

    @property
    def n(self) -> int:
        return len(self.diffs)

    def verdict(self, what: str = "the other variant", pairs: str = "seeds") -> str:
        """Which side of 0 the t interval lies on, or that it covers 0 (the data fit either sign)."""
        if self.t_low > 0:
            return f"{what} above its base: the {self.confidence:.0%} t interval over {pairs} lies above 0"
        if self.t_high < 0:
            return f"{what} below its base: the {self.confidence:.0%} t interval over {pairs} lies below 0"
        return (f"no difference detected over {self.n} {pairs}: the {self.confidence:.0%} interval covers 0, "
                "so the data fit any effect inside it")

    def line(self, fmt: str = "+.1f", pairs: str = "paired seeds") -> str:
        """One line: mean difference, both intervals, sign count, spread. Under 10 seeds the bootstrap is
        flagged: resampling a handful of differences cannot reach past them, so its interval is too narrow."""
        caution = f"; too narrow under 10 {pairs.split()[-1]}, read t" if self.n < 10 else ""
        return (f"{self.mean:{fmt}} (t [{self.t_low:{fmt}}, {self.t_high:{fmt}}], bootstrap "
                f"[{self.boot_low:{fmt}}, {self.boot_high:{fmt}}]{caution}) over {self.n} {pairs}; ahead on "
                f"{self.ahead} of {self.n}; sd of the differences {self.sd:.3g}")


class PairingError(ValueError):
    """Two variants cannot be compared seed by seed: no shared seed, or fewer than two."""


def pair_by_seed(base: Mapping, other: Mapping) -> tuple[list, list]:
    """The seeds both mappings (``{seed: score}``) hold, sorted, and the seeds only one holds.

    Raises :class:`PairingError` when they share none."""
    common = sorted(set(base) & set(other))
    unpaired = sorted(set(base) ^ set(other))
    if not common:
        raise PairingError(f"the two variants share no seed (base: {sorted(base)}, other: {sorted(other)})")
    return common, unpaired


def paired_comparison(base: Mapping, other: Mapping, confidence: float = 0.95, reps: int = 10_000,
                      seed: int = 0) -> PairedComparison:
    """``other - base``, paired by seed: the mean difference with a t and a bootstrap interval over seeds.

    ``base``, ``other``: ``{seed: final score}``. Only the seeds both hold are used (no interval is ever
    computed from unpaired runs); :func:`pair_by_seed` names the rest. Needs at least two shared seeds:
    one seed gives a difference but no spread, so it raises :class:`PairingError` ("one seed: no
    comparison across seeds"). The t interval is ``mean +- t_{n-1} sd / sqrt(n)``
    (``scipy.stats.ttest_1samp``); the bootstrap resamples the seeds' differences (``scipy.stats.bootstrap``,
    percentile method, ``reps`` resamples, ``random_state=seed``). The t interval is the one to decide
    by: a bootstrap over a few seeds can only land between the differences seen (with two seeds, on them
    and their mean), so it is far too narrow under about 10 seeds.
    """
    common, _ = pair_by_seed(base, other)
    if len(common) < 2:
        raise PairingError(f"one seed ({common[0]}) in common: no comparison across seeds")
    b = np.array([float(base[s]) for s in common])
    o = np.array([float(other[s]) for s in common])
    if not (np.isfinite(b).all() and np.isfinite(o).all()):
        raise ValueError("a score is not finite: no interval from a NaN or infinite score")
    d = o - b
    if np.ptp(d) == 0:  # every difference equal: no spread, so both intervals are that difference
        t_ci = boot = (float(d[0]), float(d[0]))
    else:
        ci = scipy_stats.ttest_1samp(d, 0.0).confidence_interval(confidence)
        t_ci = (float(ci.low), float(ci.high))
        res = scipy_stats.bootstrap((d,), np.mean, n_resamples=reps, confidence_level=confidence,
                                    method="percentile", random_state=seed)
        boot = (float(res.confidence_interval.low), float(res.confidence_interval.high))
    return PairedComparison(seeds=tuple(common), diffs=tuple(float(x) for x in d), base_mean=float(b.mean()),
                            other_mean=float(o.mean()), mean=float(d.mean()), sd=float(d.std(ddof=1)),
                            t_low=t_ci[0], t_high=t_ci[1], boot_low=boot[0], boot_high=boot[1],
                            ahead=int((d > 0).sum()), behind=int((d < 0).sum()), ties=int((d == 0).sum()),
                            confidence=confidence)


def _check_effect(effect: float, sd: float, alpha: float, power: float) -> None:
    for name, value in (("effect", effect), ("sd", sd)):
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{name} must be a finite number > 0; got {value!r}")
    if not 0 < alpha < 1 or not 0 < power < 1:
        raise ValueError(f"alpha and power must lie in (0, 1); got alpha {alpha!r}, power {power!r}")


def _t_test_power(df: int, nc: float, alpha: float) -> float:
    """P(|T| > t_crit) for a noncentral t with ``df`` degrees of freedom and noncentrality ``nc``."""
    crit = scipy_stats.t.ppf(1 - alpha / 2, df)
    p = scipy_stats.nct.sf(crit, df, nc) + scipy_stats.nct.cdf(-crit, df, nc)
    return float(p) if np.isfinite(p) else 1.0  # scipy's nct gives NaN far in the tail, where the power is 1


def paired_power(effect: float, sd: float, n: int, alpha: float = 0.05) -> float:
    """Power of the two-sided paired t test with ``n`` seeds to detect a mean difference ``effect`` when the
    per-seed differences have standard deviation ``sd`` (noncentral t, ``n - 1`` degrees of freedom)."""
    _check_effect(effect, sd, alpha, 0.5)
    return _t_test_power(n - 1, effect / (sd / np.sqrt(n)), alpha)


def two_sample_power(effect: float, sd: float, n: int, alpha: float = 0.05) -> float:
    """Power of the two-sided two-sample t test with ``n`` runs per arm, both arms of standard deviation ``sd``
    (the pooled one), to detect a gap ``effect`` between their means (noncentral t, ``2n - 2`` d.o.f.)."""
    _check_effect(effect, sd, alpha, 0.5)
    return _t_test_power(2 * n - 2, effect / (sd * np.sqrt(2 / n)), alpha)


def seeds_needed(effect: float, sd: float, power: float = 0.8, alpha: float = 0.05, paired: bool = True,
                 max_seeds: int = 100_000) -> int:
    """The fewest seeds (per arm) for which the two-sided t test at ``alpha`` has at least ``power`` to
    detect ``effect``.

    ``paired=True``: the paired test, ``sd`` the standard deviation of the per-seed differences (what a
    comparison on one seed grid has; at least 2 seeds). ``paired=False``: two independent arms of ``n``
    runs each with common standard deviation ``sd`` (what a paper's "mean +- std over seeds" per method
    allows; pool two stated deviations as ``sqrt((s1^2 + s2^2) / 2)``). Returns ``max_seeds + 1`` past it.
    Known values: a standardised effect ``effect / sd`` of 1.0 needs 10 paired seeds or 17 per arm, 0.5
    needs 34 paired or 64 per arm (Cohen, 1988; G*Power).
    """
    _check_effect(effect, sd, alpha, power)
    f = paired_power if paired else two_sample_power
    lo, hi = 2, 2
    while f(effect, sd, hi, alpha) < power:  # double, then bisect: power grows with n
        lo, hi = hi, hi * 2
        if hi > max_seeds:
            return max_seeds + 1
    while lo < hi:
        mid = (lo + hi) // 2
        if f(effect, sd, mid, alpha) >= power:
            hi = mid
        else:
            lo = mid + 1
    return hi
