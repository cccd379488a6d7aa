"""The committed DR2-vs-base experiments, each compared seed by seed, as the README's one results table.

    .venv/bin/python scripts/results_table.py [--check]

Every experiment in :data:`COMMITTED` is compared with :func:`dr2_lite.compare.compare` (an Atari one pools
its game x seed pairs in HNS); the pre-registered comparison shows how many of its pairs are in and no
number before its end, as its plan (:mod:`dr2_lite.plans`) says; once its runs match the plan, its
primary metric (the final return, paired by seed) with the plan's decision.

Layer: above ``compare`` and ``plans``; ``scripts/results_table.py`` and notebook 10 call it.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from .compare import RESULTS_DIR, compare, run_scores
from .plans import PlanMismatch, check_plan, load_plan, plan_runs

#: Every committed DR2-vs-base experiment: (experiment, run folders or glob patterns under ``data/results``,
#: how scores pool; :func:`committed_folders`).
#: ``pool`` "hns" pools every game x seed pair on the human-normalised scale (an Atari experiment's one row).
COMMITTED = (
    ("cartpole_small", ("cartpole_small/runs",), None),
    ("bf16_decision (fp32 arm)", ("bf16_decision/runs/amd-epyc-avx2-avx512f-avx512-bf16/fp32",), None),
    ("ablations_small", ("ablations_small/runs",), None),
    ("curl_small", ("curl_small/runs",), None),
    ("svea_small (clean)", ("svea_small/runs",), None),
    ("lab_small (shifted distribution)", ("lab_small/runs",), None),
    ("lab_kinds_small, new kinds (shifted)", ("lab_kinds_small/runs/new", "lab_kinds_small/runs/new_ablations"), None),
    ("lab_kinds_small, current lab (shifted)", ("lab_kinds_small/runs/current", "lab_kinds_small/runs/current_ablations"),
     None),
    ("atari_small", ("atari_small/runs",), "hns"),
    ("atari_base_choice", ("atari_base_choice/runs", "atari_beta_rr/runs"), "hns"),
    ("atari_pv", ("atari_pv/runs",), "hns"),
    ("plugin_bases_small (drm)", ("plugin_bases_small/runs/*/drm-*",), None),
    # the plan's two games; its KungFuMaster base runs (outside the plan, no DR2 arm) are not read
    ("plugin_bases_small (plastic)", ("plugin_bases_small/runs/*/plastic-*/Frostbite",
                                      "plugin_bases_small/runs/*/plastic-*/RoadRunner"), "hns"),
)
PREREGISTERED = "preregistered_cartpole_small"


#: The ``task`` of every pooled pair, so that :func:`compare` reads all of an experiment's games as one task.
POOLED_TASK = "pooled (HNS)"


def pooled_hns(scores: pd.DataFrame) -> pd.DataFrame:
    """``scores`` with every Atari game x seed pair as one unit: ``score`` in HNS, ``task`` :data:`POOLED_TASK`,
    ``seed`` "Game:seed" (so pairs stay paired by game and seed). :func:`games_label` names a comparison's games."""
    from .results import normalized_score

    return scores.assign(score=normalized_score(scores["score"], scores["task"]),
                         seed=[f"{t}:{s}" for t, s in zip(scores["task"], scores["seed"])], task=POOLED_TASK)


def games_label(seeds: str) -> str:
    """"N games (HNS)" for a pooled comparison's ``seeds`` ("Game:seed ..."): N counts the games its pairs come
    from, so a game with base runs only, which adds no pair, is not counted."""
    games = {pair.split(":")[0] for pair in seeds.split()}
    return f"{len(games)} game{'s' * (len(games) != 1)} (HNS)"


def _cell(r) -> str:
    if r.n < 2:
        return f"{r.mean:+.3g} on one seed: no interval"
    return f"{r.mean:+.3g} [{r.t_low:+.3g}, {r.t_high:+.3g}]"


def committed_folders(root: Path, folders) -> list[Path]:
    """The run folders an experiment's ``folders`` name under ``root``: each a path or a glob pattern
    (``plugin_bases_small/runs/*/drm-*``: one base's runs on every CPU kind). Raises FileNotFoundError for
    a pattern that matches nothing, so a moved folder cannot drop out of the table silently."""
    paths = []
    for folder in folders:
        found = sorted(root.glob(folder))
        if not found:
            raise FileNotFoundError(f"no committed run folder matches {folder!r} under {root}")
        paths += found
    return paths


