"""Ready-made experiments built on :func:`dr2_lite.loop.train_loop`: the demo of ``make demo``, the
in-process grids the notebooks run, and the trained agents notebooks 00, 01, 02, 05 and 09 share
(shipped in ``data/agents`` at ``small``, trained in-process otherwise)."""
from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from pathlib import Path

import pandas as pd

from .config import BUDGET_DEFAULTS, HOW_NOT_WHICH, TrainConfig
from .plots import learning_curves_by_task
from .results import list_runs, load_results, read_json, run_dirs, run_finished, run_wall_time
from .tables import final_score_table, method_label
from .evaluate import random_policy_returns
from . import catalogue
from .catalogue import SHIPPED_BUDGET, SHIPPED_SEED, recreate_hint, shipped_agent, shipped_missing, train_command
from .pretrained import export_policy, load_policy
from .runfolder import FolderBusy
from .loop import train_loop


WAIT_POLL_S = 5.0
"""How often :func:`_train_when_free` looks again at a run folder that another process is training."""


def _train_when_free(cfg: TrainConfig, out: str | Path, progress: bool = False) -> Path:
    """:func:`dr2_lite.loop.train_loop`, except that a run folder another process is training (a second notebook
    kernel opened on the same shared run, or a test worker beside it) is waited for, with one line saying so,
    instead of refused: once that process lets go, the run is loaded if it finished, resumed otherwise. The
    command line keeps refusing at once (``train --out`` names a folder of its own)."""
    said = False
    while True:
        try:
            return train_loop(cfg, out, progress=progress)
        except FolderBusy as busy:
            if not said:
                print(f"waiting: {str(busy).split('; ')[0]}; this goes on when it lets go", file=sys.stderr,
                      flush=True)
                said = True
            time.sleep(WAIT_POLL_S)



def final_scores(evals: pd.DataFrame) -> pd.DataFrame:
    """Final evaluation return per (agent, variant, task, budget, env_step): mean and std over seeds
    (:func:`dr2_lite.tables.final_score_table`). Runs of one method that stopped at different env steps
    are separate rows, never averaged; a note on stderr says so, since the table alone reads as two methods."""
    table = final_score_table(evals)
    several = table["budget"].nunique() > 1
    for (agent, variant, task, budget), g in table.groupby(["agent", "variant", "task", "budget"], sort=True):
        if len(g) > 1:
            steps = [str(e) for e in g["env_step"]]
            print(f"note: {method_label(agent, variant)} on {task}" + (f" (budget {budget})" if several else "")
                  + f": runs end at {', '.join(steps[:-1])} and {steps[-1]} env steps; shown as separate rows, "
                  "not averaged", file=sys.stderr)
    return table


RUN_FILES = ("config.json", "eval.csv", "train.csv", "mask.csv", "meta_grad.csv", "status.json", "distraction_eval.csv")


def collect_runs(src: str | Path, dest: str | Path) -> list[Path]:
    """Copy every *finished* run folder under ``src`` (its CSVs, config and status; no checkpoint) to
    the same relative place under ``dest``, so results can be committed and re-summarized from the
    copies alone. Unfinished runs are listed on stderr and left out. Returns the copies. Where ``dest``
    is ``src`` itself (copies committed run by run, read again in place), nothing is copied and the
    finished runs are returned as they are."""
    src, dest = Path(src).resolve(), Path(dest)
    in_place = dest.resolve() == src
    copied = []
    for d in run_dirs(src):
        if not run_finished(d):
            print(f"{d}: not finished; not collected", file=sys.stderr)
            continue
        target = dest / d.relative_to(src)
        if in_place:
            copied.append(target)
            continue
        target.mkdir(parents=True, exist_ok=True)
        for name in RUN_FILES:
            if (d / name).is_file():
                shutil.copy2(d / name, target / name)
        copied.append(target)
    return copied


