"""The catalogue of shipped agents: trained runs kept in the package, so that notebooks load them in seconds.

They live in ``dr2_lite/data/agents/<agent>-<variant>/<task>/seed<N>/`` (``policy.pt``, its ``policy.pt.json``,
and the run's ``eval.csv``, ``train.csv``, ``config.json``, ``status.json``): package data, so the wheel
carries them to installed users; ``data/agents`` in the checkout is a link to that folder, as ``data/paper``
is. ``scripts/ship_agents.py`` (:mod:`dr2_lite.ship`) puts them there; :func:`shipped_agent` loads one
(:func:`dr2_lite.pretrained.load_policy`), and every way it can fail is one line naming the file and the
commands that make it again (:func:`recreate_hint`); :func:`shipped_table` lists them and
:func:`write_readme` writes ``data/agents/README.md`` from their provenance files.
"""
from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
import pandas as pd

from .agents import agent_spec
from .config import BUDGETS, ConfigError, TrainConfig
from .dr2_config import VARIANTS
from .pretrained import PolicyFileError, file_sha256, load_policy, read_provenance

AGENTS_DIR = Path(__file__).resolve().parent / "data" / "agents"
"""The shipped agents: package data inside ``dr2_lite/`` (in the wheel too); ``data/agents`` in the checkout
links here."""
SHIPPED_BUDGET = "small"
"""The budget the shipped agents were trained at: the notebooks load them there instead of training."""
SHIPPED_SEED = 10
"""The seed of the shipped pair: the pre-registered comparison's seed-10 runs (``sac`` and ``sac + DR2`` on
cartpole_swingup at ``small``, one AVX2 AMD EPYC; ``data/results/preregistered_cartpole_small``), the latest
pair whose checkpoints were at hand when the policies were re-exported with DR2's projector."""
SHIPPED_FILES = ("policy.pt", "policy.pt.json", "eval.csv", "train.csv", "config.json")
"""What a shipped agent's folder must hold for :func:`shipped_agent` and the notebooks."""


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
def shipped_dir(variant: str, task: str = "cartpole_swingup", seed: int = SHIPPED_SEED, agent: str = "sac",
                root: str | Path | None = None) -> Path:
    """``data/agents/<agent>-<variant>/<task>/seed<N>/``: a shipped agent's folder (under ``root`` if given)."""
    return Path(AGENTS_DIR if root is None else root) / f"{agent}-{variant}" / task / f"seed{seed}"


def shipped_path(variant: str, task: str = "cartpole_swingup", seed: int = SHIPPED_SEED, agent: str = "sac",
                 root: str | Path | None = None) -> Path:
    """The shipped agent's fp16 policy file (``policy.pt`` in :func:`shipped_dir`)."""
    return shipped_dir(variant, task, seed, agent, root) / "policy.pt"


def shipped_missing(variant: str, task: str = "cartpole_swingup", seed: int = SHIPPED_SEED, agent: str = "sac",
                    root: str | Path | None = None) -> list[Path]:
    """The files of :data:`SHIPPED_FILES` that the shipped agent's folder lacks (empty: all there)."""
    folder = shipped_dir(variant, task, seed, agent, root)
    return [folder / name for name in SHIPPED_FILES if not (folder / name).is_file()]


def shipped_table(root: str | Path | None = None) -> pd.DataFrame:
    """One row per shipped agent under ``root`` (default ``data/agents``), read from its provenance:
    ``agent, variant, task, seed, budget, env_steps, final_return`` (``eval.csv``'s last row, a mean over
    ``eval_episodes``), ``fp32`` and ``fp16`` (that evaluation replayed at shipping), ``max_episode_diff``
    (largest per-episode |fp16 - fp32|), ``policy_mib``, ``command``, ``folder``, ``trained_in`` (the run
    folder it was shipped from, from ``runs/`` on) and ``cpu`` (where shipping replayed it)."""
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
                     "folder": meta.parent.relative_to(root).as_posix(),
                     "trained_in": _from_runs(p.get("shipped_from", "")), "cpu": ev.get("cpu", "")})
    columns = ["agent", "variant", "task", "seed", "budget", "env_steps", "final_return", "eval_episodes", "fp32",
               "fp16", "max_episode_diff", "policy_mib", "command", "folder", "trained_in", "cpu"]
    return pd.DataFrame(rows, columns=columns)


def _from_runs(path: str) -> str:
    """``.../runs/prereg-s10/sac-dr2/...`` -> ``runs/prereg-s10/sac-dr2/...`` (the checkout's own part)."""
    parts = Path(path).parts
    return Path(*parts[parts.index("runs"):]).as_posix() if "runs" in parts else path


def shipped_agent(variant: str, task: str = "cartpole_swingup", seed: int = SHIPPED_SEED, agent: str = "sac",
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


def write_readme(root: str | Path | None = None) -> Path:
    """``root/README.md``: one line per shipped agent, every number read from its provenance file."""
    root = Path(AGENTS_DIR if root is None else root)
    rows = [f"| `{r.folder}/` | `{r.command}` | `{r.trained_in}/` on {r.cpu or 'an unrecorded CPU'} | "
            f"`{r.budget}`: {r.env_steps} env steps | {r.final_return:.1f} "
            f"(mean of {r.eval_episodes} episodes) | {r.fp32:.1f} | {r.fp16:.1f} | {r.max_episode_diff:.2f} | "
            f"{r.policy_mib:.2f} MiB |" for r in shipped_table(root).itertuples()]
    text = "\n".join([
        "# data/agents/: trained agents, shipped so that notebooks load them in seconds",
        "",
        "Written by `scripts/ship_agents.py` (`dr2_lite/ship.py`) from each agent's `policy.pt.json`; do not edit.",
        "Each folder holds `policy.pt` (encoder, actor, DR2's mask and online projector in fp16: no critic, no",
        "replay), its provenance `policy.pt.json` (config, commands, per-episode returns of the final evaluation",
        "replayed with the fp32 checkpoint and with the fp16 policy), and the run's `eval.csv`, `train.csv`,",
        "`config.json` and `status.json`. Load one with `dr2_lite.catalogue.shipped_agent(variant)`.",
        "",
        "Final return: the run's last `eval.csv` row. fp32: its checkpoint evaluated again on those episodes",
        "(shipping refuses a run where this differs). fp16: the shipped policy on the same episodes.",
        "",
        "The command is the `train` line that makes the same run (same config, same code path); the run",
        "itself was trained in the folder named beside it (a sweep's, for the pre-registered comparison's pair).",
        "",
        "| folder | command that trains it | trained in | budget | final return | fp32 again | fp16 | largest "
        "episode difference fp16 vs fp32 | policy size |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        "To ship again after training: `python scripts/ship_agents.py RUN_DIR...` (from the repo root).",
        "",
    ])
    root.mkdir(parents=True, exist_ok=True)
    (root / "README.md").write_text(text)
    return root / "README.md"
