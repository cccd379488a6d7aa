"""Has a trained Atari agent's encoder collapsed? Its conv features on frames of its own game (issue 54).

    python scripts/encoder_collapse.py RUN_DIR [RUN_DIR ...] [--steps 200] [--layers] [--fresh]

For each run: load its checkpointed agent, play ``--steps`` uniform-random agent steps of its game, and on
every tenth stacked observation read the encoder's conv output before the min-max renormalisation. Printed:
the share of features that are exactly 0 (dead after the ReLU), and the features' standard deviation across
frames, averaged over features. A collapsed encoder gives nearly all zeros and a near-zero spread: every
frame then looks the same to the head. With ``--layers``, the same read after every layer of the conv stack: for
each ReLU the share of zeros, the channels active at a pixel (mean) and ever active, and the spread across
frames; for each LayerNorm its gain and bias. ``--fresh`` reads a freshly initialised encoder of the same agent
instead, the untrained reference. Nothing is trained.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dr2_lite.envs import FrameStack  # noqa: E402
from dr2_lite.run_reader import load_run_agent  # noqa: E402


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--layers", action="store_true", help="also read every layer of the conv stack")
    parser.add_argument("--fresh", action="store_true",
                        help="read a fresh encoder of the run's agent instead (torch seed 0): the untrained reference")
    args = parser.parse_args(argv)
    for run in args.runs:
        agent = load_run_agent(run)
        if args.fresh:
            torch.manual_seed(0)
            agent.encoder = agent.build_encoder(agent.encoder.convs[0].in_channels)
        env, stack, rng, frames = agent.env, FrameStack(agent.env.frame_stack), np.random.default_rng(0), []
        frame, _ = env.reset()
        obs = stack.reset(frame)
        for _ in range(args.steps):
            frame, _, terminated, truncated, _ = env.step(env.random_action(rng))
            obs = stack.push(frame)
            frames.append(obs)
            if terminated or truncated:
                frame, _ = env.reset()
                obs = stack.reset(frame)
        x = torch.from_numpy(np.stack(frames[::10])).float() / 255.0
        with torch.no_grad():
            features = agent.encoder.convs(x).flatten(1)
            if args.layers:
                layer_lines(agent.encoder.convs, x)
        print(f"{run}: {float((features == 0).float().mean()):.3f} of the conv features are 0; their spread across "
              f"{features.shape[0]} frames (std, mean over features) {float(features.std(0).mean()):.3g}")


def layer_lines(convs: torch.nn.Sequential, x: torch.Tensor) -> None:
    """Print one line per ReLU and LayerNorm of ``convs`` on the frames ``x`` (module docstring)."""
    for i, layer in enumerate(convs):
        x = layer(x)
        if isinstance(layer, torch.nn.ReLU):
            active = (x > 0).float()
            print(f"  layer {i} ReLU: {1 - float(active.mean()):.3f} zeros; {float(active.sum(1).mean()):.2f} channels "
                  f"active at a pixel, {int((active.amax((0, 2, 3)) > 0).sum())} of {x.shape[1]} ever active; "
                  f"spread across frames {float(x.std(0).mean()):.3g}")
        elif hasattr(layer, "norm"):  # nets.ChannelLayerNorm
            w, b = layer.norm.weight, layer.norm.bias
            print(f"  layer {i} LayerNorm: gain {float(w.min()):.3f} to {float(w.max()):.3f}, "
                  f"bias {float(b.min()):.3f} to {float(b.max()):.3f}")


if __name__ == "__main__":
    main()