def summarize(root: Path, out: Path | None = None, title: str | None = None,
              random_episodes: int = 10) -> pd.DataFrame:
    """Collect every run under ``root`` into ``out`` (default ``root``): ``eval_all.csv``,
    ``final_scores.csv``, ``wall_time.csv`` (measured seconds per run, :func:`run_wall_time`) and
    ``learning_curve.png`` (a panel per task) with a uniform-random policy's mean return as a
    dashed floor (``random_policy.csv``). Prints and returns the final-score table."""
    root = Path(root)
    out = Path(out) if out is not None else root
    out.mkdir(parents=True, exist_ok=True)
    evals = load_results(root)
    evals.to_csv(out / "eval_all.csv", index=False)
    table = final_scores(evals)
    table.to_csv(out / "final_scores.csv", index=False)
    floors = pd.DataFrame([{"task": task, "episodes": random_episodes,
                            "mean_return": float(random_policy_returns(task, random_episodes).mean())}
                           for task in sorted(evals["task"].unique())])
    floors.to_csv(out / "random_policy.csv", index=False)
    runs = list_runs(root)
    timing = pd.DataFrame([{**run[["agent", "variant", "task", "seed"]], **run_wall_time(run.run_dir),
                            "run_dir": str(Path(run.run_dir).relative_to(root.resolve()))}
                           for _, run in runs.iterrows() if (Path(run.run_dir) / "train.csv").is_file()])
    if len(timing):
        timing.to_csv(out / "wall_time.csv", index=False)
    fig, _ = learning_curves_by_task(evals, title=title, floors=dict(zip(floors["task"], floors["mean_return"])))
    fig.savefig(out / "learning_curve.png", dpi=120)
    steps = ", ".join(sorted({f"{t}: {int(s)}" for t, s in table[["task", "env_step"]].itertuples(index=False)}))
    print(f"\nFinal evaluation return (env steps = agent steps x action repeat; {steps}):")
    print(table.to_string(index=False, float_format=lambda x: f"{x:.1f}"))
    print("Uniform random policy: " + ", ".join(f"{r.task} {r.mean_return:.1f}" for r in floors.itertuples()))
    print(paired_reading(root))
    return table


def paired_reading(root: Path) -> str:
    """Every variant against its base, paired by seed (:mod:`dr2_lite.compare`), or why there is no pair."""
    from . import compare

    try:
        return compare.reading(compare.compare(compare.run_scores(root)))
    except (ValueError, FileNotFoundError) as err:
        return f"No DR2-vs-base comparison: {err}"


def run_grid(agents, variants, tasks, seeds, budget: str, out: str | Path, progress: bool = False,
             **overrides) -> pd.DataFrame:
    """Train every (agent, variant, task, seed) in this process, one after another, into
    ``out/<agent>-<variant>/<task>/seed<N>`` (resumable; finished runs are skipped), and return all
    their evaluations as one long DataFrame. ``overrides`` are :class:`TrainConfig` fields (e.g.
    ``env_steps``). For many runs or a cluster use ``python -m dr2_lite sweep``."""
    out = Path(out)
    for agent in agents:
        for variant in variants:
            for task in tasks:
                for seed in seeds:
                    cfg = TrainConfig(agent=agent, task=task, variant=variant, seed=seed, budget=budget, **overrides)
                    _train_when_free(cfg, out / f"{agent}-{variant}" / task / f"seed{seed}", progress=progress)
    return load_results(out)


NOTEBOOK_TABLES = Path(__file__).resolve().parent.parent / "data" / "results" / "notebook_tables_small"
"""The shipped agents' evaluations that notebooks 02 and 11 read at ``small`` (``scripts/notebook_tables_small.py``)."""


def notebook_table(name: str, budget: str, train: bool = False, seed: int = SHIPPED_SEED) -> pd.DataFrame | None:
    """The committed table ``NOTEBOOK_TABLES/<name>.csv`` where a notebook would compute it from the shipped
    agents (``small``, their seed :data:`~dr2_lite.catalogue.SHIPPED_SEED`, not ``train``), with a line
    saying so; None where the notebook computes it itself (another budget or seed, ``train``, or no such
    file, as in an installed package)."""
    path = NOTEBOOK_TABLES / f"{name}.csv"
    if budget != SHIPPED_BUDGET or train or seed != SHIPPED_SEED or not path.is_file():
        return None
    print(f"read data/results/notebook_tables_small/{name}.csv: the shipped agents' evaluation, made by "
          "scripts/notebook_tables_small.py; TRAIN = True trains and evaluates here instead")
    return pd.read_csv(path)


