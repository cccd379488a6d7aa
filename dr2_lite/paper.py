"""The paper's own numbers (Tables 1-3) as data, and the human-normalised score of Table 1.

The CSVs live in ``data/paper/`` (see its README for where each number came from). Everything here
reads them; no number from the paper is typed into code. Ground floor: imports nothing of ours.

    from dr2_lite import paper
    paper.paper_table("dmc")                     # Table 2, long format
    paper.human_normalized_score(1144.3, "Alien")  # DR2 on Alien, Table 1
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

#: The tables ship inside the package (package data, so an installed wheel has them); in a checkout
#: ``data/paper`` is a link to this folder.
PAPER_DIR = Path(__file__).resolve().parent / "data" / "paper"

#: Table name -> file in PAPER_DIR, and what it holds.
TABLES = {
    "atari100k": "atari100k.csv",  # Table 1 cells: game,method,score,mark (Human and Random are methods)
    "atari100k_aggregates": "atari100k_aggregates.csv",  # Table 1 printed Mean/Median HNS rows
    "dmc": "dmc.csv",  # Table 2 cells: benchmark,task,method,mean,std,mark
    "dmc_aggregates": "dmc_aggregates.csv",  # Table 2 printed "Mean Score" rows
    "dmcgb": "dmcgb.csv",  # Table 3 cells: setting,task,method,mean,std,mark
}


@lru_cache(maxsize=None)
def _read(name: str) -> pd.DataFrame:
    path = PAPER_DIR / TABLES[name]
    if not path.is_file():
        raise FileNotFoundError(
            f"paper table {name!r} not found at {path}. dr2_lite.paper reads data/paper/ from a source "
            "checkout (dr2_lite/ and data/ side by side, package installed with `pip install -e .`)."
        )
    # keep_default_na=False: an empty `mark` stays "" (no mark), not NaN.
    return pd.read_csv(path, keep_default_na=False)


def paper_table(name: str) -> pd.DataFrame:
    """One of the paper's tables as a long-format DataFrame (a fresh copy each call).

    ``"atari100k"`` is Table 1, ``"dmc"`` Table 2 (DMC-100k and DMC-500k), ``"dmcgb"`` Table 3;
    ``"atari100k_aggregates"`` and ``"dmc_aggregates"`` are the aggregate rows printed under Tables 1
    and 2. The paper's "Ours" is named ``DR2``; ``mark`` is ``best`` (bold), ``second`` (underlined)
    or ``""``.
    """
    if name not in TABLES:
        raise ValueError(f"unknown paper table {name!r}; valid: {', '.join(TABLES)}")
    return _read(name).copy()


@lru_cache(maxsize=None)
def _human_random() -> pd.DataFrame:
    """Per game (Table 1 order) the Human and Random scores: index game, columns Human, Random."""
    t = _read("atari100k")
    wide = t[t.method.isin(["Human", "Random"])].pivot(index="game", columns="method", values="score")
    return wide.loc[pd.unique(t.game)]


def atari_games() -> list[str]:
    """The 26 Atari-100k games of Table 1, in the table's order."""
    return list(_human_random().index)


def _check_games(games) -> None:
    unknown = sorted(set(games) - set(_human_random().index))
    if unknown:
        raise ValueError(f"unknown Atari game(s) {unknown}; valid (Table 1): {', '.join(atari_games())}")


def human_normalized_score(score, game: str):
    """Human-normalised score (HNS) of Table 1: ``(score - Random) / (Human - Random)``.

    ``score`` is a scalar or an array of raw game scores for one ``game`` (a Table 1 name such as
    ``"KungFuMaster"``); Human and Random come from Table 1. Returns a float for a scalar, else an
    array of the same shape.
    """
    _check_games([game])
    human, random = _human_random().loc[game, ["Human", "Random"]]
    hns = (np.asarray(score, dtype=float) - random) / (human - random)
    return float(hns) if hns.ndim == 0 else hns


def hns_table(scores: pd.DataFrame) -> pd.DataFrame:
    """``scores`` (long format with columns ``game, method, score``; more columns and rows per seed are
    fine) with an ``hns`` column added, normalised with Table 1's Human and Random scores.

    ``hns_table(paper_table("atari100k"))`` gives the HNS of every cell of Table 1.
    """
    missing = {"game", "method", "score"} - set(scores.columns)
    if missing:
        raise ValueError(f"scores needs columns game, method, score; missing {sorted(missing)}")
    _check_games(scores.game.unique())
    ref = _human_random().loc[scores.game]
    out = scores.copy()
    out["hns"] = (scores.score.to_numpy(float) - ref.Random.to_numpy()) / (ref.Human - ref.Random).to_numpy()
    return out


def hns_aggregates(scores: pd.DataFrame) -> pd.DataFrame:
    """Mean and median HNS per method over games, as in Table 1's last two rows.

    ``scores`` is long format (``game, method, score``, or already with ``hns``). Several rows for one
    (method, game), e.g. seeds, are first averaged into one HNS per game; the statistics are then taken
    over the games present. Returns ``method, statistic, value`` with statistic ``mean_hns`` /
    ``median_hns``, the layout of ``paper_table("atari100k_aggregates")``; methods in first-seen order.
    """
    if "hns" not in scores.columns:
        scores = hns_table(scores)
    per_game = scores.groupby(["method", "game"], sort=False).hns.mean()
    by_method = per_game.groupby(level="method", sort=False)
    stats = pd.DataFrame({"mean_hns": by_method.mean(), "median_hns": by_method.median()})
    long = stats.reset_index().melt(id_vars="method", var_name="statistic", value_name="value")
    return long.reset_index(drop=True)


def dr2_gap(tasks, benchmark: str = "dmc100k", base: str = "PlayVirtual") -> pd.DataFrame:
    """What the paper reports for DR2 against its base on DMC ``tasks`` (Table 2): one row per task it
    tabulates, ``task, base_mean, base_std, dr2_mean, dr2_std, gap`` (DR2 minus base) and ``within_std``
    (the gap is no larger than the larger of the two seed stds: the paper shows no gain there). Tasks the
    table lacks are left out. The context a small-budget DR2-vs-base result should be read in."""
    dmc = paper_table("dmc")
    if benchmark not in set(dmc["benchmark"]):
        raise ValueError(f"unknown benchmark {benchmark!r}; Table 2 has {', '.join(sorted(set(dmc['benchmark'])))}")
    rows = dmc[(dmc["benchmark"] == benchmark) & dmc["task"].isin(list(tasks))]
    out = []
    for task, r in rows.groupby("task"):
        r = r.set_index("method")
        if not {base, "DR2"} <= set(r.index):
            continue
        gap = float(r.loc["DR2", "mean"] - r.loc[base, "mean"])
        out.append({"task": task, "base_mean": float(r.loc[base, "mean"]), "base_std": float(r.loc[base, "std"]),
                    "dr2_mean": float(r.loc["DR2", "mean"]), "dr2_std": float(r.loc["DR2", "std"]), "gap": gap,
                    "within_std": abs(gap) <= max(float(r.loc[base, "std"]), float(r.loc["DR2", "std"]))})
    return pd.DataFrame(out, columns=["task", "base_mean", "base_std", "dr2_mean", "dr2_std", "gap", "within_std"])
