"""Issue 55 item 3's readings (``data/results/relative_beta_small/README.md``, written before any run).

    python scripts/relative_beta_report.py --collect   # first copy the finished runs of runs/relative_beta/ in
                                                       # (runs/relative_beta/<base>[-<part>]/ -> <base>/ here)
    python scripts/relative_beta_report.py             # then (or later, from the committed copies) the readings

Step 0 (calibration): ``calibration/reading.txt``, the median gradient share of ``beta * L_RR`` at ``h``
(``results.grad_share``) of the ``sac`` and the ``drq_eps`` calibration runs at the absolute default
``beta_rr``, and ``rr_share`` := the ``sac`` median to one significant figure; ``calibration/grad_share.png``,
both runs' share and cosine over training (``plots.grad_shares``).

Step 1 (the grid): ``reading.txt``, the relative-beta runs (``drq_eps/``, ``sac/`` here) against the committed
absolute-beta DR2 runs and bases, paired by (game, seed) in HNS on Atari and by seed on DMC
(``stats.paired_comparison``); each relative run's realised gradient share (it should sit near
``rr_share``); the held-action share at the final evaluation beside the absolute runs'; and the README's
decision rule, applied only once every pair of the grid is in (until then: how many are in).
``grad_share_relative.png``: seed 1's relative runs over training. A step whose runs are not in is named
and skipped.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dr2_lite import stats  # noqa: E402
from dr2_lite.compare import run_scores  # noqa: E402
from dr2_lite.experiments import collect_runs  # noqa: E402
from dr2_lite.results import (grad_share, normalized_score, one_significant_figure, read_csv, read_json,  # noqa: E402
                              run_finished)

OUT = ROOT / "data" / "results" / "relative_beta_small"
SWEEPS = ROOT / "runs" / "relative_beta"
CALIBRATION = {"sac": "sac + DR2 on cartpole_swingup (pixels), 12k env steps",
               "drq_eps": "drq_eps + DR2 on RoadRunner, 20k frames"}


def calibration_reading(folder: Path) -> str | None:
    """Step 0's reading from ``folder/<base>/`` (the two calibration runs), or None until both are in."""
    runs = {base: folder / base for base in CALIBRATION}
    missing = [base for base, d in runs.items() if not run_finished(d)]
    if missing:
        print(f"calibration: {', '.join(missing)} not finished; skipped", file=sys.stderr)
        return None
    shares = {base: grad_share(d) for base, d in runs.items()}
    lines = ["Step 0: the RR term's gradient share at h, beta * |grad L_RR| / |grad of the rest|, per logged row "
             "(an episode's or a life's mean over its updates)"]
    for base, s in shares.items():
        cpu = read_json(runs[base] / "status.json", default={}).get("provenance", {}).get("cpu", "?")
        lines.append(f"  {base} ({CALIBRATION[base]}; beta_rr {s['beta_median']:g}, {cpu}): median {s['median']:.3g} "
                     f"(quartiles {s['q25']:.3g}-{s['q75']:.3g}, {s['rows']} rows); median cosine with the rest "
                     f"{s['cos_median']:+.2f}")
    rr_share = one_significant_figure(shares["sac"]["median"])
    factor = shares["drq_eps"]["median"] / shares["sac"]["median"]
    lines.append(f"  rr_share := {rr_share:g} (the sac median to one significant figure)")
    lines.append(f"  at the same absolute beta the RR term reaches drq_eps's h {factor:.3g}x as strongly as sac's: "
                 + ("the absolute beta over-weights RR there" if factor > 1 else "the absolute beta under-weights RR there"))
    return "\n".join(lines)


#: Step 1's grid (README): per base, the committed absolute-beta arm (DR2 and base runs), the tasks and the seeds.
GRID = {"drq_eps": {"absolute": ROOT / "data" / "results" / "atari_base_choice" / "runs",
                    "tasks": ("Alien", "Frostbite", "KungFuMaster", "MsPacman", "RoadRunner"), "unit": "HNS"},
        "sac": {"absolute": ROOT / "data" / "results" / "bf16_decision" / "runs" / "amd-epyc-avx2-avx512f-avx512-bf16" / "fp32",
                "tasks": ("cartpole_swingup",), "unit": "return"}}
