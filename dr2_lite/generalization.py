"""Evaluating trained DMC runs under test-time distractions (Table 3's protocol, ``distractions.py``).

``evaluate_distracted(run, ["clean", "color_hard", ...], episodes=10)`` loads the run's agent (its last
checkpoint, or an exported ``policy.pt``), plays ``episodes`` deterministic episodes per distraction on
the run's evaluation env (seeded as in training: the run's seed + ``EVAL_SEED_OFFSET``) and appends one
row per distraction to the run's ``distraction_eval.csv``: the columns of ``eval.csv`` (``agent, variant,
task, seed, env_step, episode_return, return_std, eval_episodes, budget, episode_length``) plus
``distraction`` and ``eval_seed``. Episode ``i`` of every distraction starts from the same seed
(``eval_seed * 1000 + i``), so clean and distracted returns are paired episode by episode.
A row for the same (env_step, distraction, eval_episodes, eval_seed) is replaced, not repeated.

The CLI: ``python -m dr2_lite evaluate RUN [RUN ...] --distraction color_hard,video_easy_proxy``
(a run folder or a tree of them, e.g. a sweep's ``--out``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from . import stats
from .distractions import CLEAN, DISTRACTIONS, DistractedEnv, UnknownDistractionError, check_distraction
from .evaluate import evaluate_episodes
from .results import write_atomic

DISTRACTION_FILE = "distraction_eval.csv"
ALL = (CLEAN, *DISTRACTIONS)
_KEY = ["env_step", "distraction", "eval_episodes", "eval_seed"]


def check_distractable(task: str) -> None:
    """Refuse a task the distractions cannot act on (an Atari game, a confounder-lab state task)."""
    from .envs import TASKS

    if task not in TASKS:
        raise UnknownDistractionError(f"distractions act on DMC pixel tasks ({', '.join(TASKS)}); "
                                      f"{task!r} is not one (Atari games and the lab's state tasks have none)")


DISTRACTED_EPISODES = {"ci": 1, "small": 3, "full": 10}
"""Notebook 11's episodes per (agent, distraction) cell, per budget (``data/results/notebook_tables_small/``
at ``small``)."""


def distracted_evaluation(agent, cfg, distractions=ALL, episodes: int = 10, seed: int = 0,
                          progress: bool = True) -> pd.DataFrame:
    """``agent`` (trained under the resolved run config ``cfg``) on the run's evaluation env under each of
    ``distractions``: one row per distraction (module docstring), nothing written."""
    from .loop import make_eval_env

    names = [check_distraction(d) for d in distractions]
    if not names:
        raise ValueError("name at least one distraction (or 'clean')")
    if episodes <= 0:
        raise ValueError(f"episodes must be positive, got {episodes}")
    check_distractable(cfg.task)
    rows = []
    for name in tqdm(names, desc=f"{cfg.agent}/{cfg.variant} {cfg.task} s{cfg.seed}", disable=not progress):
        env = make_eval_env(cfg, agent.cfg.render_size)
        if name != CLEAN:
            env = DistractedEnv(env, name, seed=seed)
        try:
            evaluation = evaluate_episodes(agent, env, episodes, seed=seed)
        finally:
            env.close()
        returns = evaluation.returns
        rows.append({"agent": cfg.agent, "variant": cfg.variant, "task": cfg.task, "seed": cfg.seed,
                     "distraction": name, "episode_return": float(returns.mean()),
                     "return_std": float(returns.std()), "eval_episodes": episodes, "eval_seed": seed,
                     "budget": cfg.budget, **evaluation.columns()})
    return pd.DataFrame(rows)


def evaluate_distracted(run_dir: str | Path, distractions=ALL, episodes: int = 10, seed: int = 0,
                        progress: bool = True) -> pd.DataFrame:
    """Evaluate one run under each of ``distractions`` (``clean`` included if named): the new rows
    (module docstring), also appended to ``run_dir/distraction_eval.csv``."""
    from .run_reader import load_run

    for name in distractions:
        check_distraction(name)
    run = load_run(run_dir)
    cfg = run.config.resolved()
    check_distractable(cfg.task)
    if run.eval.empty:
        raise ValueError(f"{run.path} has no evaluation yet: nothing trained to evaluate")
    env_step = int(run.eval["env_step"].iloc[-1])
    new = distracted_evaluation(run.agent(), cfg, distractions, episodes, seed, progress)
    new.insert(4, "env_step", env_step)
    path = Path(run_dir) / DISTRACTION_FILE
    if path.exists():
        old = pd.read_csv(path)
        keep = ~old.set_index(_KEY).index.isin(new.set_index(_KEY).index)
        new_all = pd.concat([old[keep], new], ignore_index=True)
    else:
        new_all = new
    write_atomic(path, lambda tmp: new_all.to_csv(tmp, index=False))
    return new


def paired_observations(agent, cfg, distraction: str, steps: int = 100, seed: int = 0):
    """The same states seen clean and under ``distraction``: ``(clean, distracted)``, each ``(steps, k*3, H, W)``
    uint8. The agent acts in the clean env; its actions are replayed in the distracted one, which (same
    seed, same actions) goes through the same physics, so row ``t`` of both is one state."""
    import numpy as np

    from .envs import FrameStack
    from .loop import make_eval_env

    check_distractable(cfg.task)
    envs = [make_eval_env(cfg, agent.cfg.render_size) for _ in range(2)]
    envs[1] = DistractedEnv(envs[1], check_distraction(distraction), seed=seed)
    stacks = [FrameStack(e.frame_stack) for e in envs]
    obs = [s.reset(e.reset(seed=seed)[0]) for s, e in zip(stacks, envs)]
    clean, distracted = [], []
    try:
        for _ in range(steps):
            clean.append(obs[0]), distracted.append(obs[1])
            action = agent.act(obs[0], deterministic=True)
            out = [e.step(action) for e in envs]
            if out[0][3] or out[0][2]:
                obs = [s.reset(e.reset()[0]) for s, e in zip(stacks, envs)]
            else:
                obs = [s.push(o[0]) for s, o in zip(stacks, out)]
    finally:
        for e in envs:
            e.close()
    return np.stack(clean), np.stack(distracted)


def representation_shift(agent, clean, distracted):
    """How far each representation dimension moves when the same states are distracted:
    ``mean_t |h_i(distracted_t) - h_i(clean_t)| / std_t h_i(clean_t)``, shape ``(feature_dim,)`` (the unmasked
    encoder output ``h``, so it can be read against DR2's mask weight on each dimension)."""
    import torch

    with torch.no_grad():
        h_c = agent.encoder(torch.from_numpy(clean)).numpy()
        h_d = agent.encoder(torch.from_numpy(distracted)).numpy()
    return abs(h_d - h_c).mean(axis=0) / (h_c.std(axis=0) + 1e-6)



SHIFT_STEPS = {"ci": 30, "small": 120, "full": 250}
"""Notebook 11's paired states per distraction for :func:`representation_shifts`, per budget."""


def representation_shifts(agents: dict, steps: int, seed: int = 0, distractions=None) -> pd.DataFrame:
    """:func:`representation_shift` of every agent of ``agents`` (``{variant: agent}``) under every one of
    ``distractions`` (default: all), on ``steps`` paired states each (:func:`paired_observations`): one row
    per agent, distraction and representation dimension (``agent`` ``sac/<variant>``, ``distraction``,
    ``dim``, ``shift``): notebook 11's table, and ``data/results/notebook_tables_small/`` at ``small``."""
    rows = []
    for variant, agent in agents.items():
        for name in (DISTRACTIONS if distractions is None else distractions):
            clean, distracted = paired_observations(agent, agent.train_config.resolved(), name, steps=steps, seed=seed)
            shift = representation_shift(agent, clean, distracted)
            rows.append(pd.DataFrame({"agent": f"sac/{variant}", "distraction": name, "dim": np.arange(len(shift)),
                                      "shift": shift}))
    return pd.concat(rows, ignore_index=True)

# ---- several runs' distraction_eval.csv, side by side (Table 3's layout) ----

# our distractions that stand for a Table 3 setting (data/paper/dmcgb.csv tabulates the two video settings)
PAPER_SETTING = {"video_easy_proxy": "video_easy", "video_hard_proxy": "video_hard"}


def _in_distraction_order(df: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """``df`` sorted by ``by``, the ``distraction`` column in ``ALL``'s order (clean first), not alphabetically."""
    order = {name: i for i, name in enumerate(ALL)}
    return df.sort_values(by, key=lambda c: c.map(order) if c.name == "distraction" else c).reset_index(drop=True)


def latest_distraction_rows(rows: pd.DataFrame) -> pd.DataFrame:
    """Of ``results.load_results(paths, kind="distraction_eval")``, each run's rows at its latest evaluated
    env step (rows of :func:`distracted_evaluation`, which have no ``env_step``, are kept whole). Raises
    ValueError when the runs were evaluated with different episode counts or seeds (their returns would not
    be paired): pass the rows of one setting."""
    if "env_step" in rows:
        run = "run_dir" if "run_dir" in rows else ["agent", "variant", "task", "seed"]
        rows = rows[rows["env_step"] == rows.groupby(run)["env_step"].transform("max")]
    last = rows.assign(run_dir=rows["run_dir"] if "run_dir" in rows else
                       rows[["agent", "variant", "task", "seed"]].astype(str).agg("/".join, axis=1))
    settings = last[["eval_episodes", "eval_seed"]].drop_duplicates()
    if len(settings) > 1:
        listed = ", ".join(f"{int(r.eval_episodes)} episodes from seed {int(r.eval_seed)}"
                           for r in settings.itertuples(index=False))
        raise ValueError(f"the runs were evaluated under more than one setting ({listed}); "
                         "select the rows of one (eval_episodes, eval_seed) first")
    return last


def generalisation_cells(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per (agent, variant, distraction) from several runs' distraction rows (their latest env step):
    the mean return over seeds, its range, the number of seeds, and ``kept_of_clean``, the mean over seeds of
    each run's return under the distraction over its clean return (NaN without a ``clean`` row or at a clean
    return of 0)."""
    last = latest_distraction_rows(rows)
    clean = last[last["distraction"] == CLEAN].set_index("run_dir")["episode_return"]
    last = last.assign(kept=last["episode_return"] / last["run_dir"].map(clean).replace(0, float("nan")))
    cells = (last.groupby(["agent", "variant", "distraction"])
             .agg(mean_return=("episode_return", "mean"), min_return=("episode_return", "min"),
                  max_return=("episode_return", "max"), seeds=("seed", "nunique"), kept_of_clean=("kept", "mean"),
                  eval_episodes=("eval_episodes", "first"),
                  **({"env_step": ("env_step", "max")} if "env_step" in last else {}))
             .reset_index())
    return _in_distraction_order(cells, ["agent", "variant", "distraction"])


def dr2_gaps(rows: pd.DataFrame) -> pd.DataFrame:
    """DR2 minus its base under each distraction, paired by seed (the same agent and seed, variants ``dr2``
    and ``base``): one row per (agent, distraction) with the mean gap, its range, the paired seeds,
    ``dr2_ahead`` (on how many of them DR2's return is higher), ``t_low, t_high``, the 95 % t interval of
    the mean gap over seeds, and ``sd``, the spread of the per-seed gaps (:func:`dr2_lite.stats.paired_comparison`;
    NaN with one seed)."""
    last = latest_distraction_rows(rows)
    wide = last.pivot_table(index=["agent", "distraction", "seed"], columns="variant", values="episode_return")
    if not {"base", "dr2"} <= set(wide.columns):
        raise ValueError(f"need both variants 'base' and 'dr2'; the rows hold {', '.join(map(str, wide.columns))}")
    gap = (wide["dr2"] - wide["base"]).dropna().rename("gap").reset_index()
    gaps = (gap.groupby(["agent", "distraction"])["gap"]
            .agg(mean_gap="mean", min_gap="min", max_gap="max", seeds="count", dr2_ahead=lambda g: int((g > 0).sum()))
            .reset_index())
    paired = wide[["base", "dr2"]].dropna().reset_index()
    bounds = []
    for r in gaps.itertuples(index=False):
        g = paired[(paired["agent"] == r.agent) & (paired["distraction"] == r.distraction)]
        if r.seeds < 2:
            bounds.append((np.nan, np.nan, np.nan))
            continue
        c = stats.paired_comparison(dict(zip(g["seed"], g["base"])), dict(zip(g["seed"], g["dr2"])))
        bounds.append((c.t_low, c.t_high, c.sd))
    gaps["t_low"], gaps["t_high"], gaps["sd"] = ([b[i] for b in bounds] for i in range(3))
    return _in_distraction_order(gaps, ["agent", "distraction"])


def generalisation_reading(cells: pd.DataFrame, gaps: pd.DataFrame, paper: pd.DataFrame | None = None,
                           task: str | None = None) -> str:
    """What the numbers say, one line per distraction and a closing line, computed from ``cells``
    (:func:`generalisation_cells`) and ``gaps`` (:func:`dr2_gaps`); ``paper`` (``dr2.paper_table("dmcgb")``)
    with ``task`` adds Table 3's SVEA and DR2 beside each video proxy."""
    lines = []
    for (agent, name), g in cells.groupby(["agent", "distraction"], sort=False):
        by = g.set_index("variant")
        parts = []
        for variant, r in by.iterrows():
            kept = "" if name == CLEAN or pd.isna(r.kept_of_clean) else f", keeps {r.kept_of_clean:.0%} of clean"
            spread = f"seeds {r.min_return:.1f}-{r.max_return:.1f}" if r.seeds > 1 else "1 seed"
            parts.append(f"{variant} {r.mean_return:.1f} ({spread}{kept})")
        line = f"{name}: " + "; ".join(parts)
        gap = gaps[(gaps["agent"] == agent) & (gaps["distraction"] == name)]
        if len(gap):
            r = gap.iloc[0]
            ci = "" if r.seeds < 2 else f" (t [{r.t_low:+.1f}, {r.t_high:+.1f}])"
            line += f"; DR2 - base {r.mean_gap:+.1f}{ci}, ahead on {r.dr2_ahead} of {r.seeds} seeds"
        if paper is not None and name in PAPER_SETTING:
            ref = paper[(paper["task"] == task) & (paper["setting"] == PAPER_SETTING[name])].set_index("method")
            if {"SVEA", "DR2"} <= set(ref.index):
                line += (f" [Table 3, {PAPER_SETTING[name]} with DAVIS videos, 500k frames: SVEA "
                         f"{ref.loc['SVEA', 'mean']:.0f}, DR2 {ref.loc['DR2', 'mean']:.0f}]")
        lines.append(line)
    seeds = int(gaps["seeds"].min()) if len(gaps) else 0
    episodes = int(cells["eval_episodes"].iloc[0])
    at = f" at {int(cells['env_step'].max()):,} env steps" if "env_step" in cells else ""
    if seeds < 2:  # one pair: a difference, no spread
        verdict = "one seed: no comparison across seeds, so no condition can be read as a difference."
    else:
        apart = [f"{r.distraction} ({'above' if r.t_low > 0 else 'below'})" for r in gaps.itertuples()
                 if r.t_low > 0 or r.t_high < 0]
        verdict = (f"the 95 % t interval of DR2 - base over seeds excludes 0 under {len(apart)} of {len(gaps)} "
                   f"conditions{': ' + ', '.join(apart) if apart else ''}."
                   + (f" With {seeds} seeds a condition shares one sign on every seed with probability "
                      f"{2 * 0.5 ** seeds:.2g} by chance alone, so a shared sign is no evidence." if seeds < 5 else ""))
    lines.append(f"{seeds} paired seed{'s' * (seeds != 1)}{at}, {episodes} "
                 f"episode{'s' * (episodes != 1)} per cell: {verdict}")
    per_variant = cells.groupby("variant", sort=False)["seeds"].max()
    if per_variant.nunique() > 1:  # a pair still training: its finished half is in the means, not in the gaps
        lines[-1] += (" The variants' means cover different seeds (" + ", ".join(f"{v} {n}" for v, n in
                      per_variant.items()) + "): only the paired gaps compare like with like.")
    return "\n".join(lines)