def committed_comparisons(root: str | Path | None = None) -> pd.DataFrame:
    """Every committed experiment's DR2-vs-base comparisons (:func:`compare`'s columns plus ``experiment``,
    ``folder`` and ``pooled``: Atari experiments pool every game x seed pair in HNS), under ``root``
    (default: the checkout's ``data/results``)."""
    root = Path(RESULTS_DIR if root is None else root)
    frames = []
    for name, folders, pool in COMMITTED:
        scores = run_scores(committed_folders(root, folders))
        if pool == "hns":
            scores = pooled_hns(scores)
        rows = compare(scores, reps=2000).assign(experiment=name, folder=f"data/results/{folders[0].split('/')[0]}/",
                                                 pooled=bool(pool))
        if pool == "hns":
            rows["task"] = rows["seeds"].map(games_label)
        frames.append(rows)
    return pd.concat(frames, ignore_index=True)


def results_table(root: str | Path | None = None) -> str:
    """The README's results table (markdown), computed from the committed runs: one row per DR2-vs-base
    comparison of each committed experiment (:func:`committed_comparisons`), with its seeds and the paired
    difference's 95 % t interval over seeds (or "no interval"), then the pre-registered comparison
    (:func:`preregistered_row`)."""
    root = Path(RESULTS_DIR if root is None else root)
    rows = ["| experiment | agent | task | comparison | seeds | DR2 - base: final return (Atari: HNS) [95 % t interval over seeds] | folder |",
            "|---|---|---|---|---|---|---|"]
    for r in committed_comparisons(root).itertuples(index=False):
        seeds = f"{r.n} game x seed pairs" if r.pooled else f"{r.n}"
        rows.append(f"| {r.experiment} | `{r.agent}` | {r.task} | {r.other.split('+', 1)[1]} vs base | {seeds} | "
                    f"{_cell(r)} | `{r.folder}` |")
    plan_path = root / PREREGISTERED / "plan.json"
    if plan_path.is_file():
        rows.append(preregistered_row(plan_path))
    return "\n".join(rows)


def preregistered_row(plan_path: str | Path) -> str:
    """The results-table row of a pre-registered plan: before its runs match the plan, how many of its pairs
    are in and no number; after, the primary metric (final return, paired by seed, 95 % t interval) and the
    plan's decision (helps / hurts / no difference detected)."""
    plan_path = Path(plan_path)
    plan, name = load_plan(plan_path), plan_path.parent.name
    g = plan["grid"]
    have = [p for p in plan_runs(plan, plan_path) if p.exists()]
    done = run_scores(have) if have else pd.DataFrame(columns=["variant", "seed"])
    head = f"| pre-registered ({name}) | `{g['agent']}` | {g['task']} | {g['variants'][1]} vs {g['variants'][0]} |"
    try:
        complete = bool(have) and check_plan(plan, done) is None
    except PlanMismatch:
        complete = False
    if not complete:
        pairs = len(set(done.loc[done["variant"] == g["variants"][0], "seed"])
                    & set(done.loc[done["variant"] == g["variants"][1], "seed"]))
        return (f"{head} {pairs} of {len(g['seeds'])} pairs in | analysed once all are in (`plan.json`) | "
                f"`data/results/{name}/` |")
    r = next(compare(done, reps=2000).itertuples(index=False))
    decision = "helps" if r.t_low > 0 else "hurts" if r.t_high < 0 else "no difference detected"
    return (f"{head} {r.n} (all, as planned) | {_cell(r)}: {decision} (primary metric, `analysis.txt`) | "
            f"`data/results/{name}/` |")


#: The README's results table lies between these two lines; ``scripts/results_table.py`` rewrites it.
TABLE_BEGIN, TABLE_END = "<!-- results-table: python scripts/results_table.py -->", "<!-- /results-table -->"


def with_results_table(text: str, table: str) -> str:
    """``text`` (the README) with the block between ``TABLE_BEGIN`` and ``TABLE_END`` replaced by ``table``."""
    if TABLE_BEGIN not in text or TABLE_END not in text:
        raise ValueError(f"no results-table markers ({TABLE_BEGIN} ... {TABLE_END}) in the text")
    head, rest = text.split(TABLE_BEGIN, 1)
    return head + TABLE_BEGIN + "\n" + table + "\n" + TABLE_END + rest.split(TABLE_END, 1)[1]
