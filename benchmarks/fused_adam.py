"""Updates/s of the Atari agents with Adam's fused CPU kernel against the per-tensor loop, same process.

    .venv/bin/python benchmarks/fused_adam.py [--rounds 3] [--n 15] [--json PATH]

For ``der``, ``der --dr2`` and ``drq_eps`` it alternates the two settings for ``--rounds`` rounds (so
both see the same load), ``--n`` updates each, and prints the median rate of each and their ratio with
the CPU. Used for ``DERConfig.fused_adam`` (docs/performance.md).
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's dr2_lite

from dr2_lite.bench import agent_speed  # noqa: E402
from dr2_lite.bench_inputs import filled_replay  # noqa: E402
from dr2_lite.runfolder import cpu_name  # noqa: E402

SETTINGS = {"der": ("der", "base"), "der --dr2": ("der", "dr2"), "drq_eps": ("drq_eps", "base")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--n", type=int, default=15)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    replays = {"atari": filled_replay(600, (1, 84, 84), action_shape=(), action_dtype=np.int64)}
    report = {"cpu": cpu_name(), "threads": 1, "updates_per_round": args.n, "rounds": args.rounds}
    for label, (agent, variant) in SETTINGS.items():
        rates = {False: [], True: []}
        for _ in range(args.rounds):
            for fused in (False, True):
                rates[fused].append(agent_speed(agent, variant, 32, replays, args.n, fused_adam=fused)[0].per_s)
        plain, fused = statistics.median(rates[False]), statistics.median(rates[True])
        report[label] = {"per_tensor_updates_per_s": round(plain, 3), "fused_updates_per_s": round(fused, 3),
                         "speedup": round(fused / plain, 3)}
        print(f"{label:<10} per-tensor {plain:6.2f} upd/s  fused {fused:6.2f} upd/s  x{fused / plain:.2f}")
    print("CPU:", report["cpu"])
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