def use_shipped(budget: str, train: bool = False, task: str = "cartpole_swingup", seed: int = SHIPPED_SEED,
                variants=("base", "dr2")) -> bool:
    """Whether the notebooks load the shipped agents (``data/agents``, :func:`dr2_lite.catalogue.shipped_agent`)
    instead of training: at ``small`` (the budget they were trained at), unless ``train``, when every file
    is there. A missing file at ``small`` is named on stderr, since training instead takes hours."""
    if train or budget != SHIPPED_BUDGET:
        return False
    missing = [p for v in variants for p in shipped_missing(v, task, seed)]
    if missing:
        print(f"note: {', '.join(map(str, missing))} not found, so the agents are trained here (1-2 hours at "
              f"small); {recreate_hint(variants[0], task, seed)}", file=sys.stderr)
    return not missing


def _dr2_departures(run_dir: Path, variant: str) -> str:
    """``"; DR2 settings other than today's defaults: beta_mode=absolute, ..."`` for a run whose recorded
    ``dr2_config`` differs from the variant's config today (one trained before a default changed), else ``""``."""
    from .dr2_config import DR2Config

    recorded, today = read_json(Path(run_dir) / "config.json", {}).get("dr2_config"), DR2Config.for_variant(variant)
    if not recorded or today is None:
        return ""
    today = json.loads(json.dumps(dataclasses.asdict(today)))
    changed = [f"{k}={v}" for k, v in sorted(recorded.items()) if k in today and today[k] != v]
    return f"; DR2 settings other than today's defaults: {', '.join(changed)}" if changed else ""


def run_label(variant: str, dr2_args: dict | None = None, overrides: dict | None = None) -> str:
    """The folder name of a :func:`trained_agents` run: ``sac-<variant>``, then ``@key=value,...`` for every
    setting changed from the defaults (DR2's only on the variants that have DR2), so that a changed knob
    trains into a folder of its own instead of clashing with the default run's recorded config."""
    changed = {k: v for k, v in (overrides or {}).items() if k not in HOW_NOT_WHICH}
    changed.update({} if variant == "base" else (dr2_args or {}))
    suffix = ",".join(f"{k}={changed[k]}" for k in sorted(changed))
    return f"sac-{variant}" + (f"@{suffix}" if suffix else "")


