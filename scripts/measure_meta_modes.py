"""How close the cheaper meta modes come to DR2's exact second-order meta-gradient, on real agents.

    python scripts/measure_meta_modes.py RUN_DIR [RUN_DIR ...] --out data/results/meta_modes

Each RUN_DIR is a finished DR2 run folder with its checkpoint (a lab run of ``sweep``, or a pixel run).
On the same replay batches at the run's final weights (``lab_diagnostics.meta_gradients``, nothing is
updated) it computes the exact gradient (``second_order``), the ``first_order`` one, and the
``finite_difference`` one at several ``fd_eps``. The second-order *correction* is what separates exact
from first order (``exact - first``); each finite-difference step is scored by how well it estimates that
correction (``relative_error = |fd - exact| / |exact - first|``, 0 is exact) and by the cosine of its
whole gradient with the exact one. Writes ``meta_modes.csv`` (one row per run, mode and fd_eps) and
prints a reading.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's dr2_lite

from dr2_lite import lab_diagnostics, run_reader  # noqa: E402
from dr2_lite.runfolder import cpu_name  # noqa: E402

FD_EPS = (1e-2, 1e-3, 1e-4, 1e-5)


def measure(run_dir: Path, batches: int, fd_eps=FD_EPS) -> list[dict]:
    agent = run_reader.load_run_agent(run_dir)
    replay = run_reader.load_run_replay(run_dir, agent.env)
    batch = agent.train_config.batch_size or agent.cfg.batch_size

    def grads(mode, eps=None):
        return lab_diagnostics.meta_gradients(agent, replay, batches, batch, mode=mode, fd_eps=eps).astype(np.float64)

    exact, first = grads("second_order"), grads("first_order")
    correction = np.linalg.norm(exact - first, axis=1)
    ident = dict(run=str(run_dir), task=agent.train_config.task, meta_lr=agent.dr2.cfg.meta_lr, batches=batches)

    def row(mode, g, eps=float("nan")):
        cos = (g * exact).sum(1) / np.maximum(np.linalg.norm(g, axis=1) * np.linalg.norm(exact, axis=1), 1e-30)
        return {**ident, "mode": mode, "fd_eps": eps, "cosine": float(cos.mean()),
                "relative_error": float(np.median(np.linalg.norm(g - exact, axis=1) / np.maximum(correction, 1e-30))),
                "correction_share": float(np.median(correction / np.maximum(np.linalg.norm(exact, axis=1), 1e-30)))}
    rows = [row("first_order", first)]
    rows += [row("finite_difference", grads("finite_difference", eps), eps) for eps in fd_eps]
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--batches", type=int, default=8)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    table = pd.DataFrame([r for run in args.runs for r in measure(run, args.batches)])
    table["cpu"] = cpu_name()
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "meta_modes.csv", index=False)
    summary = table.groupby(["task", "mode", "fd_eps"], dropna=False)[["relative_error", "cosine", "correction_share"]].median()
    print(summary.to_string(float_format=lambda v: f"{v:.4g}"))
    fd = table[table["mode"] == "finite_difference"].groupby("fd_eps")["relative_error"].median()
    best = fd.idxmin()
    print(f"\nThe second-order correction is {table['correction_share'].median():.1%} of the exact meta-gradient "
          f"(median over runs and batches). The finite-difference estimate of it is best at fd_eps={best:g} "
          f"(median relative error {fd[best]:.1%}); at 0.01 it is off by {fd.get(0.01, float('nan')):.0%}.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
