"""dr2_lite.stats on tiny hand-made score matrices (runs x tasks) with hand-computed values."""
import numpy as np
import pandas as pd
import pytest

from dr2_lite import stats

# 4 runs x 3 tasks. Sorted, the 12 scores are 0 0 0 .1 .2 .2 .3 .5 .5 .9 .9 2; the IQM drops 3 at
# each end: mean(.1 .2 .2 .3 .5 .5) = 0.3. Task means .45 .85 .1: mean 1.4/3, median .45.
# Optimality gap (gamma 1): the 2.0 clips to 1, sum 4.6 over 12 cells: 1 - 4.6/12.
S = np.array([[0.1, 0.0, 0.0],
              [0.3, 0.5, 0.0],
              [0.5, 0.9, 0.2],
              [0.9, 2.0, 0.2]])


def test_aggregate_metrics_by_hand():
    iqm, mean, median, gap = stats.aggregate_metrics(S)
    assert iqm == pytest.approx(0.3)
    assert mean == pytest.approx(1.4 / 3)
    assert median == pytest.approx(0.45)
    assert gap == pytest.approx(1 - 4.6 / 12)
    assert stats.METRIC_NAMES == ("IQM", "Mean", "Median", "Optimality Gap")


def test_iqm_of_4x2():
    # 8 scores 1..8: drop 1, 2 and 7, 8 -> mean(3, 4, 5, 6) = 4.5
    assert stats.aggregate_metrics(np.arange(1.0, 9.0).reshape(4, 2))[0] == 4.5


def test_optimality_gap_gamma():
    # gamma 0.5: clipped scores sum to .1+.3+.5+.5 + 0+.5+.5+.5 + 0+0+.2+.2 = 3.3
    assert stats.aggregate_metrics(S, gamma=0.5)[3] == pytest.approx(0.5 - 3.3 / 12)


def test_bootstrap_constant_runs_collapse_to_point():
    same = np.array([[0.2, 0.7], [0.2, 0.7], [0.2, 0.7]])
    points, intervals = stats.interval_estimates({"a": same}, reps=50, seed=0)
    assert intervals["a"].shape == (2, 4)
    np.testing.assert_allclose(intervals["a"][0], points["a"])
    np.testing.assert_allclose(intervals["a"][1], points["a"])


def test_bootstrap_two_runs_one_task_spans_both():
    # Replicate means are 0, .5, 1 with chances 1/4, 1/2, 1/4: the 2.5% and 97.5% points are 0 and 1.
    points, intervals = stats.interval_estimates({"a": np.array([[0.0], [1.0]])}, func=lambda s: s.mean(),
                                                 reps=2000, seed=3)
    assert points["a"][0] == 0.5
    np.testing.assert_array_equal(intervals["a"][:, 0], [0.0, 1.0])


def test_intervals_are_rliables_stratified_bootstrap_seeded_without_moving_the_global_rng():
    from rliable import library
    scores = np.array([[0.0, 10.0], [1.0, 11.0], [0.5, 12.0]])
    per_task_mean = lambda s: s.mean(axis=0)  # noqa: E731
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    points, intervals = stats.interval_estimates({"a": scores}, func=per_task_mean, reps=300, seed=1)
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # the caller's stream did not move
    lo, hi = intervals["a"]
    assert 0 <= lo[0] <= hi[0] <= 1 and 10 <= lo[1] <= hi[1] <= 12  # each task only ever sees its own runs
    np.random.seed(1)  # the same call straight to rliable, seeded the way stats seeds it
    _, direct = library.get_interval_estimates({"a": scores}, per_task_mean, reps=300)
    np.testing.assert_array_equal(intervals["a"], direct["a"])
    _, again = stats.interval_estimates({"a": scores}, func=per_task_mean, reps=300, seed=1)
    _, other = stats.interval_estimates({"a": scores}, func=per_task_mean, reps=300, seed=2)
    np.testing.assert_array_equal(intervals["a"], again["a"])
    assert not np.array_equal(intervals["a"], other["a"])
    with pytest.raises(TypeError, match="seed must be an int"):
        stats.interval_estimates({"a": scores}, seed=np.random.RandomState(0))


def test_performance_profile_by_hand():
    taus = [0.0, 0.25, 1.0]
    profiles, intervals = stats.performance_profile({"a": S}, taus, reps=20, seed=0)
    # fraction of the 12 scores strictly above tau: 9, 6 (.3 .5 .9, .5 .9 2) and 1 of 12
    np.testing.assert_allclose(profiles["a"], [9 / 12, 6 / 12, 1 / 12])
    assert intervals["a"].shape == (2, 3)
    avg, _ = stats.performance_profile({"a": S}, taus, use_score_distribution=False, reps=20, seed=0)
    np.testing.assert_allclose(avg["a"], [1.0, 2 / 3, 0.0])  # task means .45 .85 .1


def _long(rows):
    return pd.DataFrame(rows, columns=["agent", "variant", "task", "seed", "score"])


def test_score_matrix_layout():
    df = _long([("sac", "base", "b", 2, 4.0), ("sac", "base", "a", 1, 1.0), ("sac", "base", "b", 1, 2.0),
                ("sac", "base", "a", 2, 3.0), ("sac", "dr2", "a", 1, 5.0), ("sac", "dr2", "b", 1, 6.0)])
    m = stats.score_matrix(df, score_col="score")
    assert list(m) == ["sac+base", "sac+dr2"]
    np.testing.assert_array_equal(m["sac+base"], [[1.0, 2.0], [3.0, 4.0]])  # rows seeds 1, 2; columns a, b
    np.testing.assert_array_equal(m["sac+dr2"], [[5.0, 6.0]])


def test_score_matrix_says_what_is_missing():
    df = _long([("sac", "base", "a", 1, 1.0), ("sac", "base", "b", 1, 2.0), ("sac", "base", "a", 2, 3.0),
                ("sac", "dr2", "a", 1, 5.0)])
    with pytest.raises(ValueError, match=r"sac\+dr2 has no run on task\(s\) b"):
        stats.score_matrix(df, score_col="score")
    base = df[df.variant == "base"]
    with pytest.raises(ValueError, match=r"seed \[2\] ran on a but not on every task"):
        stats.score_matrix(base, score_col="score")
    np.testing.assert_array_equal(stats.score_matrix(base, score_col="score", drop_incomplete=True)["sac+base"],
                                  [[1.0, 2.0]])
    with pytest.raises(ValueError, match="one final score per run"):
        stats.score_matrix(pd.concat([base, base]), score_col="score")


def test_bad_shape():
    with pytest.raises(ValueError, match=r"\(runs, tasks\)"):
        stats.aggregate_metrics(np.zeros(3))
