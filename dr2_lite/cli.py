"""``python -m dr2_lite``: train, list agents and tasks, run the demo.

Every bad input, and every fault of the file system (a full disk, a read-only folder, ``--out`` under a
file), ends in one line on stderr and a non-zero exit, never a traceback (docs/reliability.md).
"""
from __future__ import annotations

import argparse
import errno
import sys
from pathlib import Path

from .cli_flags import (STEP_NOTE, TASK_HELP, add_device_flag, add_override_flags, comma_list, fraction,
                        positive_float, task_name)
from .config import BUDGETS, int_at_least
from .overrides import parse_pairs

class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not usage + traceback
        self.exit(2, f"dr2_lite: error: {message} (see --help)\n")


def _variant(args) -> str:
    chosen = [v for v, on in (("dr2", args.dr2), ("dr2_no_rr", args.dr2_no_rr),
                              ("dr2_no_mask", args.dr2_no_mask)) if on]
    if len(chosen) > 1:
        raise ValueError("choose at most one of --dr2, --dr2-no-rr, --dr2-no-mask")
    return chosen[0] if chosen else "base"


_positive, _non_negative = int_at_least(1), int_at_least(0)


def _os_error(err: OSError) -> str:
    """One line for a file-system fault, a full disk named as such."""
    where = f" ({err.filename})" if getattr(err, "filename", None) else ""
    text = err.strerror or str(err)
    if err.errno == errno.ENOSPC:
        return text if "disk full" in text else f"disk full{where}: {text}"
    if err.errno == errno.EROFS:
        return f"read-only file system{where}: choose a writable --out"
    if err.errno in (errno.ENOTDIR, errno.EEXIST) and where:
        return f"{err.strerror}{where}: a path in --out is a file, not a folder"
    return f"{text}{where}"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m dr2_lite", description="DR2 for pixel RL: train, evaluate, report.",
                     epilog=STEP_NOTE)
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    from .agents import AGENTS

    agent_names = list(AGENTS)

    t = sub.add_parser("train", help="train one agent on one task (resumes if interrupted)", epilog=STEP_NOTE)
    t.add_argument("--agent", default="sac", choices=agent_names, metavar="AGENT",
                   help=f"one of {', '.join(agent_names)} (default: sac; `agents` describes them)")
    t.add_argument("--task", default="cartpole_swingup", type=task_name, metavar="TASK",
                   help=f"{TASK_HELP} (default: cartpole_swingup)")
    t.add_argument("--seed", type=_non_negative, default=1, help="run seed, >= 0 (default: 1)")
    t.add_argument("--dr2", action="store_true", help="add DR2 (RR loss + meta-learned mask)")
    t.add_argument("--dr2-no-rr", action="store_true", help="DR2 without the RR loss (ablation)")
    t.add_argument("--dr2-no-mask", action="store_true", help="DR2 without the mask (ablation)")
    t.add_argument("--budget", choices=BUDGETS, default=None,
                   help="preset sizes (default: $DR2_BUDGET, else small)")
    t.add_argument("--env-steps", type=_positive, metavar="N",
                   help="training length in ENVIRONMENT steps (default: the budget's)")
    t.add_argument("--eval-every", type=_positive, metavar="N",
                   help="evaluate every N ENVIRONMENT steps (default: the budget's)")
    t.add_argument("--checkpoint-every", type=_positive, metavar="N",
                   help="save a checkpoint to resume from every N ENVIRONMENT steps (default: at each evaluation)")
    t.add_argument("--eval-episodes", type=_positive, metavar="N",
                   help="episodes per evaluation (paper: 10; default: the budget's)")
    t.add_argument("--init-agent-steps", type=_non_negative, metavar="N",
                   help="random-action AGENT steps before updates (default: the budget's)")
    t.add_argument("--batch-size", type=_positive, metavar="N",
                   help="minibatch size of every update (default: the budget's, else the agent's: sac 512, Atari agents 32)")
    t.add_argument("--threads", type=_positive, metavar="N", help="torch threads (default: torch's own choice)")
    add_device_flag(t)
    add_override_flags(t)
    t.add_argument("--out", help="run folder (default: runs/AGENT-VARIANT/TASK/seedN)")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--tensorboard", action="store_true",
                   help="also log the CSVs' scalars for TensorBoard, under OUT/tensorboard (the tensorboard extra)")

    sub.add_parser("agents", help="list agents and DR2 variants")
    sub.add_parser("tasks", help="list tasks")

    d = sub.add_parser("demo", help="sac vs sac+DR2 in the confounder lab (minutes): table + PNGs")
    d.add_argument("--budget", choices=BUDGETS, default=None,
                   help="default: $DR2_BUDGET, else small (minutes on a lab task; hours on pixels)")
    d.add_argument("--task", default=None, type=task_name, metavar="TASK",
                   help="default: the lab's cartpole_swingup-states+noise8+spurious5; a pixel task such as "
                        "cartpole_swingup takes hours at small")
    d.add_argument("--seeds", type=_positive, default=1, metavar="N", help="seeds 1..N of each agent (default: 1)")
    d.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")

    b = sub.add_parser("bench", help="measure update, env and replay speeds here, as ratios to a reference update")
    b.add_argument("--quick", action="store_true", help="a reduced set, under a minute")
    b.add_argument("--json", default=None, metavar="PATH", help="also write the report (JSON) here (default: no file)")
    b.add_argument("--threads", type=_positive, default=None, help="torch threads (default: torch's)")
    add_device_flag(b, "the updates and their reference (env, replay and memory figures are the host's)")

    r = sub.add_parser("report", help="write report.md + figures from a runs tree: ours beside the paper's "
                                      "(partial results are fine)")
    r.add_argument("runs", help="a run folder or a tree of them, e.g. runs/small")
    r.add_argument("--out", default="report", help="output folder (default: report)")
    r.add_argument("--reps", type=_positive, default=2000, help="bootstrap replicates for the aggregate intervals (default: 2000)")
    r.add_argument("--seed", type=_non_negative, default=0, help="bootstrap seed (default: 0)")

    from .sweep_cli import add_parsers as add_sweep_parsers
    add_sweep_parsers(sub)

    lab = sub.add_parser("lab-report", help="the confounder lab's tables, figures and reading from run trees "
                                            "(returns on both distributions, mask and probe per observation kind)")
    lab.add_argument("runs", nargs="+", help="run folders or trees of them (e.g. the confounded and oracle sweeps)")
    lab.add_argument("--out", required=True, help="output folder")
    lab.add_argument("--reps", type=_positive, default=2000, help="bootstrap replicates (default: 2000)")
    lab.add_argument("--seed", type=_non_negative, default=0, help="bootstrap seed (default: 0)")

    from .distractions import CLEAN, DISTRACTIONS

    e = sub.add_parser("evaluate", help="evaluate trained DMC runs under test-time distractions (DMC-GB-style "
                                        "colours, video proxies): rows in each run's distraction_eval.csv")
    e.add_argument("runs", nargs="+", help="run folders or trees of them (e.g. a sweep's --out)")
    e.add_argument("--distraction", type=comma_list("distraction", (CLEAN, *DISTRACTIONS)),
                   default=",".join((CLEAN, *DISTRACTIONS)), metavar="NAMES",
                   help=f"comma-separated, from {CLEAN}, {', '.join(DISTRACTIONS)} (default: all of them)")
    e.add_argument("--episodes", type=_positive, default=10, metavar="N",
                   help="episodes per distraction (paper: 10; default: 10)")
    e.add_argument("--seed", type=_non_negative, default=0,
                   help="evaluation seed: episode i starts from seed*1000+i under every distraction (default: 0)")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")

    c = sub.add_parser("compare", help="DR2 vs its base paired by seed: mean difference, 95 %% intervals over "
                                       "seeds, sign count, seeds an effect needs (or a pre-registered plan's analysis)")
    c.add_argument("runs", nargs="*", help="run folders or trees of them (a finished sweep's --out)")
    c.add_argument("--plan", metavar="PLAN.json", help="run a pre-registered plan's analysis on its own run folders "
                                                     "(refused, naming the difference, if the runs do not match it; default: none)")
    c.add_argument("--metric", choices=("final", "last3"), default="final",
                   help="final: the last evaluation's return (default); last3: the mean of the last three")
    c.add_argument("--effect", type=positive_float, metavar="X",
                   help="the difference to plan for when printing the seeds needed (default: the one observed)")
    c.add_argument("--power", type=fraction, default=0.8, metavar="P", help="power for the seeds needed (default: 0.8)")
    c.add_argument("--out", metavar="DIR", help="also write comparison.csv and reading.txt (with --plan: the plan's "
                                                "analysis.csv, paired.csv, analysis.txt) here (default: print only)")

    pw = sub.add_parser("power", help="before spending compute: the paired seeds a DR2-vs-base comparison needs, "
                                      "and their CPU-hours from the committed runs' wall times")
    pw.add_argument("--agent", default="sac", choices=agent_names, metavar="AGENT", help="default: sac")
    pw.add_argument("--task", default="cartpole_swingup", type=task_name, metavar="TASK", help="default: cartpole_swingup")
    pw.add_argument("--budget", choices=BUDGETS, default="small", help="default: small")
    pw.add_argument("--variant", default="dr2", choices=("dr2", "dr2_no_rr", "dr2_no_mask"),
                    help="the variant set against the base (default: dr2)")
    pw.add_argument("--effect", type=positive_float, metavar="X", help="the mean difference in final return to detect (default: none; required without --paper)")
    pw.add_argument("--paper", action="store_true",
                    help="instead: the seeds per arm the paper's own DR2-vs-base gaps (Tables 2-3) need at their stds")
    pw.add_argument("--out", metavar="DIR", help="with --paper: also write paper_power.csv here (default: print only)")
    spread = pw.add_mutually_exclusive_group()
    spread.add_argument("--sd", type=positive_float, metavar="S", help="sd of the per-seed differences (default: none; this or --spread-from)")
    spread.add_argument("--spread-from", nargs="+", metavar="RUNS",
                        help="measure that sd from finished base and variant runs (one agent and task; default: none)")
    pw.add_argument("--power", type=fraction, default=0.8, metavar="P", help="default: 0.8")

    m = sub.add_parser("summarize", help="collect run folders: eval_all.csv, final_scores.csv, learning_curve.png")
    m.add_argument("runs", help="folder holding run folders (any depth)")
    m.add_argument("--out", default=None, help="where to write (default: the runs folder)")
    m.add_argument("--title", default=None, help="the learning curve's title (default: none)")
    m.add_argument("--copy-runs", action="store_true",
                   help="first copy the finished runs' CSVs and configs (no checkpoints) to OUT/runs, and "
                        "summarize those copies: what to commit under data/results/")
    m.add_argument("--random-episodes", type=_positive, default=10,
                   help="episodes of the uniform-random policy drawn as the floor (default: 10)")
    return parser


