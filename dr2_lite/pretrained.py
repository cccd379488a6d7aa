"""Small policies: a trained run's acting networks in fp16, for notebooks that study a trained agent
(00, 01, 02, 05, 09) and for sharing a trained agent without its replay buffer.

``export_policy(run_dir, path)`` keeps what acting and analysis need (encoder, actor, DR2's mask:
about 6 MB for a DMC sac agent) and drops critic, targets, projector, optimisers and replay, so a
loaded policy acts and can be studied (Grad-CAM of the actor) but its critic is untrained;
``load_policy(path)`` rebuilds the agent. A JSON provenance file beside each export records the run's
config, its final evaluation and the command that trained it.

The *shipped* agents live in ``dr2_lite/data/agents/<agent>-<variant>/<task>/seed<N>/`` (``policy.pt``, its
``policy.pt.json``, and the run's ``eval.csv``, ``train.csv``, ``config.json``, ``status.json``): package
data, so the wheel carries them to installed users; ``data/agents`` in the checkout is a link to that
folder, as ``data/paper`` is. ``scripts/ship_agents.py`` (:mod:`dr2_lite.ship`) puts them there;
:func:`shipped_agent` loads one, and every way it can fail is one line naming the file and the commands
that make it again.
"""
from __future__ import annotations

import hashlib
import json
import shlex
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from .agents import agent_config, agent_spec, make_agent
from .config import BUDGETS, ConfigError, TrainConfig
from .plugin import VARIANTS
from .device import run_bf16, settle_bf16
from .results import write_atomic, write_json_atomic
from .envs import make_env

KEEP = ("encoder.", "actor.", "dr2.mask.")
AGENTS_DIR = Path(__file__).resolve().parent / "data" / "agents"
"""The shipped agents: package data inside ``dr2_lite/`` (in the wheel too); ``data/agents`` in the checkout
links here."""
SHIPPED_BUDGET = "small"
"""The budget the shipped agents were trained at: the notebooks load them there instead of training."""
SHIPPED_FILES = ("policy.pt", "policy.pt.json", "eval.csv", "train.csv", "config.json")
"""What a shipped agent's folder must hold for :func:`shipped_agent` and the notebooks."""


class PolicyFileError(ValueError):
    """A policy file (or its provenance) that cannot be read, or that does not match its agent."""


def _reason(err: BaseException) -> str:
    """``Type: first line of the message``, short: what a one-line error keeps of a library's exception."""
    text = next((line.strip() for line in str(err).splitlines() if line.strip()), "")
    return f"{type(err).__name__}: {text[:160]}" if text else type(err).__name__


def _build(cfg: TrainConfig, bf16: bool | None = None):
    env = make_env(cfg.task, seed=cfg.seed)
    try:
        acfg = settle_bf16(agent_config(cfg.agent, cfg.task, cfg.agent_args, cfg.batch_size), bf16)
        return make_agent(cfg.agent, env, cfg.variant, acfg, cfg.dr2_args), env.name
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
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in blob.items() if k.startswith(KEEP)}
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
                  "stored": "encoder, actor and DR2 mask weights in fp16 (no critic)",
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


# ------------------------------------------------------------------------------- commands
_VARIANT_FLAGS = {"base": [], "dr2": ["--dr2"], "dr2_no_rr": ["--dr2-no-rr"], "dr2_no_mask": ["--dr2-no-mask"]}
_STEP_FLAGS = {"env_steps": "--env-steps", "eval_every": "--eval-every", "eval_episodes": "--eval-episodes",
               "init_agent_steps": "--init-agent-steps", "batch_size": "--batch-size"}


def run_path(agent: str, variant: str, task: str, seed: int, budget: str) -> str:
    """Where ``experiments.trained_agents`` (and the recreate commands) put a run, from the repo root."""
    return f"runs/trained/{budget}/{agent}-{variant}/{task}/seed{seed}"


