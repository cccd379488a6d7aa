"""Issue 27, item 1: decide bf16 convs by learning, on one machine kind.

    .venv/bin/python scripts/bf16_decision.py train [--seeds 1-3] [--out DIR]
    .venv/bin/python scripts/bf16_decision.py collect [--out DIR] [--dest data/results/bf16_decision]

``train`` runs `sac` and `sac --dr2` on cartpole_swingup at `small`, in fp32 (``DIR/fp32``) and with
``--set bf16_convs=true`` (``DIR/bf16``), seed by seed (a seed's four runs finish before the next seed
starts, two one-thread runs at a time), through ``sweep``: rerun it and interrupted runs resume from their
checkpoints. ``DIR`` defaults to ``runs/bf16-decision/<this CPU>``, so runs from two CPU kinds never share
a folder; a folder holding a run begun on another CPU kind is refused.

``collect`` pairs every seed's bf16 run with its fp32 run, copies the finished runs (CSVs and configs) to
``DEST/runs/<cpu slug>/`` and writes to ``DEST``: ``final.csv`` (final return per variant, seed and
precision), ``paired.csv`` (bf16 - fp32 per seed, averaged over the seeds with a 95 % t interval: the final
return, the return at every evaluation, and for DR2 the signals bf16 could disturb, each a run's mean over
the second half of training: ``rr_loss``, ``meta_grad_norm``, ``mask_min``, ``mask_mean``, ``mask_max``),
``curves.png`` and ``reading.txt``, the verdict computed from those numbers. Only runs of one CPU kind are
pooled. Runs finished in earlier sessions are pooled from their committed copies: ``--out
DEST/runs/<cpu slug>`` (filled run by run as they finished, with :func:`dr2_lite.experiments.collect_runs`)
is read in place. bf16 may become a default only if, with at least 3 seeds of each variant, no interval of
the final returns and no DR2 signal's interval excludes 0 and at most one evaluation in ten does: "no
difference seen", which with 3 seeds is weak evidence of equality.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats as sps

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dr2_lite import results  # noqa: E402
from dr2_lite.sweep_grid import grown_seeds, parse_seeds  # noqa: E402
from dr2_lite.runfolder import cpu_name, cpu_slug  # noqa: E402

PRECISIONS = {"fp32": [], "bf16": ["--set", "bf16_convs=true"]}
SIGNALS = ["rr_loss", "meta_grad_norm", "mask_min", "mask_mean", "mask_max"]
MIN_SEEDS = 3


def sweep_commands(out: Path, seeds: list[int], budget: str = "small") -> list[list[str]]:
    """One ``sweep --wait`` per seed and precision, in the order they run.

    A sweep folder may only grow (``sweep._claim``): each command lists the seeds its folder already holds
    (an earlier ``train``) and every seed of this call up to its own, so seed 2 runs as ``--seeds 1,2``.
    """
    commands = []
    for i, seed in enumerate(seeds):
        for precision, extra in PRECISIONS.items():
            listed = grown_seeds(out / precision, seeds[:i + 1])
            commands.append([sys.executable, "-m", "dr2_lite", "sweep", "--out", str(out / precision), "--agents",
                             "sac", "--variants", "base,dr2", "--tasks", "cartpole_swingup", "--seeds",
                             ",".join(map(str, listed)), "--budget", budget, "--jobs", "2", "--threads-per-job",
                             "1", "--wait", *extra])
    return commands


def run_cpus(out: Path) -> dict[Path, set[str]]:
    """Each run folder under ``out`` with the CPU kinds it records (at its start and, once finished, its end)."""
    if not out.exists():
        return {}
    found = {}
    for run in results.run_dirs(out):
        kinds = set()
        for name in ("config.json", "status.json"):
            cpu = (results.read_json(run / name, {}, strict=False).get("provenance") or {}).get("cpu")
            kinds |= {cpu} if cpu else set()
        found[run] = kinds
    return found


def train(out: Path, seeds: list[int], budget: str) -> int:
    here = cpu_name()
    alien = {run: kinds for run, kinds in run_cpus(out).items() if kinds - {here}}
    if alien:
        listing = "\n".join(f"  {run}: {', '.join(sorted(kinds))}" for run, kinds in alien.items())
        raise SystemExit(f"{out} holds runs begun on another CPU kind than this one ({here}):\n{listing}\n"
                         "the comparison must come from one machine kind: use another --out")
    for cmd in sweep_commands(out, seeds, budget):
        print("+", " ".join(cmd[1:]), flush=True)
        code = subprocess.run(cmd, cwd=ROOT).returncode
        if code:
            return code
    return 0


def t_interval(values) -> tuple[float, float, float, int]:
    """(mean, low, high, n): a 95 % t interval of the mean (nan bounds with fewer than 2 values)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if len(v) < 2:
        return (float(v.mean()) if len(v) else np.nan), np.nan, np.nan, len(v)
    half = sps.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
    return float(v.mean()), float(v.mean() - half), float(v.mean() + half), len(v)


