"""The mask's design choices (issue 24) compared on the confounder lab: finished DR2 lab runs that differ
only in DR2 settings, grouped by the settings they changed from the defaults.

For every run with a checkpoint: its final returns on both distributions, and the mask's effective
weight on each kind of observation dimension (state / noise / spurious, ``lab_diagnostics.input_gain``).
Per design: IQM with 95% stratified-bootstrap intervals (``lab_analysis.lab_intervals``), the mean
effective weight per kind, and the noise / state and spurious / state ratios (1: the mask does not tell
the kinds apart; below 1: it turns that kind down relative to the state). Writes ``runs.csv`` and
``summary.csv`` into ``--out`` and prints a reading computed from them.

    .venv/bin/python scripts/mask_design.py RUN_TREE [RUN_TREE ...] --out data/results/mask_design
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import pandas as pd

from dr2_lite.lab import is_lab_task
from dr2_lite.lab_analysis import lab_intervals
from dr2_lite.lab_diagnostics import input_gain
from dr2_lite.plugin import DR2Config
from dr2_lite.results import run_dirs, run_finished
from dr2_lite.run_reader import load_run_agent, replay_observations

DEFAULTS = dataclasses.asdict(DR2Config())


def design_of(record: dict) -> str:
    """``default``, or the DR2 settings a run changed from today's defaults (``mask_scale=2.0``)."""
    changed = {k: v for k, v in (record.get("dr2_config") or {}).items() if k in DEFAULTS and DEFAULTS[k] != v}
    return ",".join(f"{k}={v}" for k, v in sorted(changed.items())) or "default"


def run_row(run: Path) -> dict:
    record = json.loads((run / "config.json").read_text())
    agent = load_run_agent(run)
    try:
        gain = input_gain(agent, replay_observations(run, 1000)).assign(kind=agent.env.kinds())
    finally:
        agent.env.close()
    last = pd.read_csv(run / "eval.csv").iloc[-1]
    weight = gain.groupby("kind")["effective_weight"].mean()
    omega = agent.dr2.weights()
    return {"design": design_of(record), "seed": record["config"]["seed"], "run_dir": str(run),
            "env_step": int(last["env_step"]), "eval_return": float(last["episode_return"]),
            "train_return": float(last["train_dist_return"]), "omega_min": float(omega.min()),
            "omega_max": float(omega.max()), **{f"weight_{k}": float(v) for k, v in weight.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="+")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for d in run_dirs([Path(t) for t in args.trees]):
        record = json.loads((d / "config.json").read_text())
        cfg = record["config"]
        if cfg["variant"] == "dr2" and is_lab_task(cfg["task"]) and run_finished(d):
            runs.append(run_row(d))
    table = pd.DataFrame(runs).sort_values(["design", "seed"])
    table.to_csv(out / "runs.csv", index=False)
    iqm = lab_intervals(table.rename(columns={"design": "method"}))
    weights = table.groupby("design")[["weight_state", "weight_noise", "weight_spurious", "omega_min", "omega_max"]].mean()
    weights["noise_over_state"] = weights["weight_noise"] / weights["weight_state"]
    weights["spurious_over_state"] = weights["weight_spurious"] / weights["weight_state"]
    summary = iqm.pivot(index="method", columns="distribution", values=["iqm", "low", "high"])
    summary.columns = [f"{stat}_{'eval' if dist.startswith('shifted') else 'train'}" for stat, dist in summary.columns]
    summary = summary.join(weights).join(table.groupby("design").size().rename("runs"))
    summary.index.name = "design"
    summary.to_csv(out / "summary.csv")
    print(f"{len(table)} finished DR2 lab runs, {table['env_step'].max()} env steps each.")
    for design, row in summary.iterrows():
        print(f"  {design}: {int(row['runs'])} runs; IQM shifted {row['iqm_eval']:.1f} [{row['low_eval']:.1f}, "
              f"{row['high_eval']:.1f}], training {row['iqm_train']:.1f} [{row['low_train']:.1f}, {row['high_train']:.1f}]; "
              f"effective weight state {row['weight_state']:.3f}, noise {row['weight_noise']:.3f} "
              f"(x{row['noise_over_state']:.3f} of state), spurious {row['weight_spurious']:.3f} "
              f"(x{row['spurious_over_state']:.3f}); omega in [{row['omega_min']:.3f}, {row['omega_max']:.3f}]")
    base = summary.loc["default"] if "default" in summary.index else None
    if base is not None:
        for design, row in summary.drop(index="default").iterrows():
            overlap = not (row["low_eval"] > base["high_eval"] or row["high_eval"] < base["low_eval"])
            print(f"  {design} vs default: shifted IQM {row['iqm_eval'] - base['iqm_eval']:+.1f}, intervals "
                  f"{'overlap' if overlap else 'do not overlap'}; noise/state ratio {row['noise_over_state']:.3f} "
                  f"vs {base['noise_over_state']:.3f}, spurious/state {row['spurious_over_state']:.3f} vs "
                  f"{base['spurious_over_state']:.3f}")


if __name__ == "__main__":
    main()