def _train_config(args):
    from .config import TrainConfig, budget

    return TrainConfig(agent=args.agent, task=args.task, variant=_variant(args), seed=args.seed,
                       budget=args.budget or budget(), env_steps=args.env_steps, eval_every=args.eval_every,
                       checkpoint_every=args.checkpoint_every, eval_episodes=args.eval_episodes,
                       init_agent_steps=args.init_agent_steps,
                       batch_size=args.batch_size, agent_args=parse_pairs(args.set, "--set"),
                       dr2_args=parse_pairs(args.dr2_set, "--dr2-set"), threads=args.threads,
                       render_shadow_size=args.render_shadow_size, device=args.device)


def cmd_train(args) -> int:
    from .api import default_out
    from .loop import train_loop
    from .resolve import check_config

    cfg = check_config(_train_config(args))
    out = args.out or str(default_out(cfg))
    train_loop(cfg, out, progress=not args.no_progress, tensorboard=args.tensorboard)
    print(f"done: {out}/eval.csv")
    return 0


def cmd_agents(_args) -> int:
    from .agents import AGENTS, VARIANT_HELP

    for name, spec in AGENTS.items():
        print(f"{name:<20} [{spec.kind}] {spec.description}")
    print("\nvariants (any agent): ")
    for variant, text in VARIANT_HELP.items():
        print(f"  {variant:<12} {text}")
    return 0