def trained_agents(budget: str, task: str = "cartpole_swingup", seed: int = SHIPPED_SEED, variants=("base", "dr2"),
                   runs: str | Path = "runs/trained", progress: bool = False, train: bool = False,
                   dr2_args: dict | None = None, **overrides) -> dict:
    """``{variant: trained sac agent}`` for notebooks that study a trained agent (01, 02, 05, 09).

    At ``small``, unless ``train``, these are the shipped agents of ``data/agents`` (loaded in seconds;
    :func:`use_shipped`). Otherwise each agent is trained here at ``budget`` into
    ``runs/<budget>/sac-<variant>/<task>/seed<N>`` (resumable, so the notebooks share one training: the
    first trains, the others load; the runs ``demo`` in notebook 00 trains), exported as an fp16 policy and
    loaded back. At ``ci`` these agents have seen 2000 env steps: enough to exercise every analysis, not to
    show what a trained agent's representation looks like. Each agent has ``run_dir`` (the folder of its
    ``eval.csv`` and ``train.csv``), ``train_config`` and ``provenance`` (with the command that trained it).

    ``dr2_args`` (DR2Config fields, e.g. ``{"beta_rr": 0.5}``) and ``overrides`` (TrainConfig fields,
    e.g. ``env_steps=1000``) change the runs: the shipped agents were trained with neither, so these
    train here, each into its own folder (:func:`run_label`). ``device="cuda"`` (or ``threads``) changes
    only where a run trains, not which run it is: same folder, and the shipped agents still load.
    """
    overrides = {k: v for k, v in overrides.items() if v is not None}
    fixed = {"agent", "task", "variant", "seed", "budget", "dr2_args"}  # arguments of their own, or not sac's
    bad = sorted(k for k in overrides if k in fixed or k not in {f.name for f in dataclasses.fields(TrainConfig)})
    if bad:
        raise ValueError(f"not a TrainConfig field trained_agents can change: {', '.join(bad)}")
    changes_the_run = set(overrides) - set(HOW_NOT_WHICH)
    if not (dr2_args or changes_the_run) and use_shipped(budget, train, task, seed, variants):
        agents = {v: shipped_agent(v, task, seed) for v in variants}
        for v, agent in agents.items():
            p, where = agent.provenance, Path(agent.run_dir).relative_to(catalogue.AGENTS_DIR.parent.parent)
            print(f"sac/{v}: loaded the shipped agent {where}/ "
                  f"(the run of `{p['command']}`: {p['trained_env_steps']} env steps, final evaluation return "
                  f"{p['final_eval_return']:.1f} over {p['eval_episodes']} episodes; where it was trained: "
                  f"data/agents/README.md){_dr2_departures(agent.run_dir, v)}")
        return agents
    agents = {}
    for variant in variants:
        run = Path(runs) / budget / run_label(variant, dr2_args, overrides) / task / f"seed{seed}"
        cfg = TrainConfig(agent="sac", task=task, variant=variant, seed=seed, budget=budget, **overrides,
                          dr2_args={} if variant == "base" else dict(dr2_args or {}))
        _train_when_free(cfg, run, progress=progress)
        agents[variant] = load_policy(export_policy(run, run / "policy.pt", command=train_command(cfg, str(run))))
        agents[variant].run_dir = run
    return agents


LAB_TASK = "cartpole_swingup-states+noise8+spurious5"
"""The demo's task: the confounder lab's cartpole (``lab.py``), where a run takes minutes."""


def demo(budget: str = "small", seeds: int = 1, out: Path = Path("runs/demo"), task: str = LAB_TASK,
         progress: bool = True) -> pd.DataFrame:
    """Train ``sac`` and ``sac + DR2`` on ``task`` (default: the confounder lab, minutes per run at
    ``small``), print the final-score table and what it can show, and save CSVs and PNGs in ``out``; on a
    lab task the table has both distributions, and the shipped pixel agents' committed learning curves
    (``data/agents``) are drawn beside it."""
    from .lab import is_lab_task

    out = Path(out)
    if not is_lab_task(task):  # the pixel demo: hours at small
        run_grid(["sac"], ["base", "dr2"], [task], range(1, seeds + 1), budget, out, progress=progress)
        table = summarize(out, title=f"sac vs sac+DR2, {task}, budget={budget}",
                          random_episodes=BUDGET_DEFAULTS[budget]["eval_episodes"])
        if budget == "ci":
            print("\nThe 'ci' budget only checks that the pipeline runs; it says nothing about which agent is better.")
        print(f"\nwrote {out / 'final_scores.csv'} and {out / 'learning_curve.png'}")
        return table
    return _lab_demo(budget, seeds, out, task, progress)


def _lab_demo_mask_weights(out: Path, task: str, budget: str) -> pd.DataFrame | None:
    """The mask's effective weight on every observation dim (``lab_diagnostics.input_gain``) of each DR2
    run of the demo under ``out``, with its kind and seed; None without such a run."""
    from .lab_analysis import run_readings
    from .results import run_dirs
    from .run_reader import read_run_config

    parts = []
    for d in run_dirs(out):
        cfg, _ = read_run_config(d)
        if cfg.variant == "dr2" and cfg.task == task and cfg.budget == budget and (d / "checkpoint").is_dir():
            parts.append(run_readings(d)["gain"])
    return pd.concat(parts, ignore_index=True) if parts else None


