"""Evaluation's share of a run's wall time, for runs compared over the same stretch of env steps.

    .venv/bin/python benchmarks/eval_share.py RUN_DIR [RUN_DIR ...] [--upto N[,N...]] [--json FILE]

Each RUN_DIR is a run folder (finished or not). Without ``--upto`` every run is cut at the largest env
step that all of them have reached, so an unfinished run can be set beside a finished one; ``--upto``
gives the cut-offs instead. Printed per run and cut-off: env steps, evaluations, total and evaluation
seconds (from the run's own ``train.csv`` and ``eval.csv``, :func:`dr2_lite.results.run_wall_time`) and
the share, with the evaluation return at the cut-off beside it.

Over the first N env steps of a run the share is never below that of the whole run when the rates are
steady (the first evaluation and the update-free random steps at the start weigh more in a shorter
stretch), so a share under a goal over a prefix means under it for the whole run too. Used for
docs/performance.md (evaluation under 10 % of a run's wall time).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def eval_shares(run_dirs: list[str], upto: list[int] | None = None) -> list[dict]:
    from dr2_lite.results import load_run, run_wall_time

    evals = {run: load_run(run, "eval") for run in run_dirs}
    if not upto:
        upto = [min(int(load_run(run, "train")["env_step"].max()) for run in run_dirs)]
    rows = []
    for run in run_dirs:
        for n in upto:
            row = run_wall_time(run, upto_env_step=n)
            reached = evals[run][evals[run]["env_step"] <= n]
            rows.append({**row, "upto_env_step": n, "evaluations": len(reached),
                         "eval_return": round(float(reached["episode_return"].iloc[-1]), 1)})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="run folders (each with train.csv and eval.csv)")
    parser.add_argument("--upto", help="comma-separated env-step cut-offs (default: where every run has reached)")
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args(argv)
    missing = [r for r in args.runs if not (Path(r) / "train.csv").exists()]
    if missing:
        parser.error(f"not a run folder (no train.csv): {', '.join(missing)}")
    rows = eval_shares(args.runs, [int(n) for n in args.upto.split(",")] if args.upto else None)
    for row in rows:
        print(f"{row['run_dir']}: up to env step {row['upto_env_step']} ({row['evaluations']} evaluations, "
              f"{row['updates']} updates): {row['total_s']:.0f} s, evaluation {row['eval_s']:.0f} s = "
              f"{100 * row['eval_fraction']:.1f} %; evaluation return there {row['eval_return']}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