def load(out: Path) -> tuple[pd.DataFrame, pd.DataFrame, str]:
    """(eval rows, train rows) of the finished runs under ``out``, with ``precision``; and their one CPU kind."""
    kinds = set().union(*run_cpus(out).values()) if out.exists() else set()
    if len(kinds) > 1:
        raise SystemExit(f"{out} mixes CPU kinds ({', '.join(sorted(kinds))}): collect one kind's folder")
    evals, trains = [], []
    for precision in PRECISIONS:
        root = out / precision
        if not root.exists():
            continue
        evals.append(results.load_results(root).assign(precision=precision))
        trains.append(results.load_results(root, kind="train").assign(precision=precision))
    if not evals:
        raise SystemExit(f"no runs under {out}/fp32 or {out}/bf16: run `train` first")
    evals, trains = pd.concat(evals, ignore_index=True), pd.concat(trains, ignore_index=True)
    return evals[evals["finished"]], trains[trains["finished"]], (kinds.pop() if kinds else "unknown CPU")


def paired(evals: pd.DataFrame, trains: pd.DataFrame) -> pd.DataFrame:
    """bf16 - fp32 per seed, as mean and 95 % interval over the seeds that finished both."""
    rows = []

    def add(variant, quantity, env_step, wide):
        if {"fp32", "bf16"} <= set(wide.columns):
            diff = (wide["bf16"] - wide["fp32"]).dropna()
            mean, low, high, n = t_interval(diff)
            rows.append({"variant": variant, "quantity": quantity, "env_step": env_step, "mean_diff": mean,
                         "ci_low": low, "ci_high": high, "seeds": n, "fp32_mean": wide["fp32"].mean()})

    for variant, group in evals.groupby("variant"):
        last = group[group["env_step"] == group["env_step"].max()]
        add(variant, "final_return", int(last["env_step"].max()),
            last.pivot_table(index="seed", columns="precision", values="episode_return"))
        for step, at in group.groupby("env_step"):
            add(variant, "return", int(step), at.pivot_table(index="seed", columns="precision",
                                                             values="episode_return"))
    dr2 = trains[trains["variant"] == "dr2"]
    for signal in [s for s in SIGNALS if s in dr2.columns]:
        late = dr2[dr2["env_step"] > dr2["target_env_steps"] / 2]
        add("dr2", signal, None, late.pivot_table(index="seed", columns="precision", values=signal, aggfunc="mean"))
    return pd.DataFrame(rows)


def excludes_zero(row) -> bool:
    return bool(row["ci_low"] > 0 or row["ci_high"] < 0)


def _interval(row, fmt: str) -> str:
    if not np.isfinite(row["ci_low"]):
        return "(no interval from one seed)"
    return f"[{row['ci_low']:{fmt}}, {row['ci_high']:{fmt}}]"


