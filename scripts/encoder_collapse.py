"""Has a trained Atari agent's encoder collapsed? Its conv features on frames of its own game (issue 54).

    python scripts/encoder_collapse.py RUN_DIR [RUN_DIR ...] [--steps 200]

For each run: load its checkpointed agent, play ``--steps`` uniform-random agent steps of its game, and on
every tenth stacked observation read the encoder's conv output before the min-max renormalisation. Printed:
the share of features that are exactly 0 (dead after the ReLU), and the features' standard deviation across
frames, averaged over features. A collapsed encoder gives nearly all zeros and a near-zero spread: every
frame then looks the same to the head. Nothing is trained.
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
    args = parser.parse_args(argv)
    for run in args.runs:
        agent = load_run_agent(run)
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
        with torch.no_grad():
            features = agent.encoder.convs(torch.from_numpy(np.stack(frames[::10])).float() / 255.0).flatten(1)
        print(f"{run}: {float((features == 0).float().mean()):.3f} of the conv features are 0; their spread across "
              f"{features.shape[0]} frames (std, mean over features) {float(features.std(0).mean()):.3g}")


if __name__ == "__main__":
    main()
