"""Milliseconds per replay batch: uniform vs prioritised (``replay.PrioritizedReplayBuffer``).

    .venv/bin/python benchmarks/replay_sampling.py [--slots 100000] [--batch 32] [--n-step 10]

Fills each buffer with Atari-shaped frames (1 x 84 x 84 uint8, stack 4, episodes of 1000 steps), then
times ``sample`` (and, prioritised, ``update_priorities``) in the same process, and prints both with the
CPU and their ratio. Used for docs/implementation-details.md (the prioritised replay row).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's dr2_lite

from dr2_lite.replay import PrioritizedReplayBuffer, ReplayBuffer  # noqa: E402
from dr2_lite.runfolder import cpu_name  # noqa: E402


def ms_per_batch(cls, slots: int, batch: int, n_step: int, reps: int = 200) -> float:
    rng = np.random.default_rng(0)
    buf = cls(slots + slots // 500 + 2, (1, 84, 84), (), 4, np.int64, seed=0)
    frame = np.zeros((1, 84, 84), np.uint8)
    for step in range(slots):
        if step % 1000 == 0:
            buf.start_episode(frame)
        buf.add(int(rng.integers(6)), 0.0, frame, episode_end=step % 1000 == 999)
    start = time.perf_counter()
    for _ in range(reps):
        b = buf.sample(batch, n_step=n_step)
        if "index" in b:
            buf.update_priorities(b["index"].numpy(), rng.random(batch))
    return (time.perf_counter() - start) / reps * 1000


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--slots", type=int, default=100_000)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--n-step", type=int, default=10)
    args = parser.parse_args(argv)
    uniform = ms_per_batch(ReplayBuffer, args.slots, args.batch, args.n_step)
    prioritised = ms_per_batch(PrioritizedReplayBuffer, args.slots, args.batch, args.n_step)
    print(f"{cpu_name()}; {args.slots} slots, batch {args.batch}, n-step {args.n_step}: uniform {uniform:.2f} ms, "
          f"prioritised {prioritised:.2f} ms ({prioritised / uniform:.1f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
