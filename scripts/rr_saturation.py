"""Why DR2's RR term does nothing on ``plastic`` (issue 54): the uncentred cross-correlation of Eq. (2) saturates.

    python scripts/rr_saturation.py [--updates 400] [--every 50]

Eq. (2) divides each dimension by its batch norm without subtracting its batch mean (``center=False``, the
paper's formula). When the representation's batch mean grows large against its spread over the batch, every
column of ``z`` points along the same all-ones-like direction, so every ``|C_ij|`` goes to 1 and the gradient of
``C_ij`` (a cosine near 1, flat there) goes to 0: the RR term can no longer push the dimensions apart.

Part 1, from scratch (seconds per arm): Frostbite seed 1, each agent + DR2 built fresh (torch seed 1), its replay
filled with the training loop's 1600 random warm-up agent steps, then ``--updates`` updates of batch 32. Every
``--every`` updates, on one fixed batch of un-augmented observations: the mean ``|C_ij|`` (i != j) of
``C(z, z)`` uncentred (what the loss sees) and centred (Pearson), and ``||mean_b h|| / ||std_b h||`` of the
encoder's output (how far its batch mean dominates its spread). Arms: ``drq_eps`` (the parent), ``plastic``,
``plastic`` with SAM off (``sam_rho`` 1e-9).

Part 2, over whole ``small`` runs, from their ``train.csv``: the logged mean ``|C_ij|`` of the RR loss's own
``C`` (online vs target projector), the RR term's gradient share at the representation (``grad_rr_share``; the
relative beta aims at ``rr_share`` 0.03) and ``beta_rr`` where the run logged them; over each fifth of the
run's agent steps, medians (``train.csv`` has one row per episode), with the share of rows whose
``grad_rr_share`` is over 10x the aim and the largest ``beta_rr``. Runs: the committed ``drq_eps`` + DR2 run of
Frostbite seed 1, the grid's ``drm`` + DR2 and ``plastic`` + DR2 runs, and the diagnosis runs of ``plastic`` +
DR2 with the loss's C centred (``--dr2-set center=true``, ``rr_saturation/runs/``). Part 1 is one game and one
seed from scratch: a diagnosis of a mechanism, not a comparison of methods. Written to
``rr_saturation/reading.txt`` and ``rr_saturation/offdiag.png`` under ``data/results/plugin_bases_small/``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dr2_lite.agents import agent_spec, make_agent  # noqa: E402
from dr2_lite.analysis import fill_replay  # noqa: E402
from dr2_lite.dr2_config import DR2Config  # noqa: E402
from dr2_lite.envs import make_env  # noqa: E402
from dr2_lite.loop import make_replay  # noqa: E402
from dr2_lite.redundancy import cross_correlation, mean_abs_offdiag  # noqa: E402
from dr2_lite.results import agent_step_parts, read_csv  # noqa: E402
from dr2_lite.runfolder import cpu_name  # noqa: E402

OUT = ROOT / "data" / "results" / "plugin_bases_small" / "rr_saturation"
GAME, SEED, WARMUP, BATCH = "Frostbite", 1, 1600, 32
#: label -> (agent, agent-config overrides)
ARMS = {"drq_eps + DR2": ("drq_eps", {}), "plastic + DR2": ("plastic", {}),
        "plastic + DR2, SAM off (rho 1e-9)": ("plastic", {"sam_rho": 1e-9})}
#: label -> glob of train.csv files under data/results/ (part 2)
RUNS = {"drq_eps + DR2": "atari_base_choice/runs/drq_eps-dr2/Frostbite/seed1/train.csv",
        "drm + DR2": "plugin_bases_small/runs/*/drm-dr2/*/seed*/train.csv",
        "plastic + DR2": "plugin_bases_small/runs/*/plastic-dr2/*/seed*/train.csv",
        # a diagnosis outside the grid's plan: the loss's C centred (--dr2-set center=true), so it logs the centred C
        "plastic + DR2, centred C": "plugin_bases_small/rr_saturation/runs/*/plastic-dr2/*/seed*/train.csv"}
PARTS = 5  # part 2 reads each run in fifths of its agent steps
RR_SHARE = DR2Config().rr_share
NAMES = {"rr_mean_abs_offdiag": "mean |C_ij|", "grad_rr_share": "grad_rr_share", "beta_rr": "beta_rr",
         "over": f"rows with grad_rr_share > {10 * RR_SHARE:g}", "beta_max": "beta_rr max"}


def probe(agent, obs: torch.Tensor) -> dict:
    """The saturation readings on one fixed batch ``obs: (B, k*C, H, W)`` (module docstring)."""
    with torch.no_grad():
        h = agent.encoder(obs)
        z = agent.dr2.projector(h)
        return {"offdiag": float(mean_abs_offdiag(cross_correlation(z, z))),
                "offdiag_centred": float(mean_abs_offdiag(cross_correlation(z, z, center=True))),
                "mean_over_spread": float(h.mean(0).norm() / h.std(0).norm())}


def from_scratch(name: str, overrides: dict, updates: int, every: int) -> list[dict]:
    """Part 1 for one arm: the probe readings at update 0, ``every``, ..., ``updates``."""
    torch.manual_seed(SEED)
    env = make_env(GAME, seed=SEED)
    cfg = agent_spec(name).config()
    for field, value in overrides.items():
        setattr(cfg, field, value)
    agent = make_agent(name, env, "dr2", agent_cfg=cfg)
    replay = make_replay(env, agent, WARMUP + 10, total_agent_steps=WARMUP, seed=SEED)
    fill_replay(agent, env, replay, WARMUP, np.random.default_rng(SEED))
    obs = agent.sample(replay, BATCH)["obs"]
    rows = [{"update": 0, **probe(agent, obs)}]
    for u in range(1, updates + 1):
        agent.update_once(replay, BATCH, None)
        if u % every == 0:
            rows.append({"update": u, **probe(agent, obs)})
    return rows


def whole_runs() -> dict[str, list[str]]:
    """Part 2: label (with the run's seed) -> one line per bin."""
    out = {}
    for label, pattern in RUNS.items():
        for path in sorted((ROOT / "data" / "results").glob(pattern)):
            t = read_csv(path)
            t = t[t["updates"] > 0]
            last = int(t["agent_step"].max()) + 1
            bins = t.groupby(agent_step_parts(t, PARTS))
            cols = [c for c in ("rr_mean_abs_offdiag", "grad_rr_share", "beta_rr") if c in t]  # older runs: fewer
            med = bins[cols].median()
            if "grad_rr_share" in t:  # how often RR's gradient is over 10x the share the relative beta aims at
                med["over"] = bins["grad_rr_share"].apply(lambda s: float((s > 10 * RR_SHARE).mean()))
                med["beta_max"] = bins["beta_rr"].max()
            fmt = {c: ".5f" if c == "rr_mean_abs_offdiag" else ".3g" for c in med.columns}
            out[f"{label}, {t['task'].iloc[0]} seed {t['seed'].iloc[0]}"] = [
                f"  agent steps {int(b) * last // PARTS}-{(int(b) + 1) * last // PARTS}: "
                + ", ".join(f"{NAMES[c]} {r[c]:{fmt[c]}}" for c in med.columns) for b, r in med.iterrows()]
    return out


def plot(curves: dict[str, list[dict]], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for label, rows in curves.items():
        u = [r["update"] for r in rows]
        line, = axes[0].plot(u, [r["offdiag"] for r in rows], label=f"{label}, uncentred")
        axes[0].plot(u, [r["offdiag_centred"] for r in rows], ls="--", color=line.get_color(),
                     label=f"{label}, centred")
        axes[1].plot(u, [r["mean_over_spread"] for r in rows], label=label)
    axes[0].set(xlabel="update", ylabel="mean |C_ij|, i != j", title=f"{GAME} seed {SEED}: DR2's C(z, z)")
    axes[1].set(xlabel="update", ylabel="||batch mean of h|| / ||batch std of h||", title="the encoder's output")
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=400)
    parser.add_argument("--every", type=int, default=50)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    curves = {label: from_scratch(name, overrides, args.updates, args.every)
              for label, (name, overrides) in ARMS.items()}
    lines = [f"rr_saturation, part 1: {GAME} seed {SEED} from scratch, {WARMUP} random warm-up agent steps, "
             f"{args.updates} updates of batch {BATCH}; on one fixed batch: mean |C_ij| of C(z, z) uncentred "
             f"(the loss's) / centred, ||mean h|| / ||std h||; CPU {cpu_name()}"]
    for label, rows in curves.items():
        lines.append(label)
        lines += [f"  update {r['update']}: uncentred {r['offdiag']:.4f}, centred {r['offdiag_centred']:.4f}, "
                  f"mean/spread {r['mean_over_spread']:.2f}" for r in rows]
    lines.append("part 2: whole small runs (train.csv), medians over each fifth of the run's agent steps")
    for label, rows in whole_runs().items():
        lines += [label, *rows]
    lines.append("Part 1 one game and seed, part 2 the runs in: a diagnosis of a mechanism, not a comparison of "
                 "methods.")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "reading.txt").write_text("\n".join(lines) + "\n")
    plot(curves, OUT / "offdiag.png")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
