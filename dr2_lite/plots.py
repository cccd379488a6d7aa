"""Plot functions: each takes data and returns ``(fig, ax)``; notebooks show them, scripts save them.

- :func:`learning_curves`: evaluation return against env steps, mean over seeds with a seed band,
  for one task; :func:`learning_curves_by_task`: one such panel per task (returns differ in scale
  between tasks, so they are never averaged across tasks);
- :func:`aggregate_intervals`: IQM / mean / median / optimality gap with bootstrap intervals (the
  output of :func:`dr2_lite.stats.interval_estimates`), drawn by ``rliable.plot_utils``;
- :func:`performance_profiles`: fraction of runs above each score threshold with bootstrap bands
  (the output of :func:`dr2_lite.stats.performance_profile`), drawn by ``rliable.plot_utils``;
- :func:`frames_side_by_side`, :func:`distraction_returns`: a state under each test-time distraction,
  and the returns there (``distractions.py``, ``generalization.py``);
- :func:`paper_vs_here`: our final scores beside the paper's (the output of
  :func:`dr2_lite.tables.compare_with_paper`), env steps named in the legend.
"""
from __future__ import annotations

import functools
import textwrap

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import seaborn as sns
from rliable import plot_utils as rly_plot

BANDS = ("minmax", "std", "sem", None)


def _styled(plot):
    """Draw ``plot`` in seaborn's whitegrid / notebook theme, then give back the caller's matplotlib settings
    as they were (``plt.rc_context``): a plot function here never changes a notebook's global style."""
    @functools.wraps(plot)
    def styled(*args, **kwargs):
        with plt.rc_context():
            sns.set_theme(style="whitegrid", context="notebook")
            return plot(*args, **kwargs)
    return styled


@_styled
def learning_curves(evals: pd.DataFrame, hue: str = "variant", ax=None, title: str | None = None,
                    band: str | None = "minmax", show_seeds: bool = False):
    """Evaluation return against environment steps, mean over seeds with a seed band.

    ``evals``: long format with at least ``env_step``, ``episode_return`` and the ``hue`` column
    (``seed`` for bands). ``band``: ``"minmax"`` (range over seeds), ``"std"`` (mean ± std over
    seeds), ``"sem"`` (mean ± standard error) or None; drawn where a step has more than one seed.
    ``show_seeds`` adds each seed's own curve, thin. The legend counts the seeds of each curve.
    """
    if band not in BANDS:
        raise ValueError(f"band must be one of {BANDS}, got {band!r}")
    if "task" in evals and evals["task"].nunique() > 1:
        raise ValueError(f"evals hold {evals['task'].nunique()} tasks, whose returns cannot be averaged; "
                         "plot them with learning_curves_by_task")
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6, 4))
    for name, group in evals.groupby(hue, sort=True):
        by_step = group.groupby("env_step")["episode_return"]
        mean = by_step.mean()
        seeds = group["seed"].nunique() if "seed" in group else 1
        line, = ax.plot(mean.index, mean.values, marker="o", ms=3,
                        label=f"{name} ({seeds} seed{'s' if seeds != 1 else ''})")
        if show_seeds and "seed" in group:
            for _, run in group.groupby("seed"):
                run = run.sort_values("env_step")
                ax.plot(run["env_step"], run["episode_return"], color=line.get_color(), lw=0.7, alpha=0.4)
        if band is None or seeds < 2:
            continue
        if band == "minmax":
            low, high = by_step.min(), by_step.max()
        else:
            spread = by_step.std() if band == "std" else by_step.sem()
            low, high = mean - spread, mean + spread
        several = by_step.count() > 1
        ax.fill_between(mean.index[several], low[several].values, high[several].values,
                        color=line.get_color(), alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return")
    if title:
        ax.set_title(title)
    ax.legend(title=hue)
    fig.tight_layout()
    return fig, ax


@_styled
def learning_curves_by_task(evals: pd.DataFrame, hue: str = "variant", title: str | None = None,
                            floors: dict | None = None, **kwargs):
    """One :func:`learning_curves` panel per task, side by side; returns ``(fig, axes)`` (one axis per
    task, in sorted task order). ``floors``: optional ``{task: return}`` drawn as a dashed line (e.g.
    a random policy's mean return). Other keyword arguments go to :func:`learning_curves`."""
    tasks = sorted(evals["task"].unique())
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks) + 1.5, 4), squeeze=False)
    for task, ax in zip(tasks, axes[0]):
        learning_curves(evals[evals["task"] == task], hue=hue, ax=ax, title=task, **kwargs)
        if floors and task in floors:
            ax.axhline(floors[task], ls="--", color="grey", lw=1)
            ax.annotate("random policy", (0, floors[task]), textcoords="offset points", xytext=(2, 3),
                        fontsize=8, color="grey")
    if title:  # wrapped to the figure's width (about 8 characters an inch at the styled font size)
        fig.suptitle(textwrap.fill(title, width=max(30, int(8 * fig.get_figwidth()))))
    fig.tight_layout()
    return fig, axes[0]


