"""How big DR2's trial step (Eq. 6) is next to the update it stands for, and what a trial step of the
update's own size does to the meta-gradient (issue 24).

    python scripts/measure_trial_step.py RUN_DIR [RUN_DIR ...] --out data/results/trial_step

Each RUN_DIR is a finished DR2 run folder with its checkpoint. At the run's final weights, on replay
batches (nothing is updated):

- ``trial_norm``: the norm of the trial step ``meta_lr * grad L_RL`` over the weights it moves, at the
  run's ``meta_lr``;
- ``adam_norm``: the norm of the step the critic's Adam would take on those weights now, from its saved
  moments (``lr * m_hat / (sqrt(v_hat) + eps)``);
- ``matched_meta_lr = adam_norm / ||grad L_RL||``: the trial step size that moves the weights as far as
  the real update does;
- at the run's ``meta_lr`` and at the matched one: the second-order meta-gradient's norm, the share of
  it that the second-order correction makes (``|exact - first| / |exact|``), and its cosine with the
  first-order one.

Writes ``trial_step.csv`` (one row per run and batch) and prints a reading.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's dr2_lite

from dr2_lite import run_reader  # noqa: E402
from dr2_lite.runfolder import cpu_name  # noqa: E402


def adam_step(optimizer: torch.optim.Adam, p: torch.Tensor) -> torch.Tensor:
    state, group = optimizer.state[p], optimizer.param_groups[0]
    b1, b2 = group["betas"]
    t = float(state["step"])
    m_hat, v_hat = state["exp_avg"] / (1 - b1 ** t), state["exp_avg_sq"] / (1 - b2 ** t)
    return group["lr"] * m_hat / (v_hat.sqrt() + group["eps"])


def measure(run_dir: Path, batches: int) -> list[dict]:
    agent = run_reader.load_run_agent(run_dir)
    blob = torch.load(run_dir / "checkpoint" / "agent.pt", map_location="cpu", weights_only=True)
    agent.critic_optimizer.load_state_dict(blob["optimizers"]["critic"])
    replay = run_reader.load_run_replay(run_dir, agent.env)
    dr2, cfg = agent.dr2, agent.cfg
    torch.manual_seed(0)
    replay.rng = np.random.default_rng(0)
    rows = []
    for i in range(batches):
        objective = agent.rl_objective(replay, agent.train_config.batch_size or cfg.batch_size)
        loss_fn, params = dr2.meta_loss(objective)
        names = list(params)
        loss = loss_fn(params, dr2.logits())
        grads = torch.autograd.grad(loss, [params[k] for k in names])
        grad_norm = torch.sqrt(sum(g.pow(2).sum() for g in grads)).item()
        adam_norm = torch.sqrt(sum(adam_step(agent.critic_optimizer, params[k]).pow(2).sum() for k in names)).item()
        matched = adam_norm / grad_norm
        row = {"run": str(run_dir), "batch": i, "meta_lr": dr2.cfg.meta_lr, "grad_norm": grad_norm,
               "trial_norm": dr2.cfg.meta_lr * grad_norm, "adam_norm": adam_norm, "matched_meta_lr": matched}
        for tag, lr in (("run", dr2.cfg.meta_lr), ("matched", matched)):
            exact = dr2.meta_gradient(objective, lr=lr, mode="second_order").double()
            first = dr2.meta_gradient(objective, lr=lr, mode="first_order").double()
            row[f"{tag}_meta_grad_norm"] = exact.norm().item()
            row[f"{tag}_correction_share"] = ((exact - first).norm() / exact.norm().clamp_min(1e-30)).item()
            row[f"{tag}_cosine_first"] = torch.nn.functional.cosine_similarity(exact, first, dim=0).item()
        rows.append(row)
    agent.env.close()
    return rows


def reading(table: pd.DataFrame) -> str:
    """Per run (medians over its batches): the two step sizes, the matched meta_lr, and the meta-gradient
    at the run's meta_lr and at the matched one."""
    lines = [f"{table['run'].nunique()} runs x {table.groupby('run').size().iloc[0]} batches, medians per run:"]
    for run, g in table.groupby("run", sort=False):
        m = g.median(numeric_only=True)
        lines.append(f"- {run}: trial step at meta_lr {m['meta_lr']:g} {m['trial_norm']:.3g}, critic's Adam step "
                     f"{m['adam_norm']:.3g} ({m['adam_norm'] / m['trial_norm']:.1f}x); matched meta_lr {m['matched_meta_lr']:.3g}. "
                     f"Meta-gradient at {m['meta_lr']:g}: norm {m['run_meta_grad_norm']:.3g}, second-order correction "
                     f"{m['run_correction_share']:.0%} of it, cosine with first order {m['run_cosine_first']:.3f}; at the "
                     f"matched meta_lr: norm {m['matched_meta_grad_norm']:.3g}, correction {m['matched_correction_share']:.0%}, "
                     f"cosine {m['matched_cosine_first']:.3f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", type=Path)
    parser.add_argument("--batches", type=int, default=8)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--reading-only", action="store_true", help="print the reading of OUT/trial_step.csv")
    args = parser.parse_args(argv)
    if args.reading_only:
        print(reading(pd.read_csv(args.out / "trial_step.csv")))
        return 0
    if not args.runs:
        parser.error("give at least one RUN_DIR (or --reading-only)")
    torch.set_num_threads(1)
    table = pd.DataFrame([r for run in args.runs for r in measure(run, args.batches)])
    table["cpu"] = cpu_name()
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "trial_step.csv", index=False)
    print(reading(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
