"""The ``sweep`` and ``sweep-status`` subcommands: flags to :func:`dr2_lite.sweep.sweep` and the status
table printed (the sweep format itself is documented in ``sweep.py``)."""
from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from .cli_flags import add_override_flags, comma_list, device_name, task_name
from .config import BUDGETS, budget, int_at_least
from .overrides import parse_pairs
from .results import read_json
from .sweep import STATES, _say, sweep, sweep_status
from .sweep_slurm import SLURM_TIME_MIN

DESCRIPTION = ("Run agents x variants x tasks x seeds, each run in its own folder under --out, through submitit "
               "(local processes or a Slurm job array). Rerunning continues: finished runs are skipped, "
               "interrupted ones resume from their last checkpoint, failed ones are retried.")
_positive = int_at_least(1)  # --jobs, --threads-per-job


def _time_min(text: str) -> int:
    """Minutes from ``90``, ``1:30`` or ``1:30:00`` (H:MM[:SS])."""
    parts = [int(p) for p in text.split(":")]
    if len(parts) == 1:
        return parts[0]
    hours, minutes, seconds = (parts + [0])[:3]
    return hours * 60 + minutes + (1 if seconds else 0)


def _slurm_time_default() -> str:
    return ", ".join(f"{name} {minutes // 60} h" if minutes >= 60 else f"{name} {minutes} min"
                     for name, minutes in SLURM_TIME_MIN.items())


def add_parsers(subparsers) -> None:
    """Add the ``sweep`` and ``sweep-status`` subcommands to ``subparsers`` (an argparse subparsers
    action); each parser's default ``handler`` is :func:`main_sweep` or :func:`main_status`."""
    from .agents import AGENTS
    from .dr2_config import VARIANTS

    s = subparsers.add_parser("sweep", help="agents x variants x tasks x seeds through submitit (local or Slurm)",
                              description=DESCRIPTION)
    s.add_argument("--out", required=True, help="sweep folder, e.g. runs/NAME (rerun with only --out to continue)")
    s.add_argument("--agents", type=comma_list("agent", list(AGENTS)), metavar="A[,A...]",
                   help=f"comma-separated, from {', '.join(AGENTS)} (default: sac)")
    s.add_argument("--variants", type=comma_list("variant", list(VARIANTS)), metavar="V[,V...]",
                   help=f"comma-separated, from {', '.join(VARIANTS)} (default: base,dr2)")
    s.add_argument("--tasks", type=comma_list("task", check=task_name), metavar="T[,T...]",
                   help="comma-separated; each a DMC task, an Atari game or a confounder-lab task "
                        "(`python -m dr2_lite tasks`; default: cartpole_swingup)")
    s.add_argument("--seeds", help="1-5, 1,3,7 or 1-3,10 (default: 1-3)")
    s.add_argument("--budget", choices=BUDGETS, help="default: $DR2_BUDGET, else small")
    s.add_argument("--executor", choices=("local", "slurm"), default="local",
                   help="local processes on this machine, or a Slurm job array (default: local)")
    s.add_argument("--jobs", type=_positive, metavar="N",
                   help="local: runs at a time (default: CPUs // threads-per-job)")
    s.add_argument("--threads-per-job", type=_positive, default=1, metavar="N",
                   help="torch threads of each run (default: 1)")
    for flag in ("--env-steps", "--eval-every", "--checkpoint-every", "--eval-episodes", "--init-agent-steps",
                 "--batch-size"):
        s.add_argument(flag, type=int, metavar="N", help="as for `train`, for every run (default: the budget's)")
    add_override_flags(s, scope=", every run")
    s.add_argument("--device", type=device_name, metavar="auto|cpu|cuda",
                   help="where every run's networks run, as for `train` (default: auto); on a Slurm cluster's GPU "
                        "nodes ask for the GPU too, e.g. --slurm gpus_per_node=1")
    g = s.add_argument_group("slurm (with --executor slurm)")
    g.add_argument("--partition", help="Slurm partition (default: the cluster's)")
    g.add_argument("--time", type=_time_min, metavar="MIN|H:MM[:SS]",
                   help=f"per-run time limit (default by budget: {_slurm_time_default()})")
    g.add_argument("--cpus-per-task", type=int, metavar="N", help="default: --threads-per-job")
    g.add_argument("--mem-gb", type=float, metavar="GB", help="memory per run (default: the cluster's)")
    g.add_argument("--array-parallelism", type=int, metavar="N", help="array tasks running at once (default: 256)")
    g.add_argument("--slurm", action="append", metavar="KEY=VALUE",
                   help="other submitit Slurm parameter (qos=high) or raw sbatch flag (mail-type=END) (repeatable; default: none)")
    g.add_argument("--wait", action="store_true", help="wait until every Slurm job has ended")
    s.set_defaults(handler=main_sweep)

    st = subparsers.add_parser("sweep-status", help="state of every run of a sweep: done/running/failed/pending")
    st.add_argument("out", help="sweep folder")
    st.set_defaults(handler=main_status)


def _sweep_kwargs(args) -> dict:
    """Keyword arguments of :func:`sweep` from parsed flags; flags left out come from ``sweep.json``."""
    manifest = read_json(Path(args.out) / "sweep.json", {})
    overrides = {k: getattr(args, k) for k in ("env_steps", "eval_every", "checkpoint_every", "eval_episodes",
                                               "init_agent_steps", "batch_size", "render_shadow_size", "device")
                 if getattr(args, k) is not None}
    if args.set:
        overrides["agent_args"] = parse_pairs(args.set, "--set")
    if args.dr2_set:
        overrides["dr2_args"] = parse_pairs(args.dr2_set, "--dr2-set")
    kwargs = {k: getattr(args, k) or manifest.get(k) or default
              for k, default in dict(agents="sac", variants="base,dr2", tasks="cartpole_swingup",
                                     seeds="1-3").items()}
    kwargs["budget_name"] = args.budget or manifest.get("budget") or budget()
    kwargs["overrides"] = overrides or manifest.get("overrides", {})
    slurm = {k: v for k, v in dict(partition=args.partition, time_min=args.time, cpus_per_task=args.cpus_per_task,
                                   mem_gb=args.mem_gb, array_parallelism=args.array_parallelism).items()
             if v is not None}
    if args.slurm:
        slurm["extra"] = parse_pairs(args.slurm, "--slurm")
    return dict(**kwargs, executor=args.executor, jobs=args.jobs, threads_per_job=args.threads_per_job,
                slurm=slurm, wait=args.wait)


def _print_status(table: pd.DataFrame) -> None:
    counts = table["state"].value_counts()
    _say(table.drop(columns=["agent", "variant", "task", "seed", "log", "log_tail"]).to_string(index=False))
    _say(", ".join(f"{counts.get(s, 0)} {s}" for s in STATES))
    for _, row in table[table["state"] == "failed"].iterrows():
        _say(f"\n--- {row['run']} failed: {row['detail']}\n    log: {row['log']}")
        if row["log_tail"]:
            _say("    " + row["log_tail"].replace("\n", "\n    "))


def main_sweep(args: argparse.Namespace) -> int:
    """``sweep``: run or continue a sweep, print its status; 1 if any run failed, else 0."""
    table = sweep(args.out, **_sweep_kwargs(args))
    _print_status(table)
    return int((table["state"] == "failed").any())


def main_status(args: argparse.Namespace) -> int:
    """``sweep-status``: print every run's state and the last log lines of failed runs; always 0."""
    _print_status(sweep_status(args.out))
    return 0

