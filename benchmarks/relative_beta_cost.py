"""What the relative beta costs beside today's absolute one (issue 55, item 2's benchmark ratio).

    .venv/bin/python benchmarks/relative_beta_cost.py [--threads 1] [--rounds 3] [--updates 8] [--json FILE]

Updates per second of `sac` + DR2 (batch 128) and `drq_eps` + DR2 (its own batch) with ``beta_mode``
``absolute`` and ``relative``, timed in alternating rounds in one process (absolute, relative, absolute,
...), each round on a freshly built agent, so that a machine's drift or a neighbour's load falls on both
modes alike. The cost ratio of a round is the absolute mode's rate over the relative mode's (how many
absolute-beta updates one relative-beta update costs); the report gives every round's ratio and their
median. Both modes run the same gradient hooks (``grad_rr``, ``grad_rest`` are logged in both); the relative
mode adds two running averages and one division per update, so the ratio is expected near 1.
"""
from __future__ import annotations

import sys

import numpy as np
import torch

AGENTS = (("sac", 128), ("drq_eps", None))  # (agent, batch): None is the agent's own batch
MODES = {"absolute": {"beta_mode": "absolute"}, "relative": {"beta_mode": "relative"}}


def relative_beta_cost(threads: int = 1, rounds: int = 3, n: int = 8, log=print) -> dict:
    from dr2_lite.agents import AGENTS as SPECS
    from dr2_lite.bench import agent_speed
    from dr2_lite.bench_inputs import bench_replays
    from dr2_lite.runfolder import cpu_name

    torch.set_num_threads(threads)
    replays = bench_replays()
    report = {"machine": cpu_name(), "torch_threads": threads, "rounds": rounds, "updates_per_timing": n,
              "agents": {}}
    for agent, batch in AGENTS:
        batch = batch or SPECS[agent].config().batch_size
        timings = {mode: [] for mode in MODES}
        for _ in range(rounds):
            for mode, dr2_args in MODES.items():
                timings[mode].append(agent_speed(agent, "dr2", batch, replays, n, dr2_args=dr2_args)[0])
        ratios = [a.per_s / r.per_s for a, r in zip(timings["absolute"], timings["relative"])]
        report["agents"][agent] = {
            "batch": batch, "cost_ratio_median": round(float(np.median(ratios)), 3),
            "cost_ratios": [round(x, 3) for x in ratios],
            **{f"{mode}_updates_per_s": [round(t.per_s, 3) for t in ts] for mode, ts in timings.items()},
            "timings": {mode: [t.record() for t in ts] for mode, ts in timings.items()}}
        log(f"{agent} + DR2, batch {batch}: relative-beta update costs {np.median(ratios):.3f}x an absolute-beta "
            f"one (median of {rounds} rounds: {', '.join(f'{x:.3f}' for x in ratios)})")
    log(f"({report['machine']}, {threads} thread(s), {n} updates per timing)")
    return report


def main(argv=None) -> int:
    from dr2_lite.bench import script_main

    def add(parser):
        parser.add_argument("--rounds", type=int, default=3, help="alternating rounds (default 3)")
        parser.add_argument("--updates", type=int, default=8, help="updates per timing (default 8)")

    return script_main(__doc__, lambda args: relative_beta_cost(args.threads, args.rounds, args.updates), add, argv)


if __name__ == "__main__":
    sys.exit(main())
