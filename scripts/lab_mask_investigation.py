"""Why does (or doesn't) DR2's mask turn the confounder lab's planted dimensions down? Reads finished lab
runs whose mask sits on the observation dimensions (``--set state_encoder=dimwise``) and writes, for each:

- the mask's weight per kind (state / noise / spurious) over training (``mask.csv``);
- the meta-gradient of Eq. 5-6 per kind on replay batches at the final weights, nothing updated, for the
  run's trial-step size and for larger ones (``lab_diagnostics.meta_gradients``): its mean, magnitude, sign
  consistency, and the share that pushes every weight the same way (``common_mode_share``);

    .venv/bin/python scripts/lab_mask_investigation.py RUN_DIR [RUN_DIR ...] --out data/results/lab_small/investigate
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from dr2_lite.lab_diagnostics import (common_mode_share, effective_weights_over_training, gradient_by_kind,
                                      meta_gradients)
from dr2_lite.run_reader import load_run_agent, load_run_replay, replay_observations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--out", required=True)
    parser.add_argument("--batches", type=int, default=32)
    parser.add_argument("--meta-lrs", default="0.001,0.01,0.1")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    masks, grads, moves = [], [], []
    for run in args.runs:
        agent = load_run_agent(run)
        kinds, name = agent.env.kinds(), Path(run).name
        obs = replay_observations(run, 1000)
        masks.append(effective_weights_over_training(agent, obs, Path(run) / "mask.csv", kinds).assign(run=name))
        logits = pd.read_csv(Path(run) / "mask.csv").filter(regex=r"^w\d+$").to_numpy()
        logits = np.log(logits / (1 - logits))
        steps = int(pd.read_csv(Path(run) / "train.csv")["updates"].sum()) // agent.dr2.cfg.meta_every
        moves.append(f"{name}: {steps} meta steps at Adam lr {agent.dr2.cfg.mask_lr} (at most ~{steps * agent.dr2.cfg.mask_lr:.2f} "
                     f"logits of travel); the logits moved {np.abs(logits[-1] - logits[0]).mean():.2f} on average, "
                     f"{np.abs(logits[-1] - logits[0]).max():.2f} at most")
        replay = load_run_replay(run, agent.env)
        for lr in (float(x) for x in args.meta_lrs.split(",")):
            g = meta_gradients(agent, replay, batches=args.batches, meta_lr=lr)
            grads.append(gradient_by_kind(g, kinds).assign(run=name, meta_lr=lr, common_mode_share=common_mode_share(g)))
        agent.env.close()
    masks, grads = pd.concat(masks, ignore_index=True), pd.concat(grads, ignore_index=True)
    masks.to_csv(out / "mask_over_training.csv", index=False)
    grads.to_csv(out / "meta_gradient_by_kind.csv", index=False)
    final = masks[masks["env_step"] == masks["env_step"].max()]
    print("Final mask weight per kind:\n" + final.pivot(index="run", columns="kind", values="weight").round(3).to_string())
    print("\n".join(["", *moves]))
    print("\nMeta-gradient per kind at the final weights (positive mean: pushes the weight down):")
    print(grads.round(4).to_string(index=False))


if __name__ == "__main__":
    main()