def cmd_tasks(_args) -> int:
    from .atari import ATARI_GAMES, FRAME_SKIP
    from .envs import TASKS
    from .lab import CONFOUNDER_KINDS, FORMS

    print("DMC (continuous actions; env steps = agent steps x action repeat):")
    for name, (_domain, _task, repeat) in TASKS.items():
        print(f"  {name:<20} action repeat {repeat}  ({1000 // repeat} agent steps per 1000-env-step episode)")
    print(f"\nAtari-100k (discrete actions; frame skip {FRAME_SKIP}: env steps are frames, Atari-100k = "
          f"100k agent steps = {100_000 * FRAME_SKIP} env steps; episodes capped at 108k frames):")
    for i in range(0, len(ATARI_GAMES), 6):
        print("  " + "  ".join(f"{g:<15}" for g in ATARI_GAMES[i:i + 6]).rstrip())
    print(f"\nConfounder lab (DMC from state vectors, agent sac; dr2_lite/lab.py): {FORMS}")
    for kind, text in CONFOUNDER_KINDS.items():
        print(f"  {kind:<9} {text}")
    return 0


def cmd_demo(args) -> int:
    from .config import budget
    from .experiments import demo

    from .experiments import LAB_TASK

    demo(budget=args.budget or budget(default="small"), seeds=args.seeds, out=Path(args.out),
         task=args.task or LAB_TASK)
    return 0


def cmd_summarize(args) -> int:
    from .experiments import collect_runs, summarize

    out = Path(args.out or args.runs)
    runs = Path(args.runs)
    if args.copy_runs:
        copied = collect_runs(runs, out / "runs")
        print(f"copied {len(copied)} finished run(s) to {out / 'runs'}")
        runs = out / "runs"
    summarize(runs, out, title=args.title, random_episodes=args.random_episodes)
    print(f"wrote {out}/eval_all.csv, final_scores.csv, wall_time.csv, random_policy.csv, learning_curve.png")
    return 0


