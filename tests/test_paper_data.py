"""The paper's Tables 1-3 in data/paper/: shapes, and the printed aggregates recomputed from the cells.

A printed aggregate agrees with its cells if it is the recomputed value rounded to the printed
precision, i.e. within half a unit of the last printed digit. Where it is not, the mismatch is listed
below as a known inconsistency of the paper (see data/paper/README.md); the test fails if a listed one
disappears or an unlisted one appears, so the list stays the truth.
"""
import numpy as np
import pandas as pd
import pytest

from dr2_lite import paper

HNS_TOL = 0.0005 + 1e-9  # HNS printed with 3 decimals
DMC_TOL = 0.05 + 1e-9  # DMC mean scores printed with 1 decimal

# (method, statistic) -> (recomputed, printed)
KNOWN_ATARI_INCONSISTENCIES: dict = {}

# (benchmark, method) -> (recomputed from the six cells, printed "Mean Score")
KNOWN_DMC_INCONSISTENCIES = {
    # Off by more than rounding the integer cells could explain (at most 0.5 + 0.05):
    ("dmc100k", "CCLF"): (717.833, 726.7),
    ("dmc500k", "PSRL"): (898.667, 894.1),
    # Off by 0.07-0.13: more than rounding the mean, less than rounding the cells could explain.
    ("dmc100k", "DR2"): (749.333, 749.2),
    ("dmc500k", "DR2"): (914.167, 914.3),
    ("dmc100k", "PSRL"): (711.167, 711.1),
    ("dmc500k", "MaDi"): (885.167, 885.1),
    ("dmc500k", "TACO"): (887.167, 887.1),
}

ATARI_METHODS = ["Human", "Random", "SimPLe", "CURL", "DrQ", "SPR", "PlayVirtual", "CCLF", "PSRL", "CoIT", "DR2"]
DMC_METHODS = ["DrQ", "SPR", "PlayVirtual", "SVEA", "CCLF", "PSRL", "TACO", "MaDi", "DR2"]
DMCGB_METHODS = ["SAC", "DrQ", "DrQv2", "RAD", "PAD", "SODA", "SVEA", "TLDA", "PIE-G", "EAR", "DR2"]
DMC_TASKS = ["finger_spin", "cartpole_swingup", "reacher_easy", "cheetah_run", "walker_walk", "ball_in_cup_catch"]
DMCGB_TASKS = ["walker_walk", "walker_stand", "ball_in_cup_catch", "finger_spin", "cartpole_swingup", "cheetah_run"]


def _assert_full_grid(t, keys, levels):
    assert len(t) == np.prod([len(v) for v in levels])
    assert not t.duplicated(keys).any()
    for key, values in zip(keys, levels):
        assert list(pd.unique(t[key])) == values, key
    assert set(t["mark"]) <= {"", "best", "second"}


def test_table1_shape():
    t = paper.paper_table("atari100k")
    assert list(t.columns) == ["game", "method", "score", "mark"]
    games = paper.atari_games()
    assert len(games) == 26 and games[0] == "Alien" and games[-1] == "UpNDown"
    assert {"KungFuMaster", "MsPacman", "PrivateEye"} <= set(games)
    _assert_full_grid(t, ["game", "method"], [games, ATARI_METHODS])
    assert not t.loc[t.method.isin(["Human", "Random"]), "mark"].any()
    agg = paper.paper_table("atari100k_aggregates")
    assert len(agg) == 2 * 11 and set(agg.statistic) == {"mean_hns", "median_hns"}


def test_table2_shape():
    t = paper.paper_table("dmc")
    assert list(t.columns) == ["benchmark", "task", "method", "mean", "std", "mark"]
    _assert_full_grid(t, ["benchmark", "task", "method"], [["dmc100k", "dmc500k"], DMC_TASKS, DMC_METHODS])
    assert len(paper.paper_table("dmc_aggregates")) == 2 * 9


def test_table3_shape():
    t = paper.paper_table("dmcgb")
    assert list(t.columns) == ["setting", "task", "method", "mean", "std", "mark"]
    _assert_full_grid(t, ["setting", "task", "method"], [["video_easy", "video_hard"], DMCGB_TASKS, DMCGB_METHODS])