SEEDS = (1, 2)
HELD = 0.99  # a greedy policy holding one action on at least this share of its evaluation steps has collapsed


def _arm_scores(paths, agent: str, unit: str) -> dict:
    """``{arm: {(task, seed): (score, cpu, run_dir)}}`` for the base, absolute-DR2 and relative-DR2 runs of ``agent``
    under ``paths`` (finished runs only; Atari scores in HNS)."""
    try:
        scores = run_scores(paths)
    except FileNotFoundError:
        return {}
    scores = scores[scores["agent"] == agent]
    if unit == "HNS":
        scores = scores.assign(score=normalized_score(scores["score"], scores["task"]))
    arms = {}
    for r in scores.itertuples(index=False):
        arm = ("base" if r.variant == "base" else "relative" if "beta_mode=relative" in r.method
               else "absolute" if r.method == f"{agent}+dr2" else None)
        if arm:
            arms.setdefault(arm, {})[(r.task, int(r.seed))] = (float(r.score), r.cpu, r.run_dir)
    return arms


def _final_held_share(run_dir) -> float:
    evals = read_csv(Path(run_dir) / "eval.csv")
    return float(evals["top_action_share"].iloc[-1]) if "top_action_share" in evals.columns else float("nan")


def _difference(rel: dict, other: dict, keys, fmt: str, what: str) -> tuple[str, float | None]:
    """One line for relative minus ``other`` over the pairs both hold, and the mean difference (None if none)."""
    pairs = [k for k in keys if k in rel and k in other]
    if not pairs:
        return f"  relative - {what}: no pair in yet", None
    if len(pairs) == 1:
        (t, s), = pairs
        d = rel[(t, s)][0] - other[(t, s)][0]
        return f"  relative - {what}: {d:{fmt}} on {t} seed {s} alone: one pair, no interval", d
    c = stats.paired_comparison({f"{t}:{s}": other[(t, s)][0] for t, s in pairs},
                                {f"{t}:{s}": rel[(t, s)][0] for t, s in pairs}, reps=2000)
    return (f"  relative - {what}: {c.line(fmt, 'pairs')}; "
            + c.verdict("the relative beta", "pairs").replace("its base", f"the {what}")), c.mean