@_styled
def aggregate_intervals(point_estimates: dict, interval_estimates: dict, metric_names,
                        xlabel: str = "normalized score"):
    """One panel per metric, one bar per method: bootstrap interval as a bar, point estimate as a tick
    (``rliable.plot_utils.plot_interval_estimates``).

    ``point_estimates[method]``: ``(K,)``; ``interval_estimates[method]``: ``(2, K)`` (lower, upper),
    as returned by :func:`dr2_lite.stats.interval_estimates`; ``metric_names``: the ``K`` titles.
    Returns ``(fig, axes)`` with ``axes`` an array of ``K`` Axes. The x label sits below the panels:
    save with ``bbox_inches="tight"``.
    """
    metric_names = list(metric_names)
    if not point_estimates:
        raise ValueError("aggregate_intervals needs at least one method")
    widths = {len(np.atleast_1d(v)) for v in point_estimates.values()}
    if widths != {len(metric_names)}:
        raise ValueError(f"{len(metric_names)} metric names for point estimates of length {sorted(widths)}")
    row_height = max(0.6, 2.4 / len(point_estimates))
    fig, axes = rly_plot.plot_interval_estimates(  # figure height row_height * methods, in inches
        {m: np.atleast_1d(np.asarray(v, dtype=float)) for m, v in point_estimates.items()},
        {m: np.asarray(v, dtype=float).reshape(2, -1) for m, v in interval_estimates.items()},
        metric_names=metric_names, xlabel=xlabel, row_height=row_height,
        max_ticks=3, subfigure_width=4.2,  # rliable's 4 ticks in 3.4 inch panels overlap at this style's font size
        xlabel_y_coordinate=-0.6 / (row_height * len(point_estimates)))  # ~0.6 inch below, under the ticks
    axes = np.atleast_1d(axes)
    for ax in axes:
        ax.grid(False, axis="y")
    return fig, axes


@_styled
def performance_profiles(profiles: dict, taus, intervals: dict | None = None, ax=None,
                         xlabel: str = r"normalized score ($\tau$)"):
    """Performance profiles: for each method, the fraction of runs x tasks scoring above each
    threshold ``tau``, with its bootstrap band (``rliable.plot_utils.plot_performance_profiles``).

    ``profiles[method]``: ``(T,)`` for the ``T`` thresholds ``taus``; ``intervals[method]``: ``(2, T)``,
    both as returned by :func:`dr2_lite.stats.performance_profile`. A curve lying above another
    over every ``tau`` is stochastically dominant. Returns ``(fig, ax)``.
    """
    taus = np.asarray(taus, dtype=float)
    bad = {m: np.shape(p) for m, p in profiles.items() if np.shape(p) != taus.shape}
    if not profiles or bad:
        raise ValueError(f"profiles must hold one value per tau ({taus.shape}); got {bad or 'no method'}")
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6, 4))
    rly_plot.plot_performance_profiles(profiles, taus, performance_profile_cis=intervals, ax=ax,
                                       xlabel=xlabel, ylabel=r"fraction of runs with score $> \tau$",
                                       labelsize="large", ticklabelsize="medium")
    ax.legend(loc="best", fontsize="small")
    return fig, ax


@_styled
def paper_vs_here(df: pd.DataFrame, ax=None, title: str | None = None):
    """Grouped bars per task: our final return and the paper's, with std as error bars.

    ``df``: from :func:`dr2_lite.tables.compare_with_paper` (``task, method, source, mean, std,
    env_step``). Each bar's legend entry names its source and env steps (``DR2, here @ 20,000 env
    steps`` beside ``DR2, paper @ 100,000 env steps``), so unequal budgets show on the plot itself.
    """
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(7, 4))
    if df.empty:
        ax.text(0.5, 0.5, "no method with a paper counterpart", ha="center", va="center", transform=ax.transAxes)
        return fig, ax
    d = df.assign(bar=[f"{m}, {s} @ {e:,} env steps" for m, s, e in zip(df["method"], df["source"], df["env_step"])])
    tasks, bars = list(dict.fromkeys(d["task"])), list(dict.fromkeys(d.sort_values(["method", "source"])["bar"]))
    width = 0.8 / len(bars)
    colors = sns.color_palette("colorblind", n_colors=len(bars))
    for j, bar in enumerate(bars):
        sub = d[d["bar"] == bar].set_index("task").reindex(tasks)
        x = np.arange(len(tasks)) - 0.4 + width * (j + 0.5)
        ax.bar(x, sub["mean"], width, yerr=sub["std"].fillna(0), capsize=3, color=colors[j], label=bar)
    ax.set_xticks(np.arange(len(tasks)))
    ax.set_xticklabels(tasks, rotation=15)
    ax.set_ylabel("final evaluation return")
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig, ax


