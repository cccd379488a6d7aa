"""Issue 10's bf16 check: sac with bf16-autocast convs against fp32, same seeds, `small` budget.

    SEEDS="1 2" .venv/bin/python scripts/bf16_curve.py train   # two one-thread runs at once
    .venv/bin/python scripts/bf16_curve.py collect             # CSVs, curve and table into data/results

``train`` writes runs/cartpole-small-bf16; ``collect`` copies them to data/results/cartpole_small_bf16.

The fp32 side is the committed `data/results/cartpole_small` (sac base, the same config but for
`bf16_convs`). ``collect`` writes ``fp32_vs_bf16.png`` (both learning curves, every seed drawn) and
``fp32_vs_bf16.csv`` (final return per seed and precision), and prints the comparison.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs" / "cartpole-small-bf16"
DEST = ROOT / "data" / "results" / "cartpole_small_bf16"
FP32 = ROOT / "data" / "results" / "cartpole_small" / "runs" / "sac-base"


def train(seeds: list[str]) -> None:
    cmd = [sys.executable, "-m", "dr2_lite", "train", "--agent", "sac", "--task", "cartpole_swingup", "--budget",
           "small", "--threads", "1", "--set", "bf16_convs=true", "--no-progress"]
    jobs = [subprocess.Popen(cmd + ["--seed", s, "--out", str(RUNS / "sac-base" / "cartpole_swingup" / f"seed{s}")],
                             cwd=ROOT) for s in seeds]
    sys.exit(max(job.wait() for job in jobs))


def collect() -> None:
    import pandas as pd

    from dr2_lite import plots, results
    from dr2_lite.experiments import collect_runs

    collect_runs(RUNS, DEST / "runs")
    evals = []
    for precision, root in (("fp32", FP32), ("bf16 convs", DEST / "runs")):
        df = results.load_results(root)
        df["precision"] = precision
        evals.append(df)
    evals = pd.concat(evals, ignore_index=True)
    fig, ax = plots.learning_curves(evals, hue="precision", show_seeds=True,
                                    title="sac, cartpole_swingup, small: fp32 vs bf16 convs")
    fig.savefig(DEST / "fp32_vs_bf16.png", dpi=120, bbox_inches="tight")
    last = evals[evals["env_step"] == evals["env_step"].max()]
    table = last[["precision", "seed", "env_step", "episode_return"]].sort_values(["precision", "seed"])
    table.to_csv(DEST / "fp32_vs_bf16.csv", index=False)
    print(table.to_string(index=False))
    print(last.groupby("precision")["episode_return"].agg(["mean", "std", "count"]).round(1).to_string())


if __name__ == "__main__":
    os.chdir(ROOT)
    if len(sys.argv) > 1 and sys.argv[1] == "collect":
        collect()
    else:
        train(os.environ.get("SEEDS", "1 2").split())
