"""What an Atari run's representation and Q-values look like at its last checkpoint (issue 21's review).

    .venv/bin/python scripts/atari_representation.py RUN [RUN ...] [--states 1000] [--seed 0] [--out CSV]

Every run of a game is shown the same ``--states`` observations, visited by the uniform-random policy
(actions drawn from ``--seed``) in the game's evaluation env, so that runs are compared on one set of
states and not each on the states its own policy visits. Per run, on the representation the Q-head reads
(DR2's mask applied): ``analysis.redundancy_stats`` (mean |correlation| between dimensions, effective
rank, constant dimensions) and the mean cosine between two states' features; on its Q-values
``analysis.q_spread`` (how much they move with the state and with the action). Writes one row per run
to ``--out`` and prints each DR2 run against the base of its game and seed. The runs need their
``checkpoint/`` (not committed under data/results): run it where the runs trained.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dr2_lite import analysis  # noqa: E402
from dr2_lite.envs import make_env  # noqa: E402
from dr2_lite.run_reader import load_run_agent  # noqa: E402


@torch.no_grad()
def features_and_q(agent, obs: np.ndarray, batch: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """The masked features ``(N, D)`` and the Q-values ``(N, A)`` of a discrete-action agent."""
    feats, qs = [], []
    for i in range(0, len(obs), batch):
        h = agent.masked(agent.encoder(torch.from_numpy(obs[i:i + batch])))
        feats.append(h.numpy())
        qs.append(agent.q_values(agent.head(h)).numpy())
    return np.concatenate(feats), np.concatenate(qs)


def mean_pair_cosine(z: np.ndarray) -> float:
    """The mean cosine between the features of two distinct states (1.0: every state looks the same)."""
    unit = z / np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-12)
    cos = unit @ unit.T
    n = len(z)
    return float((cos.sum() - np.trace(cos)) / (n * (n - 1)))


def describe(runs: list[Path], states: int, seed: int) -> pd.DataFrame:
    rows, observations = [], {}
    for run in runs:
        agent = load_run_agent(run)
        cfg = agent.train_config
        if not hasattr(agent, "q_values"):
            raise SystemExit(f"{run}: {cfg.agent} is not a discrete-action (Atari) agent")
        if cfg.task not in observations:  # one set of states per game, shared by all its runs
            env = make_env(cfg.task, seed=seed, mode="eval")
            try:
                observations[cfg.task] = analysis.collect_observations(None, env, states, seed=seed)
            finally:
                env.close()
        z, q = features_and_q(agent, observations[cfg.task])
        step = json.loads((run / "checkpoint" / "state.json").read_text())["agent_step"]
        live = analysis.redundancy_stats(z[:, z.std(axis=0) > 0])  # constant dims would dilute the mean |corr|
        rows.append({"agent": cfg.agent, "variant": cfg.variant, "task": cfg.task, "seed": cfg.seed,
                     "agent_step": step, "states": len(z), "state_seed": seed, **analysis.redundancy_stats(z),
                     "live_dims": live["dims"], "live_mean_abs_offdiag_corr": live["mean_abs_offdiag_corr"],
                     "mean_pair_cosine": mean_pair_cosine(z), **analysis.q_spread(q)})
        agent.env.close()
    return pd.DataFrame(rows)


def reading(table: pd.DataFrame) -> list[str]:
    lines = []
    for row in table.itertuples():
        lines.append(f"{row.task} {row.agent}/{row.variant} seed {row.seed} (agent step {row.agent_step}, "
                     f"{row.states} random-policy states): {row.live_dims} of {row.dims} dims vary, mean |corr| "
                     f"between them {row.live_mean_abs_offdiag_corr:.3f}, effective rank {row.effective_rank:.1f}, pair cosine "
                     f"{row.mean_pair_cosine:.3f}; Q: value std over states {row.value_std_over_states:.4f}, "
                     f"advantage std over states {row.advantage_std_over_states:.4f} and over actions "
                     f"{row.advantage_std_over_actions:.4f}, greedy top share {row.greedy_top_share:.2f}")
    keyed = table.set_index(["agent", "task", "seed", "variant"])
    for (agent, task, seed, variant), row in keyed.iterrows():
        if variant == "base" or (agent, task, seed, "base") not in keyed.index:
            continue
        base = keyed.loc[(agent, task, seed, "base")]
        lower = row.live_mean_abs_offdiag_corr < base.live_mean_abs_offdiag_corr
        lines.append(f"{task} {agent} seed {seed}, {variant} against base: mean |corr| between varying dims "
                     f"{row.live_mean_abs_offdiag_corr:.3f} vs {base.live_mean_abs_offdiag_corr:.3f} "
                     f"({'lower' if lower else 'not lower'}), varying dims {int(row.live_dims)} vs "
                     f"{int(base.live_dims)}, effective rank {row.effective_rank:.1f} vs {base.effective_rank:.1f}, "
                     f"pair cosine {row.mean_pair_cosine:.3f} vs {base.mean_pair_cosine:.3f}, advantage std over states "
                     f"{row.advantage_std_over_states:.4f} vs {base.advantage_std_over_states:.4f}; one seed: "
                     "what these two networks are, not what DR2 does in general")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="Atari run folders with their checkpoint/")
    p.add_argument("--states", type=int, default=1000, help="random-policy states per game (default: 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random policy and its env (default: 0)")
    p.add_argument("--out", type=Path, default=None, help="CSV to write (default: print only)")
    args = p.parse_args(argv)
    if args.states < 2:
        p.error("--states must be at least 2")
    torch.set_num_threads(1)
    table = describe(args.runs, args.states, args.seed)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        table.to_csv(args.out, index=False)
    print("\n".join(reading(table)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