# ---- looking inside a representation (notebooks 01-05, 09) ----

def _panels(n: int, width: float = 3.6, height: float = 3.4):
    fig, axes = plt.subplots(1, n, figsize=(width * n, height), squeeze=False)
    return fig, axes[0]


@_styled
def embedding_images(images: dict, max_rows: int = 200):
    """Fig. 1: each ``(N, D/3, 3)`` image of :func:`analysis.embedding_image` side by side."""
    fig, axes = _panels(len(images), 3.0, 4.2)
    for ax, (name, img) in zip(axes, images.items()):
        ax.imshow(img[:max_rows], aspect="auto", interpolation="nearest")
        ax.set_title(name)
        ax.set_xlabel("dimension triple (R,G,B)")
        ax.set_ylabel("observation")
        ax.grid(False)
    fig.tight_layout()
    return fig, axes


@_styled
def correlation_heatmaps(matrices: dict, label: str = "latent dimension"):
    """Correlation / cross-correlation matrices ``(D, D)`` as heat maps on a shared [-1, 1] scale;
    ``label`` names what rows and columns index."""
    fig, axes = _panels(len(matrices))
    for ax, (name, c) in zip(axes, matrices.items()):
        sns.heatmap(np.asarray(c), ax=ax, vmin=-1, vmax=1, cmap="vlag", square=True, cbar=ax is axes[-1],
                    xticklabels=False, yticklabels=False,
                    cbar_kws={"label": "correlation C_ij"} if ax is axes[-1] else None)
        ax.set_title(name)
        ax.set_xlabel(f"{label} j")
        ax.set_ylabel(f"{label} i" if ax is axes[0] else "")
    fig.tight_layout()
    return fig, axes


@_styled
def masked_evaluation_scatter(df: pd.DataFrame, ax=None):
    """Fig. 2: return of each randomly masked agent against its mask ratio, the unmasked return on the
    same episodes dashed, and the band the unmasked agent's returns span over several evaluations shaded
    (when ``df`` holds more than one).

    ``df``: rows of :func:`analysis.masked_evaluation` with an ``agent`` column.
    """
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6, 4))
    palette = sns.color_palette(n_colors=df["agent"].nunique())
    for color, (name, group) in zip(palette, df.groupby("agent")):
        masked = group[group["ratio"] > 0]
        jitter = np.random.default_rng(0).uniform(-0.01, 0.01, len(masked))
        ax.scatter(masked["ratio"] + jitter, masked["episode_return"], color=color, alpha=0.7, label=name)
        unmasked = group.loc[group["ratio"] == 0, "episode_return"]
        if len(unmasked):
            ax.axhline(unmasked.iloc[0], color=color, ls="--", lw=1)
        if len(unmasked) > 1:
            ax.axhspan(unmasked.min(), unmasked.max(), color=color, alpha=0.15, lw=0,
                       label=f"{name}: unmasked, {len(unmasked)} evaluations")
    ax.set_xlabel("share of representation dimensions zeroed at test time")
    ax.set_ylabel("evaluation return")
    ax.legend()
    fig.tight_layout()
    return fig, ax


@_styled
def training_logs(logs: pd.DataFrame, columns: list[str], x: str = "env_step"):
    """Per-episode training logs (``train.csv``) against env steps, one small panel per column."""
    present = [c for c in columns if c in logs]
    fig, axes = _panels(len(present), 3.0, 2.6)
    for ax, column in zip(axes, present):
        ax.plot(logs[x], logs[column], marker=".", ms=3)
        ax.set_title(column, fontsize=10)
        ax.set_xlabel("environment steps", fontsize=9)
    fig.tight_layout()
    return fig, axes


@_styled
def grad_shares(logs: dict):
    """Issue 55's balance where it acts: per DR2 run (``logs``: ``{label: train.csv DataFrame}``), the share
    ``beta * |grad L_RR| / |grad of the rest|`` at ``h`` (``grad_rr_share``, log scale) and the cosine of the
    two gradients (``grad_cos``) against the run's progress (share of its env steps, so runs of different
    lengths and step units sit on one axis), a line per run."""
    fig, axes = _panels(2, 4.4, 3.2)
    for label, train in logs.items():
        rows = train[np.isfinite(train["grad_rr_share"].astype(float))]
        progress = rows["env_step"] / train["env_step"].max()
        axes[0].plot(progress, rows["grad_rr_share"], marker=".", ms=3, lw=0.8, label=label)
        axes[1].plot(progress, rows["grad_cos"], marker=".", ms=3, lw=0.8, label=label)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("RR gradient share at h")
    axes[1].set_ylabel("cosine(RR, rest) at h")
    axes[1].axhline(0.0, color="0.4", lw=0.8)
    for ax in axes:
        ax.set_xlabel("share of the run's env steps")
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=8, frameon=False)
    return fig, axes


