"""Ready-made experiments built on :func:`dr2_lite.train.train` (the demo of ``make demo``)."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from .config import TrainConfig
from .plots import learning_curves
from .results import load_runs
from .train import train


def final_scores(evals: pd.DataFrame) -> pd.DataFrame:
    """Final evaluation return per (agent, variant, task): mean and std over seeds, with the budget."""
    last = evals.loc[evals.groupby(["agent", "variant", "task", "seed"])["env_step"].idxmax()]
    table = last.groupby(["agent", "variant", "task", "budget"]).agg(
        env_step=("env_step", "max"), seeds=("seed", "nunique"),
        mean=("episode_return", "mean"), std=("episode_return", "std"))
    return table.reset_index()


def demo(budget: str = "ci", seeds: int = 1, out: Path = Path("runs/demo"), task: str = "cartpole_swingup",
         progress: bool = True) -> pd.DataFrame:
    """Train ``sac`` and ``sac + DR2`` on ``task``; print the final-score table, save CSV and PNG in ``out``."""
    out = Path(out)
    for variant in ("base", "dr2"):
        for seed in range(1, seeds + 1):
            cfg = TrainConfig(agent="sac", task=task, variant=variant, seed=seed, budget=budget)
            train(cfg, out / f"sac-{variant}" / task / f"seed{seed}", progress=progress)
    evals = load_runs(out)
    evals.to_csv(out / "eval_all.csv", index=False)
    table = final_scores(evals)
    table.to_csv(out / "final_scores.csv", index=False)
    fig, _ = learning_curves(evals, title=f"sac vs sac+DR2, {task}, budget={budget}")
    fig.savefig(out / "learning_curve.png", dpi=120)
    print(f"\nFinal evaluation return ({task}, budget '{budget}', env steps = agent steps x action repeat):")
    print(table.to_string(index=False, float_format=lambda x: f"{x:.1f}"))
    if budget == "ci":
        print("\nThe 'ci' budget only checks that the pipeline runs; it says nothing about which agent is better.")
    print(f"\nwrote {out / 'final_scores.csv'} and {out / 'learning_curve.png'}")
    return table
