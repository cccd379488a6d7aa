"""Issue 55 item 3's readings (``data/results/relative_beta_small/README.md``, written before any run).

    python scripts/relative_beta_report.py --collect   # first copy the finished runs of runs/relative_beta/ in
    python scripts/relative_beta_report.py             # then (or later, from the committed copies) the readings

Step 0 (calibration): ``calibration/reading.txt``, the median gradient share of ``beta * L_RR`` at ``h``
(``results.grad_share``) of the ``sac`` and the ``drq_eps`` calibration runs at the absolute default
``beta_rr``, and ``rr_share`` := the ``sac`` median to one significant figure; ``calibration/grad_share.png``,
both runs' share and cosine over training (``plots.grad_shares``). A step whose runs are not in is named and
skipped.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dr2_lite.experiments import collect_runs  # noqa: E402
from dr2_lite.results import grad_share, one_significant_figure, read_json, run_finished  # noqa: E402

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


def calibration_figure(folder: Path):
    """``plots.grad_shares`` of the calibration runs (issue 55 item 1's plot: each base's RR gradient share
    at ``h`` and its cosine with the rest, over training)."""
    import matplotlib

    matplotlib.use("Agg")
    from dr2_lite.plots import grad_shares
    from dr2_lite.results import read_csv

    return grad_shares({f"{base}: {what}": read_csv(folder / base / "train.csv")
                        for base, what in CALIBRATION.items()})[0]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--collect", action="store_true", help="copy finished runs of runs/relative_beta/ in first")
    args = parser.parse_args(argv)
    if args.collect and SWEEPS.is_dir():
        for copy in collect_runs(SWEEPS, OUT):
            print(f"collected {copy.relative_to(ROOT)}")
    text = calibration_reading(OUT / "calibration")
    if text is not None:
        (OUT / "calibration" / "reading.txt").write_text(text + "\n")
        print(text)
        calibration_figure(OUT / "calibration").savefig(OUT / "calibration" / "grad_share.png", dpi=110,
                                                        bbox_inches="tight")
    return 0


if __name__ == "__main__":
    sys.exit(main())
