"""Atomic, complete checkpoints: networks, optimisers, replay buffer, every RNG, and the loop's state.

Layout of ``RUN/checkpoint/``: ``agent.pt`` (tensors only, loaded with ``weights_only=True``),
``replay.npz``, ``state.json`` and ``run.json`` (which run it is: the TrainConfig and the resolved agent and
DR2 configs of ``config.json``, so a checkpoint is never resumed by another run's command, even with
``config.json`` gone). A checkpoint is written to ``checkpoint.tmp/`` and renamed into
place, so an interruption at any moment leaves either the old or the new checkpoint, never half of one.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path

import torch


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read (truncated, corrupt, or from a different agent)."""


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_synced(path: Path, write) -> None:
    """``write(f)`` into a new file at ``path``, flushed and fsynced before it returns."""
    with open(path, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())


# Below this much free space a failed write is taken for a full disk: torch.save reports one as a
# RuntimeError ("unexpected pos ..."), not as ENOSPC.
_FULL_DISK_BYTES = 64 * 2**20


def save_checkpoint(run_dir: Path, agent, replay, state: dict, run: dict | None = None) -> None:
    """Write ``agent`` (modules + optimisers), ``replay``, the JSON-able ``state`` and the run's identity
    ``run`` (``run.json``; none if None) atomically.

    A write that fails (a full disk above all) removes the half-written ``checkpoint.tmp/`` and keeps the
    previous checkpoint, if there is one; a full disk is raised as ``OSError(ENOSPC)`` saying so and what
    the same command will do once there is space (resume from the previous checkpoint, or start over)."""
    final, tmp, old = run_dir / "checkpoint", run_dir / "checkpoint.tmp", run_dir / "checkpoint.old"
    previous = checkpoint_dir(run_dir)
    shutil.rmtree(tmp, ignore_errors=True)
    blob = {"agent": agent.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in agent.optimizers().items()},
            "torch_rng": torch.get_rng_state()}
    device = getattr(agent, "device", torch.device("cpu"))
    if device.type == "cuda":  # the GPU's own generator draws the augmentations there
        blob["cuda_rng"] = torch.cuda.get_rng_state(device)
    try:
        tmp.mkdir(parents=True)
        _write_synced(tmp / "agent.pt", lambda f: torch.save(blob, f))
        _write_synced(tmp / "replay.npz", replay.save)
        _write_synced(tmp / "state.json", lambda f: f.write(json.dumps(state).encode()))
        if run is not None:
            _write_synced(tmp / "run.json", lambda f: f.write(json.dumps(run).encode()))
        _fsync_dir(tmp)
    except (OSError, RuntimeError) as err:
        shutil.rmtree(tmp, ignore_errors=True)
        if getattr(err, "errno", None) == errno.ENOSPC or shutil.disk_usage(run_dir).free < _FULL_DISK_BYTES:
            kept = (f"the previous checkpoint is kept): free some space and rerun the same command to resume from "
                    f"it" if previous is not None else
                    f"no checkpoint had been written yet, so there is none to resume from): free some space and "
                    f"rerun the same command to start the run over")
            raise OSError(errno.ENOSPC, f"disk full while writing a checkpoint in {run_dir} (the half-written one "
                                        f"was removed; {kept}") from err
        raise
    if final.exists():
        shutil.rmtree(old, ignore_errors=True)
        final.rename(old)
    tmp.rename(final)
    _fsync_dir(run_dir)
    shutil.rmtree(old, ignore_errors=True)


def checkpoint_dir(run_dir: Path) -> Path | None:
    """The checkpoint to resume from, or None. Falls back to ``checkpoint.old`` if a rename was cut short."""
    for name in ("checkpoint", "checkpoint.old"):
        if (run_dir / name / "state.json").exists():
            return run_dir / name
    return None


def checkpoint_run(path: Path) -> dict | None:
    """The identity of the run that wrote checkpoint ``path`` (its ``run.json``), or None for a checkpoint
    written before checkpoints recorded it; :class:`CheckpointError` if the file is there but unreadable."""
    try:
        with open(path / "run.json") as f:
            run = json.load(f)
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as err:
        raise CheckpointError(f"checkpoint {path} is unreadable (run.json: {type(err).__name__}: {err}); move the "
                              f"run folder away to start over (its rows cannot be resumed without it)") from None
    if not isinstance(run, dict) or not isinstance(run.get("config"), dict):
        raise CheckpointError(f"checkpoint {path} is unreadable (run.json holds no run config); move the run "
                              f"folder away to start over (its rows cannot be resumed without it)")
    return run


def load_checkpoint(path: Path, agent, replay) -> dict:
    """Restore ``agent`` and ``replay`` from ``path`` in place; returns the saved loop state."""
    try:
        with open(path / "state.json") as f:
            state = json.load(f)
        blob = torch.load(path / "agent.pt", map_location="cpu", weights_only=True)
        agent.load_state_dict(blob["agent"])
        optimizers = agent.optimizers()
        if set(optimizers) != set(blob["optimizers"]):
            raise KeyError(f"optimisers {sorted(blob['optimizers'])} != {sorted(optimizers)}")
        for name, opt in optimizers.items():
            opt.load_state_dict(blob["optimizers"][name])
        replay.load(path / "replay.npz")
        torch.set_rng_state(blob["torch_rng"])
        device = getattr(agent, "device", torch.device("cpu"))
        if device.type == "cuda" and "cuda_rng" in blob:  # a CPU checkpoint resumed on a GPU starts its stream anew
            torch.cuda.set_rng_state(blob["cuda_rng"], device)
    except Exception as err:  # any failure to read means the checkpoint cannot be trusted
        raise CheckpointError(f"checkpoint {path} is unreadable ({type(err).__name__}: {err}); move the run "
                              f"folder away to start over (its rows cannot be resumed without it)") from err
    return state
