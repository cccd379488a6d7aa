"""A sweep's grid: agents x variants x tasks x seeds at one budget, checked before any job is submitted, and
the runs it holds (:func:`grid_runs`, one TrainConfig per run folder). ``sweep.json`` records the grid
(:mod:`dr2_lite.sweep` launches it); scripts that grow a sweep one seed at a time use :func:`grown_seeds`."""
from __future__ import annotations

import dataclasses
from pathlib import Path

from .config import BUDGETS, TrainConfig
from .results import read_json

GRID = ("agents", "variants", "tasks", "seeds")
FIXED = ("budget", "overrides")  # what a rerun in the same folder must repeat (GRID lists may only grow)
GRID_FIELDS = ("agent", "variant", "task", "seed", "budget", "threads")  # not overridable


def parse_seeds(text: str) -> list[int]:
    """``"1-5"`` -> [1, 2, 3, 4, 5]; ``"1,3,7"``; ``"1-3,10"``."""
    seeds, down = [], []
    try:
        for part in str(text).split(","):
            low, _, high = part.strip().partition("-")
            low, high = int(low), int(high or low)
            down += [part.strip()] if high < low else []  # range() would drop it without a word
            seeds += range(low, high + 1)
    except ValueError:
        seeds = []
    if down:
        raise ValueError(f"bad seeds {text!r}: {', '.join(map(repr, down))} counts down; "
                         f"use e.g. 1-5, 1,3,7 or 1-3,10")
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise ValueError(f"bad seeds {text!r}: use e.g. 1-5, 1,3,7 or 1-3,10 (non-negative, no repeats)")
    return seeds


def grown_seeds(out: str | Path, seeds) -> list[int]:
    """The seeds a sweep folder already holds, then ``seeds`` not among them: the ``--seeds`` that grows it.

    A rerun may only grow a folder (``sweep._claim``), so a script that adds seed 3 to a folder holding 1 and
    2 asks for ``1,2,3``. A folder without ``sweep.json`` (or an unreadable one) holds nothing yet.
    """
    held = (read_json(Path(out) / "sweep.json", {}, strict=False) or {}).get("seeds", [])
    return list(dict.fromkeys([*held, *seeds]))


def _names(value, valid, what: str) -> list[str]:
    names = [n.strip() for n in value.split(",")] if isinstance(value, str) else list(value)
    unknown = [n for n in names if n not in valid]
    if unknown or not names:
        raise ValueError(f"unknown {what}(s) {', '.join(map(repr, unknown)) or '(none given)'}; "
                         f"valid {what}s: {', '.join(valid)}")
    return list(dict.fromkeys(names))


def _task_names(value, valid) -> list[str]:
    """:func:`_names` for tasks, where a confounder-lab task (``<dmc task>-states+...``) is checked by its parser."""
    from .lab import is_lab_task, parse_lab_task

    names = [n.strip() for n in value.split(",")] if isinstance(value, str) else list(value)
    for name in names:
        if is_lab_task(name):
            parse_lab_task(name)
    return _names(names, valid + [n for n in names if is_lab_task(n)], "task")


def make_grid(agents, variants, tasks, seeds, budget_name: str, overrides: dict | None = None) -> dict:
    """Check the grid (names, seeds, budget, TrainConfig overrides) and return it as ``sweep.json`` holds it."""
    from .agents import AGENTS, mismatch_error
    from .atari import ATARI_GAMES
    from .envs import TASKS, task_kind
    from .dr2_config import VARIANTS
    from .resolve import check_config

    if budget_name not in BUDGETS:
        raise ValueError(f"unknown budget {budget_name!r}; valid budgets: {', '.join(BUDGETS)}")
    overrides = dict(overrides or {})
    fixed = sorted(set(overrides) & set(GRID_FIELDS))
    if fixed:
        raise ValueError(f"{', '.join(fixed)} are set by the sweep grid, not by overrides")
    fields = [f.name for f in dataclasses.fields(TrainConfig) if f.name not in GRID_FIELDS]
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ValueError(f"unknown TrainConfig override(s) {', '.join(unknown)}; valid: {', '.join(fields)}")
    grid = dict(agents=_names(agents, AGENTS, "agent"), variants=_names(variants, VARIANTS, "variant"),
                tasks=_task_names(tasks, list(TASKS) + list(ATARI_GAMES)),
                seeds=parse_seeds(seeds) if isinstance(seeds, str) else parse_seeds(",".join(map(str, seeds))),
                budget=budget_name, overrides=overrides)
    for agent in grid["agents"]:  # bad pairs and overrides fail here, not in every job
        for task in grid["tasks"]:
            if AGENTS[agent].kind != task_kind(task):
                raise ValueError(f"{mismatch_error(agent, task, task_kind(task))}; sweep agents and tasks of one kind")
            for variant in grid["variants"]:
                check_config(TrainConfig(agent=agent, task=task, variant=variant, budget=budget_name,
                                         **run_overrides(overrides, variant)))
    return grid


def run_overrides(overrides: dict, variant: str) -> dict:
    """The sweep's overrides as one run of ``variant`` takes them: a base run has no DR2, so it gets
    no ``dr2_args`` (``--dr2-set`` configures the DR2 variants only)."""
    return {k: v for k, v in overrides.items() if not (variant == "base" and k == "dr2_args")}


def run_key(agent: str, variant: str, task: str, seed: int) -> str:
    """A run's folder inside the sweep, ``agent-variant/task/seedN`` (the `train` command's default layout)."""
    return f"{agent}-{variant}/{task}/seed{seed}"


def grid_runs(grid: dict, threads: int | None = None) -> dict[str, TrainConfig]:
    """Every run of the grid: key -> TrainConfig, in task, seed, agent, variant order, so that the runs
    compared with each other (the variants of one task and seed) are submitted, and finish, together."""
    return {run_key(a, v, t, s): TrainConfig(agent=a, variant=v, task=t, seed=s, budget=grid["budget"],
                                             threads=threads, **run_overrides(grid["overrides"], v))
            for t in grid["tasks"] for s in grid["seeds"] for a in grid["agents"] for v in grid["variants"]}