def _lab_demo(budget: str, seeds: int, out: Path, task: str, progress: bool) -> pd.DataFrame:
    from .config import budget_defaults
    from .lab_plots import lab_kind_bars, lab_returns
    from .plots import learning_curves

    evals = run_grid(["sac"], ["base", "dr2"], [task], range(1, seeds + 1), budget, out, progress=progress)
    evals = evals[(evals["task"] == task) & (evals["budget"] == budget)].assign(method=evals["variant"])
    evals.to_csv(out / "eval_all.csv", index=False)
    last = evals[evals["env_step"] == evals["env_step"].max()]
    table = last.groupby("variant").agg(seeds=("seed", "nunique"), env_step=("env_step", "max"),
                                        train_distribution=("train_dist_return", "mean"),
                                        shifted_evaluation=("episode_return", "mean")).reset_index()
    table.to_csv(out / "final_scores.csv", index=False)
    episodes = budget_defaults(task, budget)["eval_episodes"]
    floor = float(random_policy_returns(task, episodes).mean())
    fig, _ = lab_returns(evals)
    fig.savefig(out / "learning_curve.png", dpi=110, bbox_inches="tight")
    print(f"\nsac vs sac+DR2 on {task} (the confounder lab: 8 noise and 5 spurious dims, the spurious ones "
          f"inverted at evaluation), budget {budget!r}, {int(table['env_step'].max())} env steps, "
          f"{int(table['seeds'].min())} seed(s); final evaluation return:")
    print(table.to_string(index=False, float_format=lambda x: f"{x:.1f}"))
    print(f"Uniform random policy: {floor:.1f}")
    gap = (table["train_distribution"] - table["shifted_evaluation"]).round(0).astype(int).tolist()
    print(f"The drop from the training to the shifted distribution ({', '.join(map(str, gap))} for "
          f"{', '.join(table['variant'])}) is what leaning on the spurious dimensions costs.")
    if budget == "ci":
        print("The 'ci' budget only checks that the pipeline runs; it says nothing about which agent is better.")
    else:
        print(f"{int(table['seeds'].min())} seed(s) cannot tell DR2 from the base; the 5-seed comparison with "
              "the ablations and the oracle is data/results/lab_small (notebook 04b).")
    written = [out / "final_scores.csv", out / "learning_curve.png"]
    weights = _lab_demo_mask_weights(out, task, budget)
    if weights is not None:
        weights.to_csv(out / "mask_weights.csv", index=False)
        fig, _ = lab_kind_bars(weights, "effective_weight", "mask's effective weight")
        fig.savefig(out / "mask_weights.png", dpi=110, bbox_inches="tight")
        written += [out / "mask_weights.csv", out / "mask_weights.png"]
        per_kind = weights.groupby("kind", sort=False)["effective_weight"].mean()
        print("DR2's mask, effective weight per observation kind (mean over the kind's dims, "
              f"{weights['seed'].nunique()} seed(s); the weights start at 0.5): "
              + ", ".join(f"{k} {v:.3f}" for k, v in per_kind.items()))
        print("A mask that found the confounders would weigh noise and spurious below state; one seed shows "
              "one seed; the lab's multi-seed readings are data/results/lab_small (notebook 04b).")
    agents_dir = catalogue.AGENTS_DIR
    shipped = load_results(agents_dir) if agents_dir.is_dir() and any(agents_dir.rglob("eval.csv")) else None
    if shipped is not None and len(shipped):
        fig, _ = learning_curves(shipped, title="shipped pixel agents (data/agents), cartpole_swingup")
        fig.savefig(out / "shipped_pixel_agents.png", dpi=110, bbox_inches="tight")
        written.append(out / "shipped_pixel_agents.png")
        final = shipped[shipped["env_step"] == shipped["env_step"].max()]
        print("Shipped pixel agents (committed runs, not trained here): " + ", ".join(
            f"sac/{r.variant} {r.episode_return:.1f} at {int(r.env_step)} env steps ({r.budget})"
            for r in final.itertuples()))
    print(f"\nwrote {', '.join(map(str, written))}")
    return table
