"""The mask's design choices on notebook 04's toy: 4 informative inputs and 4 loud noise inputs, a linear
regressor trained with the mask frozen (Eq. 4), the mask from the meta step alone (Eq. 5-6) through
``plugin.DR2`` (no RR). For each mask design (``mask_scale``, ``mask_optimizer``, ``mask_lr``) and seed:
the final mean weight on the informative and on the noise inputs, whether every noise weight ended below
every informative one, and the first meta step from which that held to the end. Writes ``toy.csv``
and prints the mean over seeds per design.

    .venv/bin/python scripts/mask_design_toy.py --out data/results/mask_design [--seeds 10] [--steps 1000]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from dr2_lite.plugin import DR2, DR2Config, MetaObjective

D_INF, D_NOISE = 4, 4
DESIGNS = {  # name -> DR2Config fields (notebook 04 uses Adam at lr 0.02, trial step 0.01)
    "adam lr 0.02, scale 1 (notebook 04)": dict(mask_optimizer="adam", mask_lr=0.02, mask_scale=1.0),
    "adam lr 0.02, scale 2": dict(mask_optimizer="adam", mask_lr=0.02, mask_scale=2.0),
    "sgd lr 0.02 momentum 0.9, scale 1": dict(mask_optimizer="sgd", mask_lr=0.02, mask_scale=1.0),
    "sgd lr 0.02 momentum 0.9, scale 2": dict(mask_optimizer="sgd", mask_lr=0.02, mask_scale=2.0),
    "sgd lr 0.001 momentum 0.9, scale 1 (MetaMask)": dict(mask_optimizer="sgd", mask_lr=1e-3, mask_scale=1.0),
}


class MaskedLinear(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(D_INF + D_NOISE, 1)

    def forward(self, x, mask, from_features):
        return self.lin(mask(x))


def run(design: dict, seed: int, steps: int) -> dict:
    torch.manual_seed(seed)
    net = MaskedLinear()
    dr2 = DR2(D_INF + D_NOISE, DR2Config(use_rr=False, meta_lr=0.01, meta_scope="all", **design))
    opt = torch.optim.SGD(net.parameters(), lr=0.01)
    separated_from, weights = None, None
    for step in range(steps):
        signal, noise = torch.randn(128, D_INF), 3.0 * torch.randn(128, D_NOISE)
        x, y = torch.cat([signal, noise], 1), signal.sum(1, keepdim=True)
        loss = (net.lin(dr2.masked(x)) - y).pow(2).mean()  # Eq. 4, omega frozen
        opt.zero_grad()
        loss.backward()
        opt.step()
        dr2.meta_step(MetaObjective(net, inputs=x, features=x, feature_prefix="", loss=lambda out, t: (out - t).pow(2).mean(),
                                    loss_args=(y,)))
        weights = dr2.weights().numpy()
        ok = weights[D_INF:].max() < weights[:D_INF].min()
        separated_from = (separated_from if separated_from is not None else step) if ok else None
    return {"seed": seed, "informative": float(weights[:D_INF].mean()), "noise": float(weights[D_INF:].mean()),
            "separated": bool(weights[D_INF:].max() < weights[:D_INF].min()),
            "separated_from_step": separated_from, "start_weight": float(design["mask_scale"] * 0.5)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--steps", type=int, default=1000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = [{"design": name, **run(d, seed, args.steps)} for name, d in DESIGNS.items() for seed in range(args.seeds)]
    table = pd.DataFrame(rows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "toy.csv", index=False)
    print(f"notebook 04's toy, {args.steps} meta steps, {args.seeds} seeds per design:")
    for name, g in table.groupby("design", sort=False):
        steps = g["separated_from_step"].dropna()
        print(f"  {name}: start {g['start_weight'].iloc[0]:.1f}; final informative {g['informative'].mean():.3f}, "
              f"noise {g['noise'].mean():.3f} (noise / informative {g['noise'].mean() / g['informative'].mean():.3f}); "
              f"separated in {int(g['separated'].sum())}/{len(g)} seeds"
              + (f", from step {np.median(steps):.0f} (median)" if len(steps) else ""))


if __name__ == "__main__":
    main()