def train_command(cfg: TrainConfig, out: str) -> str:
    """The ``python -m dr2_lite train`` command line that trains run ``cfg`` into ``out``: the budget,
    and a flag for every field that differs from the budget's default (tests parse it back)."""
    cfg = cfg.resolved()
    default = TrainConfig(agent=cfg.agent, task=cfg.task, budget=cfg.budget).resolved()
    if cfg.replay_size != default.replay_size:
        raise ValueError(f"replay_size {cfg.replay_size} has no train flag; this run has no command line")
    words = ["python", "-m", "dr2_lite", "train", "--agent", cfg.agent, *_VARIANT_FLAGS[cfg.variant],
             "--task", cfg.task, "--seed", str(cfg.seed), "--budget", cfg.budget]
    for name, flag in _STEP_FLAGS.items():
        if getattr(cfg, name) != getattr(default, name):
            words += [flag, str(getattr(cfg, name))]
    for flag, pairs in (("--set", cfg.agent_args), ("--dr2-set", cfg.dr2_args)):
        for key, value in sorted(pairs.items()):
            words += [flag, f"{key}={value if isinstance(value, str) else json.dumps(value)}"]
    if cfg.threads:
        words += ["--threads", str(cfg.threads)]
    if cfg.render_shadow_size is not None:
        words += ["--shadow-size", str(cfg.render_shadow_size)]
    if cfg.device != "auto":
        words += ["--device", cfg.device]
    return shlex.join([*words, "--out", out])


def ship_command(run: str) -> str:
    return shlex.join(["python", "scripts/ship_agents.py", run])


def recreate_hint(variant: str, task: str, seed: int, agent: str = "sac", budget: str = SHIPPED_BUDGET,
                  provenance: dict | None = None) -> str:
    """``recreate it (from the repo root): <train command>, then <ship command>``; the recorded
    commands when a provenance file says how, else those of the default config at ``budget``."""
    if provenance and provenance.get("command") and provenance.get("ship_command"):
        train, ship = provenance["command"], provenance["ship_command"]
    else:
        run = run_path(agent, variant, task, seed, budget)
        cfg = TrainConfig(agent=agent, task=task, variant=variant, seed=seed, budget=budget, threads=1)
        train, ship = train_command(cfg, run), ship_command(run)
    return f"recreate it (from the repo root): `{train}`, then `{ship}`"


# ------------------------------------------------------------------------------- shipped agents
def shipped_dir(variant: str, task: str = "cartpole_swingup", seed: int = 1, agent: str = "sac",
                root: str | Path | None = None) -> Path:
    """``data/agents/<agent>-<variant>/<task>/seed<N>/``: a shipped agent's folder (under ``root`` if given)."""
    return Path(AGENTS_DIR if root is None else root) / f"{agent}-{variant}" / task / f"seed{seed}"


def shipped_path(variant: str, task: str = "cartpole_swingup", seed: int = 1, agent: str = "sac",
                 root: str | Path | None = None) -> Path:
    """The shipped agent's fp16 policy file (``policy.pt`` in :func:`shipped_dir`)."""
    return shipped_dir(variant, task, seed, agent, root) / "policy.pt"


def shipped_missing(variant: str, task: str = "cartpole_swingup", seed: int = 1, agent: str = "sac",
                    root: str | Path | None = None) -> list[Path]:
    """The files of :data:`SHIPPED_FILES` that the shipped agent's folder lacks (empty: all there)."""
    folder = shipped_dir(variant, task, seed, agent, root)
    return [folder / name for name in SHIPPED_FILES if not (folder / name).is_file()]


