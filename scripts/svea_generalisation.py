"""Issue 26, item 4: SVEA and SVEA + DR2 trained on clean cartpole_swingup, evaluated under distractions.

    .venv/bin/python scripts/svea_generalisation.py train [--seeds 1-2] [--variants base,dr2] [--out DIR]
        [--budget small] [--jobs 2] [--threads-per-job 1]
    .venv/bin/python scripts/svea_generalisation.py evaluate [--out DIR] [--episodes 10]
    .venv/bin/python scripts/svea_generalisation.py collect [--out DIR] [--dest data/results/svea_small]

``train`` is one ``sweep`` (``svea``, variants base and dr2, two one-thread runs at a time; rerun it and
interrupted runs resume from their checkpoints). Where a run folder does not outlive a sitting, train what
fits one (``--seeds 1 --variants dr2 --jobs 1 --threads-per-job 2``), ``evaluate`` it, and commit its copy
(:func:`dr2_lite.experiments.collect_runs` to ``DEST/runs``) before the folder is lost. ``evaluate`` runs
``python -m dr2_lite evaluate DIR`` under clean, ``color_hard`` and the two video proxies (Table 3's
settings; the videos are proxies, ``docs/implementation-details.md``), appending to each run's
``distraction_eval.csv``. ``collect`` copies the finished runs (CSVs and configs) to ``DEST/runs``
(``--out DEST/runs``, the copies committed run by run, is read in place) and writes ``cells.csv`` (mean
return per variant and distraction over seeds, with the share of clean return kept), ``gaps.csv`` (DR2 -
base paired by seed), ``returns.png``, the clean learning curves (``summarize``) and ``reading.txt``,
computed from those numbers, with Table 3's SVEA and DR2 beside each video proxy.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dr2_lite import results  # noqa: E402
from dr2_lite.sweep_grid import grown_seeds, parse_seeds  # noqa: E402

TASK = "cartpole_swingup"
CONDITIONS = ("clean", "color_hard", "video_easy_proxy", "video_hard_proxy")


def sweep_command(out: Path, seeds: list[int], budget: str, variants: str = "base,dr2", jobs: int = 2,
                  threads_per_job: int = 1) -> list[str]:
    """The one ``sweep``: the seeds the folder already holds and these (a sweep folder may only grow)."""
    listed = ",".join(map(str, grown_seeds(out, seeds)))
    return [sys.executable, "-m", "dr2_lite", "sweep", "--out", str(out), "--agents", "svea", "--variants",
            variants, "--tasks", TASK, "--seeds", listed, "--budget", budget, "--jobs", str(jobs),
            "--threads-per-job", str(threads_per_job), "--wait"]


def evaluate_command(out: Path, episodes: int) -> list[str]:
    return [sys.executable, "-m", "dr2_lite", "evaluate", str(out), "--distraction", ",".join(CONDITIONS),
            "--episodes", str(episodes)]


def collect(out: Path, dest: Path) -> str:
    from dr2_lite import generalization as gen
    from dr2_lite import paper, plots
    from dr2_lite.experiments import collect_runs, summarize

    rows = results.load_results(out, kind="distraction_eval")
    rows = rows[rows["finished"]]
    if rows.empty:
        raise SystemExit(f"no finished run under {out} has been evaluated under a distraction: run `evaluate`")
    cells, gaps = gen.generalisation_cells(rows), gen.dr2_gaps(rows)
    dest.mkdir(parents=True, exist_ok=True)
    collect_runs(out, dest / "runs")  # a no-op where ``out`` is those committed copies
    summarize(dest / "runs", dest, title=f"svea vs svea + DR2, {TASK}, clean evaluation")
    cells.to_csv(dest / "cells.csv", index=False)
    gaps.to_csv(dest / "gaps.csv", index=False)
    last = gen.latest_distraction_rows(rows)
    fig, _ = plots.distraction_returns(last, title=f"svea, {TASK}: {last['seed'].nunique()} seed(s), "
                                                   f"{int(last['eval_episodes'].iloc[0])} episodes per bar")
    fig.savefig(dest / "returns.png", dpi=120, bbox_inches="tight")
    text = gen.generalisation_reading(cells, gaps, paper.paper_table("dmcgb"), TASK)
    (dest / "reading.txt").write_text(text + "\n")
    return text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("command", choices=["train", "evaluate", "collect"])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "svea-small",
                        help="runs folder (default: runs/svea-small)")
    parser.add_argument("--seeds", default="1-2", help="train: first-last (default: 1-2)")
    parser.add_argument("--variants", default="base,dr2", help="train: variants (default: base,dr2)")
    parser.add_argument("--budget", default="small", help="train: the budget (default: small; ci to try the script)")
    parser.add_argument("--jobs", type=int, default=2, help="train: runs at a time (default: 2)")
    parser.add_argument("--threads-per-job", type=int, default=1, help="train: torch threads per run (default: 1)")
    parser.add_argument("--episodes", type=int, default=10, help="evaluate: episodes per condition (paper: 10)")
    parser.add_argument("--dest", type=Path, default=ROOT / "data" / "results" / "svea_small")
    args = parser.parse_args(argv)
    if args.command == "collect":
        print(collect(args.out, args.dest))
        return 0
    if args.command == "train":
        cmd = sweep_command(args.out, parse_seeds(args.seeds), args.budget, args.variants, args.jobs,
                            args.threads_per_job)
    else:
        cmd = evaluate_command(args.out, args.episodes)
    print("+", " ".join(cmd[1:]), flush=True)
    return subprocess.run(cmd, cwd=ROOT).returncode


if __name__ == "__main__":
    sys.exit(main())
