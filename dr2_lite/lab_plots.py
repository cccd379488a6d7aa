"""The confounder lab's plots (``lab.py``, ``lab_analysis.py``, notebook 04b), in :mod:`dr2_lite.plots`'s
style (each takes data and returns ``(fig, ax)``):

- :func:`lab_returns`: return on the training and on the shifted evaluation distribution, a curve per method;
- :func:`lab_kind_bars`: a value per method and observation kind (the mask's effective weight, a probe);
- :func:`lab_figures`: the lab report's figures;
- :func:`mask_ratios`: the input-site mask's final weight ratio kind/state, per seed and over seeds;
- :func:`meta_window`: what the mask's meta step saw, window by window, per kind.
"""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import seaborn as sns

from .plots import _panels, _styled, learning_curves


@_styled
def lab_returns(evals: pd.DataFrame):
    """Two panels: return on the training distribution (``train_dist_return``) and on the shifted
    evaluation distribution (``episode_return``) against env steps, a curve per ``method``."""
    fig, axes = _panels(2, 5.0, 3.8)
    for ax, (column, title) in zip(axes, (("train_dist_return", "training distribution"),
                                          ("episode_return", "shifted evaluation (spurious, flaky dims inverted)"))):
        learning_curves(evals.assign(episode_return=evals[column]).drop(columns="task"), hue="method", ax=ax,
                        title=title)
    axes[1].get_legend().remove()
    top = max(ax.get_ylim()[1] for ax in axes)
    for ax in axes:  # one scale, so that the drop from training to evaluation reads at a glance
        ax.set_ylim(min(0.0, *(a.get_ylim()[0] for a in axes)), top)
    fig.tight_layout()
    return fig, axes


def _kind_order(kinds) -> list[str]:
    """Observation kinds in order of first appearance, ``state`` first."""
    seen = list(dict.fromkeys(kinds))
    return [k for k in ("state",) if k in seen] + [k for k in seen if k != "state"]


@_styled
def lab_kind_bars(df: pd.DataFrame, value: str, ylabel: str, ax=None):
    """A bar per (method, observation kind) of ``value`` (mean over dims and seeds, seed range as error bars)."""
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6, 3.6))
    per_seed = df.groupby(["method", "kind", "seed"], as_index=False)[value].mean()
    sns.barplot(per_seed, x="method", y=value, hue="kind", ax=ax, errorbar=("pi", 100),
                hue_order=_kind_order(df["kind"]))
    ax.set_ylabel(ylabel)
    ax.set_xlabel("")
    fig.tight_layout()
    return fig, ax


@_styled
def lab_figures(evals: pd.DataFrame, tables: dict) -> dict:
    """The lab report's figures: ``lab_returns``, and where the tables have them ``lab_mask`` (the mask's
    effective weight per observation kind over training) and ``lab_probe``."""
    figs = {"lab_returns": lab_returns(evals)[0]}
    if "mask_over_training" in tables:
        fig, ax = plt.subplots(figsize=(6, 3.6))
        sns.lineplot(tables["mask_over_training"], x="env_step", y="weight", hue="kind", style="method", ax=ax,
                     errorbar=("pi", 100), marker="o")
        ax.set_ylabel("mask's effective weight (mean over dims)")
        ax.set_xlabel("environment steps")
        figs["lab_mask"] = fig
    if "probe" in tables:
        figs["lab_probe"] = lab_kind_bars(tables["probe"], "r2_h", "linear-probe R² from h")[0]
    if "meta_window" in tables:
        figs["lab_meta_window"] = meta_window(tables["meta_window"])[0]
    return figs


@_styled
def mask_ratios(per_seed: pd.DataFrame, intervals: pd.DataFrame, panel: str = "lab"):
    """The input-site mask's final weight ratio kind/state, a panel per value of ``panel``: one dot per seed
    (``per_seed``: ``lab_analysis.mask_weight_ratios`` rows, state rows left out) and the mean with its 95 %
    t interval over seeds (``intervals``: ``lab_analysis.ratio_intervals`` rows, with ``panel``), and the
    line at 1 (the kind weighed as the state)."""
    panels = list(dict.fromkeys(intervals[panel]))
    fig, axes = _panels(len(panels), 3.6, 3.4)
    for ax, name in zip(axes, panels):
        box = intervals[intervals[panel] == name].reset_index(drop=True)
        dots = per_seed[(per_seed[panel] == name) & (per_seed["kind"] != "state")]
        for x, r in box.iterrows():
            ys = dots.loc[dots["kind"] == r["kind"], "ratio"].to_numpy()
            ax.scatter(x + np.linspace(-0.15, 0.15, len(ys)), ys, s=14, color="0.55", zorder=2,
                       label="one seed" if x == 0 else None)
            ax.errorbar([x], [r["ratio"]], yerr=[[r["ratio"] - r["low"]], [r["high"] - r["ratio"]]], fmt="o",
                        color=sns.color_palette()[x + 1], capsize=5, zorder=3,
                        label="mean, 95 % t interval" if x == 0 else None)
        ax.axhline(1.0, color="0.3", lw=0.8, ls="--")
        ax.set_xticks(range(len(box)), [f"{k}/state" for k in box["kind"]])
        ax.set_xlim(-0.6, len(box) - 0.4)
        ax.set_title(str(name))
    axes[0].set_ylabel("final mask weight ratio")
    axes[0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    return fig, axes


@_styled
def meta_window(df: pd.DataFrame):
    """What the mask's meta step saw over training (``lab_analysis.meta_window_over_training``), per
    observation kind, a line per kind (style: method; band: range over seeds): the push relative to the
    state (positive turns the kind down), the share of steps that agree with the window's sign, and the
    logits' travel beside the travel Adam allows (dashed)."""
    fig, axes = _panels(3, 4.2, 3.4)
    style = "method" if df["method"].nunique() > 1 else None
    order = _kind_order(df["kind"])
    for ax, (column, label) in zip(axes, (("push_vs_state", "meta-gradient minus the state's"),
                                          ("sign_agree", "sign agreement (share of steps)"),
                                          ("travel", "logits' travel from the start"))):
        sns.lineplot(df, x="env_step", y=column, hue="kind", hue_order=order, style=style, ax=ax,
                     errorbar=("pi", 100), marker="o")
        ax.set_ylabel(label)
        ax.set_xlabel("environment steps")
        if ax is not axes[0]:
            ax.get_legend().remove()
    axes[0].axhline(0.0, color="0.4", lw=0.8)
    allowed = df.groupby("env_step")["allowed_travel"].mean()
    axes[2].plot(allowed.index, allowed.to_numpy(), ls="--", color="0.3", label="allowed (Adam)")
    fig.tight_layout()
    return fig, axes