def _mismatches(recomputed: pd.Series, printed: pd.Series, tol: float) -> dict:
    both = pd.concat({"recomputed": recomputed, "printed": printed}, axis=1)
    assert not both.isna().any().any(), "printed and recomputed aggregates cover different methods"
    bad = both[(both.recomputed - both.printed).abs() > tol]
    return {k: (round(r, 3), p) for k, r, p in zip(bad.index, bad.recomputed, bad.printed)}


def test_table1_printed_hns_recomputed():
    recomputed = paper.hns_aggregates(paper.paper_table("atari100k")).set_index(["method", "statistic"]).value
    printed = paper.paper_table("atari100k_aggregates").set_index(["method", "statistic"]).value
    assert _mismatches(recomputed, printed, HNS_TOL) == KNOWN_ATARI_INCONSISTENCIES


def test_table2_printed_mean_score_recomputed():
    recomputed = paper.paper_table("dmc").groupby(["benchmark", "method"])["mean"].mean()
    printed = paper.paper_table("dmc_aggregates").set_index(["benchmark", "method"]).value
    assert _mismatches(recomputed, printed, DMC_TOL) == KNOWN_DMC_INCONSISTENCIES


def test_human_normalized_score_by_hand():
    assert paper.human_normalized_score(1144.3, "Alien") == pytest.approx((1144.3 - 227.8) / (7127.7 - 227.8))
    assert paper.human_normalized_score(4.8, "Pong") == pytest.approx((4.8 + 20.7) / (14.6 + 20.7))
    assert paper.human_normalized_score(16778.0, "KungFuMaster") == pytest.approx(
        (16778.0 - 258.5) / (22736.3 - 258.5))
    got = paper.human_normalized_score(np.array([0.0, 29.6]), "Freeway")  # Random 0.0, Human 29.6
    np.testing.assert_allclose(got, [0.0, 1.0])


def test_hns_table_and_aggregates_on_a_tiny_input():
    scores = pd.DataFrame({"game": ["Pong", "Pong", "Freeway"], "method": ["a", "a", "a"],
                           "score": [14.6, -20.7, 14.8], "seed": [0, 1, 0]})
    t = paper.hns_table(scores)
    np.testing.assert_allclose(t.hns, [1.0, 0.0, 0.5])
    agg = paper.hns_aggregates(scores).set_index("statistic").value
    assert agg["mean_hns"] == pytest.approx(0.5)  # Pong averages its two seeds to 0.5 first
    assert agg["median_hns"] == pytest.approx(0.5)


def test_unknown_names_raise():
    with pytest.raises(ValueError, match="Alien"):
        paper.human_normalized_score(1.0, "Zork")
    with pytest.raises(ValueError, match="Zork"):
        paper.hns_table(pd.DataFrame({"game": ["Zork"], "method": ["x"], "score": [1.0]}))
    with pytest.raises(ValueError, match="atari100k, atari100k_aggregates, dmc"):
        paper.paper_table("table4")


def test_missing_paper_dir_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(paper, "PAPER_DIR", tmp_path / "nowhere")
    paper._read.cache_clear()
    try:
        with pytest.raises(FileNotFoundError, match="data/paper"):
            paper.paper_table("dmc")
    finally:
        paper._read.cache_clear()


def test_dr2_gap_reads_table_2():
    gap = paper.dr2_gap(["cartpole_swingup", "finger_spin", "not_a_task"])
    dmc = paper.paper_table("dmc").query("benchmark == 'dmc100k' and task == 'cartpole_swingup'").set_index("method")
    row = gap.set_index("task").loc["cartpole_swingup"]
    assert list(gap["task"]) == ["cartpole_swingup", "finger_spin"]  # a task Table 2 lacks is left out
    assert (row["base_mean"], row["dr2_mean"]) == (dmc.loc["PlayVirtual", "mean"], dmc.loc["DR2", "mean"])
    assert row["gap"] == dmc.loc["DR2", "mean"] - dmc.loc["PlayVirtual", "mean"]
    assert row["within_std"] == (abs(row["gap"]) <= max(row["base_std"], row["dr2_std"]))
    with pytest.raises(ValueError, match="unknown benchmark 'dmc1m'"):
        paper.dr2_gap(["cartpole_swingup"], benchmark="dmc1m")
