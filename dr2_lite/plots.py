"""Plot functions: each takes data and returns ``(fig, ax)``; notebooks show them, scripts save them."""
from __future__ import annotations

import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns


def learning_curves(evals: pd.DataFrame, hue: str = "variant", ax=None, title: str | None = None):
    """Evaluation return against environment steps, mean over seeds with a min-max band.

    ``evals``: long format with at least ``env_step``, ``episode_return`` and the ``hue`` column.
    """
    sns.set_theme(style="whitegrid", context="notebook")
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6, 4))
    for name, group in evals.groupby(hue, sort=True):
        by_step = group.groupby("env_step")["episode_return"]
        mean = by_step.mean()
        ax.plot(mean.index, mean.values, marker="o", ms=3, label=str(name))
        if "seed" in group and group["seed"].nunique() > 1:
            ax.fill_between(mean.index, by_step.min().values, by_step.max().values, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return")
    if title:
        ax.set_title(title)
    ax.legend(title=hue)
    fig.tight_layout()
    return fig, ax