@_styled
def mask_weights_bar(omega, ax=None, title: str | None = None):
    """DR2's mask weights ``omega (D,)`` sorted, with the half-of-max line."""
    omega = np.asarray(omega)
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(7, 3))
    order = np.argsort(omega)
    ax.bar(np.arange(len(omega)), omega[order], color=sns.color_palette()[0])
    ax.axhline(0.5 * omega.max(), color="grey", ls="--", lw=1, label="half of max")
    ax.set_xticks(np.arange(len(omega)), [str(i) for i in order], fontsize=6, rotation=90)
    ax.set_xlabel("dimension (sorted by weight)")
    ax.set_ylabel("mask weight")
    ax.legend(loc="upper left")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig, ax


@_styled
def mask_trajectories(trace, groups: dict, ax=None):
    """Mask weights over meta steps, ``trace: (steps, D)``, coloured by named groups of dimensions."""
    trace = np.asarray(trace)
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6, 3.5))
    for color, (name, dims) in zip(sns.color_palette(n_colors=len(groups)), groups.items()):
        for i, d in enumerate(dims):
            ax.plot(trace[:, d], color=color, lw=1.2, label=name if i == 0 else None)
    ax.set_xlabel("meta step")
    ax.set_ylabel("mask weight")
    ax.legend()
    fig.tight_layout()
    return fig, ax


@_styled
def grad_cam_grid(frames, maps: dict):
    """Fig. 6: the newest RGB frame of each stacked observation ``(k*3, H, W)`` (top row) and, for each
    named agent, its Grad-CAM maps over them."""
    frames = np.asarray(frames)
    rows, cols = 1 + len(maps), len(frames)
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 2.4 * rows), squeeze=False)
    c, h, w = frames.shape[1:]
    start = (h - 84) // 2
    rgb = [f[-3:].transpose(1, 2, 0)[start:start + 84, start:start + 84] for f in frames]
    for j, img in enumerate(rgb):
        axes[0, j].imshow(img)
        for i, (name, cams) in enumerate(maps.items(), start=1):
            axes[i, j].imshow(img)
            axes[i, j].imshow(cams[j], cmap="jet", alpha=0.45, vmin=0, vmax=1)
            if j == 0:
                axes[i, j].set_ylabel(name)
    axes[0, 0].set_ylabel("observation")
    for ax in axes.flat:
        ax.set_xticks([]), ax.set_yticks([])
        ax.grid(False)
    fig.tight_layout()
    return fig, axes


# ---- generalisation (distractions.py, generalization.py) ----

@_styled
def frames_side_by_side(frames: dict):
    """One panel per named frame ``(3, H, W)`` or ``(k*3, H, W)`` (its newest RGB frame is shown): e.g. the
    same state clean and under each distraction."""
    fig, axes = _panels(len(frames), 2.6, 2.9)
    for ax, (name, frame) in zip(axes, frames.items()):
        ax.imshow(np.asarray(frame)[-3:].transpose(1, 2, 0))
        ax.set_title(name, fontsize="small")
        ax.set_xticks([]), ax.set_yticks([])
        ax.grid(False)
    fig.tight_layout()
    return fig, axes


@_styled
def distraction_returns(df: pd.DataFrame, hue: str = "variant", ax=None, title: str | None = None):
    """Bars of evaluation return per distraction (x) and ``hue`` (bars), mean over the rows' seeds with the
    seeds' range as error bars; ``df`` has ``distraction``, ``episode_return`` and ``hue`` (rows of
    :func:`dr2_lite.generalization.distracted_evaluation` or ``distraction_eval.csv``)."""
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(7, 3.6))
    order = list(dict.fromkeys(df["distraction"]))
    hues = sorted(df[hue].unique())
    width = 0.8 / len(hues)
    colors = sns.color_palette("colorblind", n_colors=len(hues))
    for j, name in enumerate(hues):
        g = df[df[hue] == name].groupby("distraction")["episode_return"].agg(["mean", "min", "max"]).reindex(order)
        x = np.arange(len(order)) - 0.4 + width * (j + 0.5)
        ax.bar(x, g["mean"], width, color=colors[j], label=str(name),
               yerr=[g["mean"] - g["min"], g["max"] - g["mean"]], capsize=3)
    ax.set_xticks(np.arange(len(order)))
    ax.set_xticklabels(order, rotation=15)
    ax.set_ylabel("evaluation return")
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig, ax


# ---- the confounder lab (lab.py, lab_analysis.py) ----