def grid_reading(folder: Path, grid: dict | None = None, seeds=SEEDS) -> str | None:
    """Step 1's reading from the relative runs under ``folder/<base>/``, or None while none has finished."""
    grid = GRID if grid is None else grid
    lines, means, complete, any_done = [], {}, True, False
    for agent, spec in grid.items():
        rel = _arm_scores(folder / agent, agent, spec["unit"]).get("relative", {})
        committed = _arm_scores(spec["absolute"], agent, spec["unit"])
        keys = [(t, s) for t in spec["tasks"] for s in seeds]
        done = [k for k in keys if k in rel]
        complete &= len(done) == len(keys)
        any_done |= bool(done)
        lines.append(f"{agent} ({', '.join(spec['tasks'])}; {spec['unit']}, final evaluation): {len(done)} of "
                     f"{len(keys)} relative runs in")
        if not done:
            continue
        fmt = "+.3f" if spec["unit"] == "HNS" else "+.1f"
        for arm, what in (("absolute", "absolute-beta DR2"), ("base", "base")):
            line, mean = _difference(rel, committed.get(arm, {}), keys, fmt, what)
            lines.append(line)
            means[(agent, arm)] = mean
        cpus = {rel[k][1] for k in done}, {committed["absolute"][k][1] for k in done if k in committed.get("absolute", {})}
        if cpus[0] != cpus[1]:
            lines.append(f"  CPUs: relative arm {', '.join(sorted(cpus[0]))}; absolute arm {', '.join(sorted(cpus[1]))} "
                         "(returns, not timings, are compared; float rounding differs between kinds)")
        held_arms = (("relative", rel), ("absolute", committed.get("absolute", {})))
        held = {k: {arm: _final_held_share(arms[k][2]) for arm, arms in held_arms if k in arms}
                for k in done} if spec["unit"] == "HNS" else {}
        for t, s in done:
            share = grad_share(rel[(t, s)][2]) or {}
            ab = committed.get("absolute", {}).get((t, s))
            text = (f"    {t} seed {s}: {spec['unit']} relative {rel[(t, s)][0]:.4g}"
                    + (f", absolute {ab[0]:.4g}" if ab else "")
                    + f"; realised RR gradient share median {share.get('median', float('nan')):.3g}")
            if spec["unit"] == "HNS":
                text += "; held-action share at the end " + ", ".join(f"{a} {h:.3f}" for a, h in held[(t, s)].items())
            lines.append(text)
        if spec["unit"] == "HNS":
            collapsed = {arm: sum(h.get(arm, float("nan")) >= HELD for h in held.values()) for arm, _ in held_arms}
            lines.append(f"  greedy policy holding one action on >= {HELD:.0%} of steps at the end: relative "
                         f"{collapsed['relative']} of {len(done)}, absolute {collapsed['absolute']} of the same pairs")
    if not any_done:
        return None
    if not complete:
        lines.append("Decision (README): pending until every pair of the grid is in.")
    else:
        atari, dmc = means.get(("drq_eps", "absolute")), means.get(("sac", "absolute"))
        if atari is None or dmc is None:
            lines.append("Decision (README): needs relative - absolute on both drq_eps and sac; not applied.")
        else:
            adopt = atari >= 0 and dmc >= 0
            lines.append(f"Decision (README): Atari mean paired HNS relative - absolute {atari:+.3f}, DMC {dmc:+.1f}: "
                         + ("both >= 0, so beta_mode=relative becomes the default" if adopt
                            else "not both >= 0, so the absolute default stays")
                         + ". Two DMC seeds cannot exclude a harm the size of their spread.")
    return "\n".join(lines)


def grid_figure(folder: Path):
    """``plots.grad_shares`` of seed 1's finished relative runs (one line per base and task)."""
    import matplotlib

    matplotlib.use("Agg")
    from dr2_lite.plots import grad_shares

    logs = {}
    for agent, spec in GRID.items():
        for task in spec["tasks"]:
            run = folder / agent / f"{agent}-dr2" / task / "seed1"
            if run_finished(run):
                logs[f"{agent} {task}"] = read_csv(run / "train.csv")
    return grad_shares(logs)[0] if logs else None


def calibration_figure(folder: Path):
    """``plots.grad_shares`` of the calibration runs (issue 55 item 1's plot: each base's RR gradient share
    at ``h`` and its cosine with the rest, over training)."""
    import matplotlib

    matplotlib.use("Agg")
    from dr2_lite.plots import grad_shares

    return grad_shares({f"{base}: {what}": read_csv(folder / base / "train.csv")
                        for base, what in CALIBRATION.items()})[0]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--collect", action="store_true", help="copy finished runs of runs/relative_beta/ in first")
    args = parser.parse_args(argv)
    if args.collect and SWEEPS.is_dir():
        for sweep in sorted(p for p in SWEEPS.iterdir() if p.is_dir()):
            # runs/relative_beta/<base>[-<part>]/ -> <base>/ here (a grid split over sweeps lands in one place)
            for copy in collect_runs(sweep, OUT / sweep.name.split("-")[0]):
                print(f"collected {copy.relative_to(ROOT)}")
    text = calibration_reading(OUT / "calibration")
    if text is not None:
        (OUT / "calibration" / "reading.txt").write_text(text + "\n")
        print(text)
        calibration_figure(OUT / "calibration").savefig(OUT / "calibration" / "grad_share.png", dpi=110,
                                                        bbox_inches="tight")
    text = grid_reading(OUT)
    if text is not None:
        (OUT / "reading.txt").write_text(text + "\n")
        print(text)
        fig = grid_figure(OUT)
        if fig is not None:
            fig.savefig(OUT / "grad_share_relative.png", dpi=110, bbox_inches="tight")
    else:
        print("step 1: no relative run finished yet; skipped", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