def reading(table: pd.DataFrame, cpu: str) -> str:
    """The verdict, from the paired table alone."""
    lines = [f"bf16 convs against fp32, sac and sac --dr2, cartpole_swingup, on {cpu} (bf16 - fp32 per seed, "
             "mean and 95 % t interval over seeds)"]
    ok = True
    for variant, group in table.groupby("variant"):
        final = group[group["quantity"] == "final_return"].iloc[0]
        curve = group[group["quantity"] == "return"]
        off = sum(excludes_zero(r) for _, r in curve.iterrows() if r["seeds"] >= 2)
        lines.append(f"  {variant}: final return {final['mean_diff']:+.1f} {_interval(final, '+.1f')} "
                     f"over {final['seeds']} seed(s) (fp32 mean {final['fp32_mean']:.1f}); "
                     f"{off} of {len(curve)} evaluations with an interval that excludes 0")
        ok &= not excludes_zero(final) and off <= 0.1 * len(curve)
        for _, row in group[~group["quantity"].isin(["final_return", "return"])].iterrows():
            lines.append(f"    {row['quantity']:<15} {row['mean_diff']:+.4g} {_interval(row, '+.4g')} "
                         f"(fp32 mean {row['fp32_mean']:.4g})")
            ok &= not excludes_zero(row)
    seeds = table[table["quantity"] == "final_return"].set_index("variant")["seeds"]
    if len(seeds) < 2 or seeds.min() < MIN_SEEDS:
        have = ", ".join(f"{v} {n}" for v, n in seeds.items())
        lines.append(f"Verdict: keep bf16 opt-in: fewer than {MIN_SEEDS} paired seeds of each variant ({have}).")
    elif not ok:
        lines.append("Verdict: keep bf16 opt-in: bf16 departs from fp32 where an interval above excludes 0.")
    else:
        lines.append("Verdict: no difference seen within seed noise; bf16 convs may become the default on this "
                     "CPU kind (weak evidence of equality with this many seeds).")
    return "\n".join(lines)


def collect(out: Path, dest: Path) -> str:
    from dr2_lite import plots
    from dr2_lite.experiments import collect_runs

    evals, trains, cpu = load(out)
    table = paired(evals, trains)
    dest.mkdir(parents=True, exist_ok=True)
    collect_runs(out, dest / "runs" / cpu_slug(cpu))  # a no-op where ``out`` is those committed copies
    last = evals[evals["env_step"] == evals.groupby("variant")["env_step"].transform("max")]
    last[["variant", "precision", "seed", "env_step", "episode_return"]].sort_values(
        ["variant", "precision", "seed"]).to_csv(dest / "final.csv", index=False)
    table.to_csv(dest / "paired.csv", index=False)
    import matplotlib.pyplot as plt
    departing = [row["quantity"] for _, row in table.iterrows() if row["quantity"] in SIGNALS and excludes_zero(row)]
    fig, axes = plt.subplots(1, 2 + len(departing), figsize=(5.5 * (2 + len(departing)), 4))
    axes[1].sharey(axes[0])
    for ax, (variant, group) in zip(axes, evals.groupby("variant")):
        plots.learning_curves(group, hue="precision", ax=ax, show_seeds=True, title=f"sac {variant}: fp32 vs bf16")
    dr2 = trains[trains["variant"] == "dr2"]
    for ax, signal in zip(axes[2:], departing):  # where bf16 departs, the signal itself over training
        plots.learning_curves(dr2.assign(episode_return=dr2[signal]), hue="precision", ax=ax, show_seeds=True,
                              title=f"sac dr2: {signal} (its interval excludes 0)")
        ax.set_ylabel(f"{signal} (training episodes)")
    fig.savefig(dest / "curves.png", dpi=120, bbox_inches="tight")
    text = reading(table, cpu)
    (dest / "reading.txt").write_text(text + "\n")
    return text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("command", choices=["train", "collect"])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "bf16-decision" / cpu_slug(cpu_name()),
                        help="runs folder (default: runs/bf16-decision/<this CPU>)")
    parser.add_argument("--seeds", default="1-3", help="train: first-last (default: 1-3)")
    parser.add_argument("--budget", default="small", help="train: the budget (default: small; ci to try the script)")
    parser.add_argument("--dest", type=Path, default=ROOT / "data" / "results" / "bf16_decision")
    args = parser.parse_args(argv)
    if args.command == "train":
        return train(args.out, parse_seeds(args.seeds), args.budget)
    print(collect(args.out, args.dest))
    return 0


if __name__ == "__main__":
    sys.exit(main())
