"""Reading a run folder (one that ``dr2.train`` or ``python -m dr2_lite train`` wrote): :func:`load_run` reads
its config, logs and whether it finished into a :class:`Run` (``dr2.load_run``; ``Run.agent()`` rebuilds the
trained agent), :func:`read_run_config` its ``config.json`` alone, checked as a command's would be;
:func:`load_run_agent` its full agent (critic and projector too) from its checkpoint, with the run's
evaluation env, and :func:`replay_observations`, :func:`load_run_replay` its saved replay buffer.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from .config import ConfigError, TrainConfig
from .device import run_bf16
from .envs import make_env
from .replay import ReplayBuffer
from .results import read_csv, read_json, run_finished
from .resolve import build_agent, check_config

POLICY_FILE = "policy.pt"


@dataclass
class Run:
    """One run folder, read: its :class:`TrainConfig`, ``config.json`` as written (``record``: the agent and
    DR2 settings in force, the code and machine), its logs, and whether it finished."""

    path: Path
    config: TrainConfig
    record: dict
    eval: pd.DataFrame
    train: pd.DataFrame
    mask: pd.DataFrame | None
    finished: bool

    def agent(self):
        """The trained agent in eval mode: from the run's last checkpoint, else from a ``policy.pt`` exported
        into the folder (:func:`dr2_lite.pretrained.export_policy`); FileNotFoundError if it has neither."""
        from .checkpoint import checkpoint_dir

        if checkpoint_dir(self.path) is not None:
            from .ship import checkpoint_agent

            return checkpoint_agent(self.path, self.config.resolved())
        if (self.path / POLICY_FILE).is_file():
            from .pretrained import load_policy

            return load_policy(self.path / POLICY_FILE)
        raise FileNotFoundError(f"{self.path} has no checkpoint/ and no {POLICY_FILE}: its logs are all there is "
                                f"(a committed copy under data/results keeps no weights)")

    def __repr__(self) -> str:
        c = self.config
        last = f"last eval {self.eval['episode_return'].iloc[-1]:.1f} at {int(self.eval['env_step'].iloc[-1])} " \
               f"env steps" if len(self.eval) else "no evaluation yet"
        return (f"Run({str(self.path)!r}: {c.agent}/{c.variant} on {c.task}, seed {c.seed}, budget {c.budget}; "
                f"{last}; {'finished' if self.finished else 'not finished'})")


def read_run_config(path: str | Path) -> tuple[TrainConfig, dict]:
    """``(TrainConfig, config.json as written)`` of the run folder ``path``, the config checked as a command's
    would be (every field of its type and in its range). FileNotFoundError without ``config.json``; a
    :class:`ConfigError` naming the file when it does not parse or is not a valid run config."""
    path = Path(path)
    record = read_json(path / "config.json")
    if record is None:
        raise FileNotFoundError(f"{path / 'config.json'} does not exist; is {path} a run folder?")
    if not isinstance(record, dict) or not isinstance(record.get("config"), dict):
        raise ConfigError(f"{path / 'config.json'} is not a run's config (no 'config' block)")
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    try:
        config = TrainConfig.from_dict({k: v for k, v in record["config"].items() if k in fields})
        check_config(config)
    except (ValueError, TypeError) as err:  # ConfigError, an unknown agent or task: all mean a broken record
        raise ConfigError(f"{path / 'config.json'} is not a valid run config ({err})") from None
    return config, record


def load_run(path: str | Path) -> Run:
    """Read the run folder ``path`` (one that ``dr2.train`` or ``python -m dr2_lite train`` wrote).

    A folder without ``config.json`` is a FileNotFoundError, one whose ``config.json`` is not a valid run
    config (a field of the wrong type, out of its range) a :class:`ConfigError` naming the file
    (:func:`read_run_config`); logs not written yet are empty DataFrames; ``mask`` is None for a run
    without a mask."""
    path = Path(path)
    config, record = read_run_config(path)

    def log(name: str) -> pd.DataFrame:
        return read_csv(path / f"{name}.csv") if (path / f"{name}.csv").exists() else pd.DataFrame()

    mask = log("mask")
    return Run(path, config, record, log("eval"), log("train"), mask if len(mask) else None, run_finished(path))


def load_run_agent(run_dir: str | Path):
    """The agent of run ``run_dir`` as its last checkpoint left it (every module, critic and DR2
    projector included), in eval mode, with ``.train_config`` and the run's evaluation env ``.env``."""
    run_dir = Path(run_dir)
    path = run_dir / "checkpoint" / "agent.pt"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: the run has no checkpoint (rerun its train command)")
    cfg = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text())["config"])
    env = make_env(cfg.task, seed=cfg.seed, mode="eval")
    agent = build_agent(cfg, env, run_bf16(run_dir))
    agent.load_state_dict(torch.load(path, map_location="cpu", weights_only=True)["agent"])
    agent.train_config, agent.env = cfg, env
    return agent.eval()


def replay_observations(run_dir: str | Path, n: int = 2000, seed: int = 0) -> np.ndarray:
    """``n`` observations drawn from a run's saved replay buffer (its training distribution)."""
    with np.load(Path(run_dir) / "checkpoint" / "replay.npz", allow_pickle=False) as data:
        frames = data["frames"]
    rng = np.random.default_rng(seed)
    return frames[rng.choice(len(frames), size=min(n, len(frames)), replace=False)].astype(np.float32)


def load_run_replay(run_dir: str | Path, env) -> ReplayBuffer:
    """A run's saved replay buffer (its checkpoint's ``replay.npz``), for a lab env's shapes."""
    path = Path(run_dir) / "checkpoint" / "replay.npz"
    with np.load(path, allow_pickle=False) as data:
        n = len(data["frames"])
    replay = ReplayBuffer(n, env.frame_shape, env.action_shape, env.frame_stack, np.float32,
                          frame_dtype=getattr(env, "frame_dtype", np.uint8))
    replay.load(path)
    return replay
