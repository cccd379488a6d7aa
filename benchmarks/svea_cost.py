"""What a `svea` run costs here, before a sweep of them is planned (issue 26).

    .venv/bin/python benchmarks/svea_cost.py [--threads 1] [--json FILE]

Updates per second of `sac`, `svea` and `svea --dr2` at SVEA's batch (128), with the plain reference
update of ``dr2_lite/reference_update.py`` timed before and after them in the same process (each rate is
also given as a ratio to it, so figures from two machines compare only through the ratio), and what that
makes of a `small` run's 4000 updates (40k env steps at action repeat 8, 1000 random steps first),
updates alone: env steps and evaluations come on top.
"""
from __future__ import annotations

import sys

import torch

SMALL_UPDATES = 40_000 // 8 - 1000  # cartpole_swingup at small: agent steps after the random warm-up


def svea_cost(threads: int = 1, n: int = 6, log=print) -> dict:
    from dr2_lite.bench import agent_speed, reference_speed
    from dr2_lite.bench_inputs import bench_replays
    from dr2_lite.runfolder import cpu_name

    torch.set_num_threads(threads)
    replays = bench_replays()
    before, _ = reference_speed(128, n)
    rows = {name: agent_speed(agent, variant, 128, replays, n)[0].per_s
            for name, agent, variant in (("sac", "sac", "base"), ("svea", "svea", "base"), ("svea --dr2", "svea", "dr2"))}
    ref = (before.per_s + reference_speed(128, n)[0].per_s) / 2
    report = {"machine": cpu_name(), "torch_threads": threads, "batch": 128,
              "reference_updates_per_s": round(ref, 3), "agents": {}}
    for name, rate in rows.items():
        report["agents"][name] = {"updates_per_s": round(rate, 3), "update_ratio": round(rate / ref, 3),
                                  "small_run_update_hours": round(SMALL_UPDATES / rate / 3600, 2)}
        log(f"{name:<11} {rate:6.3f} updates/s = {rate / ref:5.2f}x reference; a small run's {SMALL_UPDATES} "
            f"updates: {SMALL_UPDATES / rate / 3600:.2f} h")
    log(f"reference {ref:.3f} updates/s ({report['machine']}, {threads} thread(s))")
    return report


def main(argv=None) -> int:
    from dr2_lite.bench import script_main

    return script_main(__doc__, lambda args: svea_cost(args.threads), argv=argv)


if __name__ == "__main__":
    sys.exit(main())
