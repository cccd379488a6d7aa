"""What ``python -m dr2_lite bench`` times things on, built without a real env or a run: env-shaped
stand-ins, agents built on them as ``train`` builds them, and replay buffers filled with random pixels.

The benchmark (``bench.py``) and the scripts in ``benchmarks/`` time their agents and buffers on these, so
that no env is built or stepped to time an update.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch

from .agents import AGENTS, make_agent
from .replay import ReplayBuffer
from .resolve import agent_config

CPU = torch.device("cpu")


def filled_replay(transitions: int, frame_shape=(3, 84, 84), episode: int = 125, action_shape=(1,),
                  action_dtype=np.float32) -> ReplayBuffer:
    """A replay buffer holding ``transitions`` random-pixel transitions in episodes of ``episode``."""
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(transitions + transitions // episode + 2, frame_shape, action_shape,
                       3 if frame_shape[0] == 3 else 4, action_dtype)
    frame = rng.integers(0, 255, frame_shape, dtype=np.uint8)
    buf.start_episode(frame)
    for t in range(transitions):
        end = (t + 1) % episode == 0
        buf.add(np.zeros(action_shape, action_dtype), 0.0, frame, episode_end=end)
        if end and t + 1 < transitions:
            buf.start_episode(frame)
    return buf


ATARI_BENCH_ACTIONS = 6  # a mid-sized action set (Pong, Seaquest-like games have 6-18)


def bench_env(kind: str, num_actions: int = ATARI_BENCH_ACTIONS) -> SimpleNamespace:
    """What :func:`dr2_lite.agents.make_agent` reads of an env, without building one: DMC-shaped (3x84x84
    frames, 3 stacked, 1 action dim) or Atari-shaped (1x84x84 frames, 4 stacked, ``num_actions`` actions)."""
    if kind == "discrete":
        return SimpleNamespace(name="atari-shaped", kind=kind, frame_shape=(1, 84, 84), frame_stack=4,
                               action_shape=(), num_actions=num_actions)
    return SimpleNamespace(name="dmc-shaped", kind=kind, frame_shape=(3, 84, 84), frame_stack=3,
                           action_shape=(1,), num_actions=None)


def build_agent(name: str, variant: str, batch: int, device: torch.device = CPU,
                num_actions: int = ATARI_BENCH_ACTIONS, dr2_args: dict | None = None, **agent_args):
    """Agent ``name`` as a run builds it (:func:`dr2_lite.resolve.agent_config` with no task's overrides, then
    :func:`dr2_lite.agents.make_agent`; ``variant`` and ``dr2_args`` as ``--dr2... --dr2-set``), on a
    :func:`bench_env` and seeded with 0; ``agent_args`` are config fields."""
    cfg = agent_config(name, None, agent_args, batch)
    torch.manual_seed(0)
    return make_agent(name, bench_env(AGENTS[name].kind, num_actions), variant, cfg, dr2_args, device)


_REPLAYS: dict = {}


def bench_replays() -> dict:
    """Filled replay buffers, built once: DMC at render size 84 and 100 (CURL's crop), and Atari."""
    if not _REPLAYS:
        _REPLAYS.update({84: filled_replay(600), 100: filled_replay(600, (3, 100, 100)),
                         "atari": filled_replay(600, (1, 84, 84), action_shape=(), action_dtype=np.int64)})
    return _REPLAYS
