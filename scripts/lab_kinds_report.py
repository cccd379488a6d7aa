"""Issue 50 item 4's readings from ``data/results/lab_kinds_small/runs/`` (the committed copies of the
sweeps in its README): one ``lab-report`` folder per comparison, and the mask learning rates paired by seed.

    python scripts/lab_kinds_report.py --collect   # first copy the finished runs of runs/lab_kinds/ in
    python scripts/lab_kinds_report.py             # then (or later, from the committed copies) the readings

Each block is written only where its main runs are in (a block still running is named and skipped); the
runs it reads beside them (ablations, oracle) are used where they are in, and the missing ones named.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dr2_lite import stats  # noqa: E402
from dr2_lite.experiments import collect_runs  # noqa: E402
from dr2_lite.lab_analysis import final_returns, lab_report, mask_weight_ratios, reading_from_folder  # noqa: E402
from dr2_lite.results import run_dirs  # noqa: E402

OUT = ROOT / "data" / "results" / "lab_kinds_small"
RUNS = OUT / "runs"
SWEEPS = ROOT / "runs" / "lab_kinds"


def bases(block: str) -> list[Path]:
    """The base runs of a base/dr2 block (the reference of the mask-site and learning-rate blocks)."""
    return sorted((RUNS / block).glob("seeds*/sac-base"))


REPORTS = {  # folder: the run trees it reads
    "new": lambda: [RUNS / "new", RUNS / "new_ablations", RUNS / "oracle"],
    "current": lambda: [RUNS / "current", RUNS / "current_ablations", RUNS / "oracle"],
    "mask_pinned": lambda: [RUNS / "mask_pinned", *bases("new")],
    "mask_lr_0.01_new": lambda: [RUNS / "mask_lr_0.01" / "new", *bases("new")],
    "mask_lr_0.01_current": lambda: [RUNS / "mask_lr_0.01" / "current", *bases("current")],
}


def present(trees) -> bool:
    return all(t.exists() and run_dirs(t) for t in trees)


def dr2_runs(tree: Path) -> list[Path]:
    return [d for d in run_dirs(tree) if "sac-dr2" in d.parts]


def lr_lines(task_block: str, lr_block: Path) -> list[str]:
    """dr2 at mask_lr 0.01 minus dr2 at the default 1e-3, paired by seed: returns and weight ratios."""
    default, fast = RUNS / task_block, lr_block
    if not (present([default]) and present([fast])):
        return [f"{task_block}: mask_lr 0.01 or 1e-3 runs not in yet"]
    lines = [f"{task_block}: dr2 with mask_lr 0.01 minus dr2 with mask_lr 1e-3, paired by seed (95 % t interval)"]
    a, b = final_returns(*dr2_runs(default)), final_returns(*dr2_runs(fast))
    for column, name in (("train_return", "training"), ("eval_return", "shifted evaluation")):
        try:
            c = stats.paired_comparison(dict(zip(a["seed"], a[column])), dict(zip(b["seed"], b[column])))
            lines.append(f"  return, {name}: {c.line('+.0f')}")
        except stats.PairingError as err:
            lines.append(f"  return, {name}: {err}")
    ra = pd.concat([mask_weight_ratios(d) for d in dr2_runs(default)])
    rb = pd.concat([mask_weight_ratios(d) for d in dr2_runs(fast)])
    for kind in [k for k in dict.fromkeys(ra["kind"]) if k != "state"]:
        x = ra[ra["kind"] == kind].set_index("seed")["ratio"].to_dict()
        y = rb[rb["kind"] == kind].set_index("seed")["ratio"].to_dict()
        try:
            c = stats.paired_comparison(x, y)
            lines.append(f"  weight ratio {kind}/state: 1e-3 {pd.Series(x).mean():.3f}, 0.01 {pd.Series(y).mean():.3f}; "
                         f"difference {c.line('+.3f')}")
        except stats.PairingError as err:
            lines.append(f"  weight ratio {kind}/state: {err}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--collect", action="store_true", help="copy the finished runs of runs/lab_kinds/ in first")
    args = parser.parse_args()
    if args.collect:
        for sweep in sorted(p for p in SWEEPS.rglob("sweep.json")):
            folder = sweep.parent
            collect_runs(folder, RUNS / folder.relative_to(SWEEPS))
    for name, trees in REPORTS.items():
        first, *rest = trees()
        if not present([first]):
            print(f"{name}: its runs ({first.relative_to(OUT)}) are not in yet; skipped")
            continue
        missing = [t for t in rest if not present([t])]
        trees = [first, *(t for t in rest if t not in missing)]
        if missing:
            print(f"{name}: without {', '.join(str(t.relative_to(OUT)) for t in missing)} (not in yet)")
        print(f"== {name}")
        lab_report(trees, OUT / name)
        (OUT / name / "reading.txt").write_text(reading_from_folder(OUT / name) + "\n")
    lines = lr_lines("new", RUNS / "mask_lr_0.01" / "new") + lr_lines("current", RUNS / "mask_lr_0.01" / "current")
    (OUT / "mask_lr.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
