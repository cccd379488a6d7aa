"""Ship finished run folders as the trained agents the notebooks load (``data/agents/``):

    python scripts/ship_agents.py runs/trained/small/sac-base/cartpole_swingup/seed1 \\
                                  runs/trained/small/sac-dr2/cartpole_swingup/seed1

For each run: evaluate its fp32 checkpoint again on the final evaluation's episodes and refuse the run
unless the mean equals ``eval.csv``'s last row; export the fp16 policy, evaluate it on the same
episodes, and write ``data/agents/<agent>-<variant>/<task>/seed<N>/`` (policy, provenance with both
sets of per-episode returns, the run's CSVs and config); then rewrite ``data/agents/README.md``
(``dr2_lite/ship.py``). Pixel DMC evaluation renders every frame: about 10 s per episode here, so a
5-episode run takes 2-3 minutes. Exit 1, one line per refused run, if any run was refused.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's dr2_lite and data/agents

from dr2_lite.catalogue import AGENTS_DIR  # noqa: E402
from dr2_lite.ship import ShipError, ship_run  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="finished run folders")
    parser.add_argument("--root", default=str(AGENTS_DIR), help="where to ship (default: data/agents)")
    args = parser.parse_args(argv)
    refused = 0
    for run in args.runs:
        try:
            ship_run(run, args.root)
        except (ShipError, OSError) as err:
            print(f"refused: {err}", file=sys.stderr)
            refused += 1
    return 1 if refused else 0


if __name__ == "__main__":
    sys.exit(main())