def cmd_lab_report(args) -> int:
    from .lab_analysis import lab_report

    lab_report(args.runs, args.out, reps=args.reps, seed=args.seed)
    print(f"wrote {args.out}/final_returns.csv, iqm.csv and the lab figures")
    return 0


def cmd_evaluate(args) -> int:
    from .generalization import DISTRACTION_FILE, evaluate_distracted
    from .results import run_dirs

    runs = run_dirs(args.runs)
    if not runs:
        raise FileNotFoundError(f"no run folder under {', '.join(args.runs)}")
    names = args.distraction.split(",")
    done = 0
    for run in runs:
        try:
            rows = evaluate_distracted(run, names, episodes=args.episodes, seed=args.seed,
                                       progress=not args.no_progress)
        except (ValueError, FileNotFoundError) as err:
            if len(runs) == 1:
                raise
            print(f"skipped: {err}", file=sys.stderr)  # a tree may hold Atari runs, or runs without weights
            continue
        done += 1
        cells = ", ".join(f"{d} {r:.1f}" for d, r in zip(rows["distraction"], rows["episode_return"]))
        print(f"{run}: {cells} (mean of {args.episodes} episodes at {int(rows['env_step'].iloc[0]):,} env "
              f"steps) -> {DISTRACTION_FILE}")
    if not done:
        raise ValueError(f"none of the {len(runs)} runs could be evaluated (each skipped line above says why)")
    return 0


def cmd_compare(args) -> int:
    from . import compare, plans

    if args.plan:
        if args.runs:
            raise ValueError("--plan reads the plan's own run folders: give no RUNS with it")
        print(plans.analyse_plan(args.plan, out=args.out))
        return 0
    if not args.runs:
        raise ValueError("give run folders to compare, or --plan PLAN.json")
    table = compare.compare(compare.run_scores(args.runs, args.metric), effect=args.effect, power=args.power)
    text = compare.reading(table, args.metric, args.power)
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        table.to_csv(out / "comparison.csv", index=False)
        (out / "reading.txt").write_text(text + "\n")
        print(f"wrote {out}/comparison.csv, reading.txt")
    return 0


def cmd_power(args) -> int:
    from . import power
    from .runfolder import cpu_name

    if args.paper:
        table = power.paper_power_table(args.power)
        print(power.paper_power_reading(table, args.power))
        if args.out:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            table.to_csv(Path(args.out) / "paper_power.csv", index=False)
            print(f"wrote {args.out}/paper_power.csv")
        return 0
    if args.effect is None or (args.sd is None and args.spread_from is None):
        raise ValueError("power needs --effect and one of --sd or --spread-from (or --paper)")
    if args.sd is not None:
        sd, where = args.sd, "given"
    else:
        sd, pairs = power.spread_from(args.spread_from, args.variant)
        where = f"measured over {pairs} paired seeds in {', '.join(args.spread_from)}"
        if pairs < 5:
            where += " (a spread from so few pairs is itself uncertain: plan a margin)"
    print(f"sd of the per-seed differences: {sd:.3g} ({where})")
    print(power.plan_comparison(args.agent, args.task, args.budget, args.effect, sd, other=args.variant,
                                power=args.power, cpu=cpu_name()))
    return 0


def cmd_report(args) -> int:
    from .report import main as report_main

    return report_main(args)


def cmd_bench(args) -> int:
    from .bench import main as bench_main

    return bench_main(args)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        from .version import __version__
        print(__version__)
        return 0
    if args.command is None:  # as git and pip do: a usage line, exit status 2
        parser.print_usage(sys.stderr)
        print("dr2_lite: error: a command is required (see --help)", file=sys.stderr)
        return 2
    from .agents import UnknownAgentError
    from .checkpoint import CheckpointError
    from .config import ConfigError
    from .envs import UnknownTaskError
    from .gl import RenderBackendError
    from .identity import RunConflict
    from .loop import TrainingDiverged

    handlers = {"train": cmd_train, "agents": cmd_agents, "tasks": cmd_tasks, "demo": cmd_demo,
                "summarize": cmd_summarize, "bench": cmd_bench, "evaluate": cmd_evaluate,
                "report": cmd_report, "lab-report": cmd_lab_report, "compare": cmd_compare, "power": cmd_power}
    from .sweep_cli import main_status, main_sweep
    handlers.update({"sweep": main_sweep, "sweep-status": main_status})
    try:
        return handlers[args.command](args)
    except (ConfigError, UnknownAgentError, UnknownTaskError, RunConflict, CheckpointError,
            TrainingDiverged, RenderBackendError, ValueError, FileNotFoundError) as err:
        print(f"dr2_lite: error: {err}", file=sys.stderr)
        return 1
    except OSError as err:
        print(f"dr2_lite: error: {_os_error(err)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("dr2_lite: interrupted; rerun the same command to resume (from the last checkpoint, or from the "
              "start if none had been written yet)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