def shipped_table(root: str | Path | None = None) -> pd.DataFrame:
    """One row per shipped agent under ``root`` (default ``data/agents``), read from its provenance:
    ``agent, variant, task, seed, budget, env_steps, final_return`` (``eval.csv``'s last row, a mean over
    ``eval_episodes``), ``fp32`` and ``fp16`` (that evaluation replayed at shipping), ``max_episode_diff``
    (largest per-episode |fp16 - fp32|), ``policy_mib``, ``command``, ``folder``."""
    root = Path(AGENTS_DIR if root is None else root)
    rows = []
    for meta in sorted(root.glob("*/*/seed*/policy.pt.json")):
        p = read_provenance(meta)
        cfg, ev = p["config"], p.get("final_evaluation", {})
        diff = np.abs(np.subtract(ev["fp16_returns"], ev["fp32_returns"])).max() if ev else np.nan
        rows.append({**{k: cfg[k] for k in ("agent", "variant", "task", "seed", "budget")},
                     "env_steps": p["trained_env_steps"], "final_return": p["final_eval_return"],
                     "eval_episodes": p["eval_episodes"], "fp32": ev.get("fp32_mean", np.nan),
                     "fp16": ev.get("fp16_mean", np.nan), "max_episode_diff": diff,
                     "policy_mib": p["policy_bytes"] / 2**20, "command": p["command"],
                     "folder": meta.parent.relative_to(root).as_posix()})
    columns = ["agent", "variant", "task", "seed", "budget", "env_steps", "final_return", "eval_episodes", "fp32",
               "fp16", "max_episode_diff", "policy_mib", "command", "folder"]
    return pd.DataFrame(rows, columns=columns)


def shipped_agent(variant: str, task: str = "cartpole_swingup", seed: int = 1, agent: str = "sac",
                  budget: str = SHIPPED_BUDGET, root: str | Path | None = None):
    """The shipped ``agent``/``variant`` trained on ``task`` with ``seed`` at ``budget``, loaded from
    ``data/agents`` (:func:`load_policy`) in seconds, with ``run_dir`` (its folder: ``eval.csv``,
    ``train.csv``), ``provenance`` and ``shipped`` (True) set.

    Raises :class:`~dr2_lite.config.ConfigError` (or ``UnknownAgentError``) for a variant, agent or budget
    that does not exist, naming the valid ones and what is shipped; FileNotFoundError when a file is missing
    and :class:`PolicyFileError` when one is unreadable, is not the file its provenance recorded (sha256),
    or holds another run; each one line naming the file and the commands that recreate it."""
    agent_spec(agent)  # an unknown agent: one line listing the valid ones
    for what, value, valid in (("variant", variant, VARIANTS), ("budget", budget, BUDGETS)):
        if value not in valid:
            table = shipped_table(root)
            shipped = ", ".join(f"{r.agent}/{r.variant} {r.task} seed {r.seed} ({r.budget})"
                                for r in table.itertuples()) or "none"
            raise ConfigError(f"unknown {what} {value!r}; valid {what}s: {', '.join(valid)} (shipped agents: "
                              f"{shipped})")
    folder = shipped_dir(variant, task, seed, agent, root)
    path, meta = folder / "policy.pt", folder / "policy.pt.json"
    missing = shipped_missing(variant, task, seed, agent, root)
    if missing:
        names = ", ".join(p.name for p in missing)
        raise FileNotFoundError(f"shipped agent {agent}/{variant} {task} seed {seed}: {names} not found in "
                                f"{folder}; {recreate_hint(variant, task, seed, agent, budget)}")
    provenance = None
    try:
        provenance = read_provenance(meta)
        if provenance.get("policy_sha256") != file_sha256(path):
            raise PolicyFileError(f"{path} is not the file its provenance {meta.name} recorded (sha256 differs)")
        cfg = provenance["config"]
        wanted = {"agent": agent, "variant": variant, "task": task, "seed": seed, "budget": budget}
        found = {k: cfg.get(k) for k in wanted}
        if found != wanted:
            diff = ", ".join(f"{k} {found[k]!r} (wanted {v!r})" for k, v in wanted.items() if found[k] != v)
            raise PolicyFileError(f"{meta} describes another run: {diff}")
        policy = load_policy(path)
        if policy.train_config != TrainConfig.from_dict(cfg):  # fields added since take their defaults on both sides
            raise PolicyFileError(f"{path} holds another config than its provenance {meta.name}")
    except PolicyFileError as err:
        raise PolicyFileError(f"{err}; {recreate_hint(variant, task, seed, agent, budget, provenance)}") from None
    policy.run_dir, policy.shipped = folder, True
    return policy
