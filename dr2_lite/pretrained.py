"""Small policies: a trained run's acting networks in fp16, for notebooks that study a trained agent
(00, 01, 02, 05, 09) and for sharing a trained agent without its replay buffer.

``export_policy(run_dir, path)`` keeps what acting and analysis need (encoder, actor, DR2's mask and
its online projector, so that ``h`` and ``z`` can be set side by side: about 6 MB for a DMC sac agent)
and drops critic, targets, optimisers and replay, so a loaded policy acts and can be studied (Grad-CAM
of the actor, the projector's ``z``) but its critic is untrained; files exported before the projector
was kept load without it (``agent.policy_has_projector`` says which);
``load_policy(path)`` rebuilds the agent. A JSON provenance file beside each export records the run's
config, its final evaluation and the command that trained it.

This module is the file format only. The catalogue of *shipped* agents (where they live, which commands
made them, loading one by name) is :mod:`dr2_lite.catalogue`; shipping a run is :mod:`dr2_lite.ship`.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch

from .config import TrainConfig
from .device import run_bf16
from .resolve import build_agent
from .results import write_atomic, write_json_atomic
from .envs import make_env

KEEP = ("encoder.", "actor.", "dr2.mask.")
"""State-dict prefixes every policy file holds (a file without one of them does not match its agent)."""
OPTIONAL = ("dr2.projector.",)
"""Prefixes exported where the agent has them (DR2's online projector, for ``z``), not required on load:
policies shipped before they were kept have none."""

class PolicyFileError(ValueError):
    """A policy file (or its provenance) that cannot be read, or that does not match its agent."""


def _reason(err: BaseException) -> str:
    """``Type: first line of the message``, short: what a one-line error keeps of a library's exception."""
    text = next((line.strip() for line in str(err).splitlines() if line.strip()), "")
    return f"{type(err).__name__}: {text[:160]}" if text else type(err).__name__


def _build(cfg: TrainConfig, bf16: bool | None = None):
    env = make_env(cfg.task, seed=cfg.seed)
    try:
        return build_agent(cfg, env, bf16), env.name
    finally:
        env.close()


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def export_policy(run_dir: str | Path, path: str | Path, command: str = "") -> Path:
    """Write the acting networks of run ``run_dir`` (fp16) to ``path`` and ``path.json`` (provenance:
    the run's config, its last ``eval.csv`` row, ``command``, and the file's size and sha256)."""
    run_dir, path = Path(run_dir), Path(path)
    cfg = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text())["config"])
    blob = torch.load(run_dir / "checkpoint" / "agent.pt", map_location="cpu", weights_only=True)["agent"]
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in blob.items() if k.startswith(KEEP + OPTIONAL)}
    path.parent.mkdir(parents=True, exist_ok=True)
    def save(tmp: Path) -> tuple[int, str]:  # renamed whole: two notebooks may export one run at once
        torch.save({"config": cfg.to_dict(), "state": state, "bf16_convs": run_bf16(run_dir)}, tmp)
        return tmp.stat().st_size, file_sha256(tmp)

    size, digest = write_atomic(path, save)
    evals = (run_dir / "eval.csv").read_text().strip().splitlines()
    last = dict(zip(evals[0].split(","), evals[-1].split(",")))
    provenance = {"config": cfg.to_dict(), "trained_env_steps": int(last["env_step"]),
                  "final_eval_return": float(last["episode_return"]),
                  "eval_episodes": int(last["eval_episodes"]), "command": command,
                  "stored": ("encoder, actor, DR2 mask and projector weights in fp16 (no critic)"
                             if any(k.startswith(OPTIONAL) for k in state) else
                             "encoder, actor and DR2 mask weights in fp16 (no critic)"),
                  "policy_bytes": size, "policy_sha256": digest}
    write_json_atomic(f"{path}.json", provenance)
    return path


def load_policy(path: str | Path):
    """The agent stored by :func:`export_policy`, weights back in fp32, in eval mode, with its
    ``train_config``, ``provenance`` (``path.json``; empty without one) and ``shipped`` (False; True
    from :func:`shipped_agent`).

    A missing file is a FileNotFoundError; a file that is not a policy (truncated, corrupt, another
    kind of torch file) or whose weights do not fit the agent its config describes is a
    :class:`PolicyFileError`, one line naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found (export one with export_policy(run_dir, path))")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated zip, pickle garbage, not a torch file: all mean "not this file"
        raise PolicyFileError(f"{path} is not a readable policy file ({_reason(err)})") from None
    if not (isinstance(blob, dict) and isinstance(blob.get("config"), dict) and isinstance(blob.get("state"), dict)):
        keys = sorted(blob) if isinstance(blob, dict) else type(blob).__name__
        raise PolicyFileError(f"{path} is not a policy file of export_policy (wanted keys config and state, "
                              f"found {keys})")
    try:
        cfg = TrainConfig.from_dict(blob["config"])
        agent, _ = _build(cfg.resolved(), blob.get("bf16_convs"))  # bf16_convs=auto: what the run chose
    except Exception as err:
        raise PolicyFileError(f"{path} holds a config no agent can be built from ({_reason(err)})") from None
    try:
        state = {k: v.float() if v.is_floating_point() else v for k, v in blob["state"].items()}
        result = agent.load_state_dict(state, strict=False)
    except Exception as err:  # a tensor of the wrong shape, or not a tensor
        raise PolicyFileError(f"{path} does not match agent {cfg.agent!r}/{cfg.variant!r} "
                              f"({_reason(err)})") from None
    absent = [k for k in result.missing_keys if k.startswith(KEEP)]
    if absent or result.unexpected_keys:
        raise PolicyFileError(f"{path} does not match agent {cfg.agent!r}/{cfg.variant!r}: missing {absent[:3]}, "
                              f"unexpected {result.unexpected_keys[:3]}")
    agent.train_config, agent.shipped = cfg, False
    agent.policy_has_projector = any(k.startswith(OPTIONAL) for k in state)
    provenance = Path(f"{path}.json")
    agent.provenance = read_provenance(provenance) if provenance.is_file() else {}
    return agent.eval()


def read_provenance(path: str | Path) -> dict:
    """A ``policy.pt.json`` as a dict; an unreadable one is a :class:`PolicyFileError` naming it."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise PolicyFileError(f"{path} is not a readable provenance file ({_reason(err)})") from None
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
        raise PolicyFileError(f"{path} is not a provenance file of export_policy (no config)")
    return data
