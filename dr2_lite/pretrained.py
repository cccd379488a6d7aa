"""Small policies: a trained run's acting networks in fp16, for notebooks that study a trained agent
(01, 02, 09) and for sharing a trained agent without its replay buffer.

``export_policy(run_dir, path)`` keeps what acting and analysis need (encoder, actor, DR2's mask:
about 6 MB for a DMC sac agent) and drops critic, targets, projector, optimisers and replay, so a
loaded policy acts and can be studied (Grad-CAM of the actor) but its critic is untrained; ``load_policy(path)`` rebuilds the agent.
A JSON provenance file beside each export records the run's config, its final evaluation and the
command that trained it.
"""
from __future__ import annotations

import json
from pathlib import Path

import torch

from .agents import agent_config, make_agent
from .config import TrainConfig
from .envs import make_env

KEEP = ("encoder.", "actor.", "dr2.mask.")


def _build(cfg: TrainConfig):
    env = make_env(cfg.task, seed=cfg.seed)
    try:
        acfg = agent_config(cfg.agent, cfg.task, cfg.agent_args, cfg.batch_size)
        return make_agent(cfg.agent, env, cfg.variant, acfg, cfg.dr2_args), env.name
    finally:
        env.close()


def export_policy(run_dir: str | Path, path: str | Path, command: str = "") -> Path:
    """Write the acting networks of run ``run_dir`` (fp16) to ``path`` and ``path.json`` (provenance)."""
    run_dir, path = Path(run_dir), Path(path)
    cfg = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text())["config"])
    blob = torch.load(run_dir / "checkpoint" / "agent.pt", map_location="cpu", weights_only=True)["agent"]
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in blob.items() if k.startswith(KEEP)}
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"config": cfg.to_dict(), "state": state}, path)
    evals = (run_dir / "eval.csv").read_text().strip().splitlines()
    last = dict(zip(evals[0].split(","), evals[-1].split(",")))
    provenance = {"config": cfg.to_dict(), "trained_env_steps": int(last["env_step"]),
                  "final_eval_return": float(last["episode_return"]),
                  "eval_episodes": int(last["eval_episodes"]), "command": command,
                  "stored": "encoder, actor and DR2 mask weights in fp16 (no critic)"}
    Path(f"{path}.json").write_text(json.dumps(provenance, indent=2))
    return path


def load_policy(path: str | Path):
    """The agent stored by :func:`export_policy`, weights back in fp32, in eval mode."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found (export one with export_policy(run_dir, path))")
    blob = torch.load(path, map_location="cpu", weights_only=True)
    cfg = TrainConfig.from_dict(blob["config"])
    agent, _ = _build(cfg)
    missing = agent.load_state_dict({k: v.float() for k, v in blob["state"].items()}, strict=False)
    absent = [k for k in missing.missing_keys if k.startswith(KEEP)]
    if absent or missing.unexpected_keys:
        raise ValueError(f"{path} does not match agent {cfg.agent!r}: missing {absent[:3]}, "
                         f"unexpected {missing.unexpected_keys[:3]}")
    agent.train_config = cfg
    return agent.eval()
