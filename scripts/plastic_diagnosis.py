"""Why the first ``plastic`` base (SAM's radius 0.1) did not learn like its ``drq_eps`` parent at ``small``
(issue 54): PLASTIC's SAM changed one way at a time, on RoadRunner seed 1, over the first 40k frames (10k
agent steps).

    python scripts/plastic_diagnosis.py --collect   # copy the finished runs of runs/plastic-abl/ in first
    python scripts/plastic_diagnosis.py             # the reading, from the committed copies
    python scripts/plastic_diagnosis.py --game KungFuMaster   # the second study (below)

Arms: the committed ``drq_eps`` base run of RoadRunner seed 1 and the first ``plastic`` base run (``first_build/``,
``sam_rho`` 0.1, 100k frames), their first 10k agent steps (same seed, same warm-up, so the same first 1600 random
agent steps); and the 40k-frame runs (``runs/<name>/``) of that first build with one change: ``nosam`` SAM's radius
1e-9 (SAM off, its cost kept), ``rho001`` radius 0.01 (PLASTIC's DMC value, the default since), ``c51`` PLASTIC's
own C51 loss in place of DrQ(eps)'s Huber loss, radius 0.1; and, run later at 100k frames, ``rr_modelnorm`` PLASTIC's
own SAM (``sam_norm=model``) at 0.1. Read per arm: the mean training return per life in bins
of 2500 agent steps, the mean ``q_mean`` of the last bin, and the greedy evaluation at the end of the ablations' 40k
frames (the committed runs were evaluated at 50k frames: that is shown, and named). One seed on one game: a
diagnosis of what stalls learning, not a comparison of methods. ``reading.txt`` and ``training_returns.png`` are
written beside the runs. How far SAM moves the encoder under PLASTIC's own normalisation (over the whole model's
gradient): ``scripts/measure_sam_radius.py``.

``--game KungFuMaster``: why the base at radius 0.01 still did not learn on KungFuMaster seed 1 (its encoder
collapsed, ``scripts/encoder_collapse.py``). Arms over the whole ``small`` run (25k agent steps, 100k frames):
``drq_eps``'s committed base runs of seeds 1 and 2, the grid's ``plastic`` base runs (``../runs/<cpu>/``), and
seed 1 with one change: ``kfm_noreset`` no head reset (``reset_every`` 1000000), ``kfm_samoff`` SAM off (radius
1e-9), ``kfm_modelnorm`` PLASTIC's own SAM (``sam_norm=model``: encoder and head ascended, normed over both) at its
Atari radius 0.1. Read per arm as above, with the final greedy evaluation (100k frames); written to
``reading_kungfumaster.txt`` and ``training_returns_kungfumaster.png``. The ablations' runs are copied in by
hand (``runs/kfm_*``, the commands in the folder's README).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dr2_lite.experiments import collect_runs  # noqa: E402
from dr2_lite.results import read_csv, read_json, run_finished  # noqa: E402

OUT = ROOT / "data" / "results" / "plugin_bases_small" / "plastic_diagnosis"
SWEEP = ROOT / "runs" / "plastic-abl"
COMMITTED = {
    "drq_eps (the parent)": ROOT / "data/results/atari_base_choice/runs/drq_eps-base/RoadRunner/seed1",
    "plastic, SAM rho 0.1 (first build)": OUT / "first_build/plastic-base/RoadRunner/seed1",
}
ABLATIONS = {"nosam": "plastic, SAM off (rho 1e-9)", "rho001": "plastic, SAM rho 0.01",
             "c51": "plastic, SAM rho 0.1, C51 loss",
             "rr_modelnorm": "plastic, PLASTIC's SAM (sam_norm model, rho 0.1)"}
BIN, LAST_AGENT_STEP = 2500, 10_000
DRQ_KFM = ROOT / "data/results/atari_base_choice/runs/drq_eps-base/KungFuMaster"
#: The studies by game: committed arms (label -> a run folder or a glob under ``plugin_bases_small``), the
#: ablations under ``runs/`` (name -> label), the agent steps read, which evaluation, the outputs' suffix, the
#: seeds read and the reading's scope.
STUDIES = {
    "RoadRunner": dict(committed=COMMITTED, ablations=ABLATIONS, last_agent_step=LAST_AGENT_STEP, evaluation="first",
                       suffix="", seeds="seed 1", scope="One seed", title="RoadRunner seed 1: plastic's SAM, one change at a time"),
    "KungFuMaster": dict(
        committed={"drq_eps seed 1 (the parent)": DRQ_KFM / "seed1", "drq_eps seed 2": DRQ_KFM / "seed2",
                   "plastic seed 1 (grid)": "runs/*/plastic-base/KungFuMaster/seed1",
                   "plastic seed 2 (grid)": "runs/*/plastic-base/KungFuMaster/seed2"},
        ablations={"kfm_noreset": "plastic seed 1, no head reset", "kfm_samoff": "plastic seed 1, SAM off (rho 1e-9)",
                   "kfm_modelnorm": "plastic seed 1, PLASTIC's SAM (sam_norm model, rho 0.1)"},
        last_agent_step=25_000, evaluation="last", suffix="_kungfumaster",
        seeds="seeds 1-2", scope="One or two seeds",
        title="KungFuMaster: plastic (rho 0.01) beside drq_eps, one change at a time"),
}


def arms(study: dict) -> dict[str, Path]:
    """Label -> run folder, the committed runs first (those finished), then the ablations that are in."""
    found = {}
    for label, where in study["committed"].items():
        runs = sorted(OUT.parent.glob(where)) if isinstance(where, str) else [where]
        found.update({label: run for run in runs if run_finished(run)})
    found.update({label: OUT / "runs" / name for name, label in study["ablations"].items()
                  if run_finished(OUT / "runs" / name)})
    return found


def reading(runs: dict[str, Path], game: str = "RoadRunner") -> list[str]:
    study = STUDIES[game]
    last = study["last_agent_step"]
    head = ("arm | " + " | ".join(f"return/life {a / 1000:g}-{(a + BIN) / 1000:g}k" for a in range(0, last, BIN))
            + " | q_mean | greedy evaluation | CPU")
    lines = [f"plastic diagnosis, {game} {study['seeds']}, first {last} agent steps; training return per life "
             f"(mean over the bin's lives), q_mean over the last bin, greedy evaluation ({study['evaluation']})", head]
    for label, run in runs.items():
        train = read_csv(run / "train.csv")
        train = train[train["agent_step"] < last]
        bins = train.groupby(train["agent_step"] // BIN)["episode_return"].mean()
        q = train[train["agent_step"] >= last - BIN]["q_mean"].mean()
        ev = read_csv(run / "eval.csv")
        ev = ev[ev["env_step"] > 0].iloc[0 if study["evaluation"] == "first" else -1]
        cpu = read_json(run / "config.json")["provenance"]["cpu"]
        cells = " | ".join(f"{bins.get(i, float('nan')):.2f}" for i in range(last // BIN))
        lines.append(f"{label} | {cells} | {q:.3f} | at {int(ev['env_step'])} frames "
                     f"{ev['episode_return']:.1f} (one action on {ev['top_action_share']:.1%} of steps) | {cpu}")
    missing = [label for label in [*study["committed"], *study["ablations"].values()] if label not in runs]
    if missing:
        lines.append("not in yet: " + ", ".join(missing))
    lines.append(f"{study['scope']} on one game: a diagnosis of what "
                 "stalls learning, not a comparison of methods.")
    return lines


def plot(runs: dict[str, Path], path: Path, game: str = "RoadRunner") -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, run in runs.items():
        train = read_csv(run / "train.csv")
        train = train[train["agent_step"] < STUDIES[game]["last_agent_step"]]
        ax.plot(train["agent_step"], train["episode_return"].rolling(10, min_periods=1).mean(), label=label)
    ax.set(xlabel="agent step", ylabel="training return per life (clipped; mean of 10)",
           title=STUDIES[game]["title"])
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--collect", action="store_true", help="copy the finished runs of runs/plastic-abl/ in first")
    parser.add_argument("--game", choices=sorted(STUDIES), default="RoadRunner", help="which study (docstring)")
    args = parser.parse_args(argv)
    if args.collect:
        collect_runs(SWEEP, OUT / "runs")
    runs, suffix = arms(STUDIES[args.game]), STUDIES[args.game]["suffix"]
    lines = reading(runs, args.game)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"reading{suffix}.txt").write_text("\n".join(lines) + "\n")
    plot(runs, OUT / f"training_returns{suffix}.png", args.game)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
