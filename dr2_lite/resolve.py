"""A run's configuration, resolved in one place: what the trainer, the sweep, the API, the benchmark and the
readers of finished runs (shipped policies, the lab's readings) all call.

:func:`resolve` takes a :class:`TrainConfig` as a person wrote it and returns a :class:`RunSetup`: the
TrainConfig with the budget's defaults filled in and every field checked (``TrainConfig.resolved``), its
``agent_args`` and ``dr2_args`` converted to their fields' types (``"False"`` -> False), and the agent's
config (:func:`agent_config`: the paper's defaults, then the task's overrides, then the run's batch and the
user's overrides). :func:`build_agent` builds the run's agent from it. Nothing here builds an environment or
writes a file, so every mistake in a command is reported before any work starts.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from .agents import AGENTS, UnknownAgentError, agent_spec, make_agent, mismatch_error
from .config import ConfigError, TrainConfig
from .device import settle_bf16
from .envs import task_kind
from .lab import is_lab_task
from .overrides import apply_overrides, typed_overrides
from .dr2_config import DR2Config


@dataclass(frozen=True)
class RunSetup:
    """One run, resolved: ``cfg`` (every field filled in, checked and typed) and ``agent_cfg``, the agent's
    config dataclass in force (``bf16_convs`` may still be ``auto``: :func:`build_agent` settles it)."""

    cfg: TrainConfig
    agent_cfg: object


LAB_ONLY_FIELDS = ("state_encoder", "state_hidden_dim")
"""Agent config fields that mean something on the confounder lab's state tasks only (``nets.StateEncoder``):
set for a pixel task they would be ignored, so :func:`resolve` refuses them there."""


def agent_config(name: str, task: str | None, agent_args: dict | None = None, batch_size: int | None = None):
    """The config of agent ``name`` for ``task``: the paper's defaults, the task's overrides (the state
    overrides on a confounder-lab task; none for ``task=None``, the benchmark's stand-in env), then
    ``batch_size`` and the user's ``agent_args``."""
    spec = agent_spec(name)
    if task is not None and is_lab_task(task):
        if spec.state_overrides is None:
            states = ", ".join(n for n, s in AGENTS.items() if s.state_overrides is not None)
            raise UnknownAgentError(f"agent {name!r} learns from pixels only; the confounder lab's state task "
                                    f"{task!r} takes: {states}")
        cfg = apply_overrides(spec.config(), spec.state_overrides)
    else:
        cfg = apply_overrides(spec.config(), spec.task_overrides.get(task, {}))
    if batch_size is not None:
        cfg = apply_overrides(cfg, {"batch_size": batch_size})
    return apply_overrides(cfg, agent_args or {})


def resolve(cfg: TrainConfig) -> RunSetup:
    """The run ``cfg`` resolved and validated without building anything (fast errors for the CLI): a
    :class:`ConfigError` (or :class:`UnknownAgentError`) naming what is wrong."""
    cfg = cfg.resolved()
    spec = agent_spec(cfg.agent)
    if cfg.variant == "base" and cfg.dr2_args:
        raise ConfigError(f"DR2 settings ({', '.join(sorted(cfg.dr2_args))}) given for the base agent, which has no "
                          f"DR2: add --dr2, --dr2-no-rr or --dr2-no-mask, or drop --dr2-set")
    cfg = dataclasses.replace(cfg, agent_args=typed_overrides(spec.config, cfg.agent_args),
                              dr2_args=typed_overrides(DR2Config, cfg.dr2_args))
    if "batch_size" in cfg.agent_args:  # one source of truth: the update samples TrainConfig.batch_size
        raise ConfigError(f"batch_size is set by --batch-size N (batch_size=N in Python: TrainConfig.batch_size, "
                          f"which the budget sets and every update samples), not by --set, got --set "
                          f"batch_size={cfg.agent_args['batch_size']}")
    if spec.kind != task_kind(cfg.task):
        raise mismatch_error(cfg.agent, cfg.task, task_kind(cfg.task))
    lab_only = sorted(set(cfg.agent_args) & set(LAB_ONLY_FIELDS))
    if lab_only and not is_lab_task(cfg.task):
        raise ConfigError(f"{', '.join(lab_only)} set for {cfg.task!r}, which is read from pixels: these fields place the "
                          f"encoder (and an input-site mask) on the confounder lab's state vectors only, "
                          f"tasks named <dmc task>-states[+<kind><k>]...")
    try:
        acfg = agent_config(cfg.agent, cfg.task, cfg.agent_args, cfg.batch_size)
        DR2Config.for_variant(cfg.variant, **cfg.dr2_args)  # its ranges
    except (TypeError, ValueError) as err:  # a pixel-only agent on a lab task too
        raise ConfigError(str(err)) from err
    return RunSetup(cfg, acfg)


def check_config(cfg: TrainConfig) -> TrainConfig:
    """``resolve(cfg).cfg``: the run's TrainConfig resolved, checked and typed."""
    return resolve(cfg).cfg


def build_agent(cfg: TrainConfig, env, started_bf16: bool | None = None, device=None, agent_cfg=None):
    """The agent of run ``cfg`` (one resolved, or read back from a run's ``config.json``) for ``env``
    (:func:`dr2_lite.agents.make_agent` with :func:`agent_config`), on ``device`` (None: the CPU), with
    ``bf16_convs=auto`` settled as the run first settled it (``started_bf16``, :func:`dr2_lite.device.run_bf16`)
    or, for a run not begun, as is native on ``device``. ``agent_cfg``: the run's :func:`agent_config` where the
    caller has it already (None: computed here)."""
    if agent_cfg is None:
        agent_cfg = agent_config(cfg.agent, cfg.task, cfg.agent_args, cfg.batch_size)
    acfg = settle_bf16(agent_cfg, started_bf16, device)
    return make_agent(cfg.agent, env, cfg.variant, acfg, cfg.dr2_args, device)
