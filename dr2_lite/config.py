"""Run configuration and the ``ci | small | full`` budgets.

One switch, ``DR2_BUDGET`` (or ``--budget``), sizes every experiment; the code path is the same at
every budget. Step counts are **environment steps** (``env_step``) unless a name says ``agent``:
an agent step is ``action_repeat`` env steps.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
from dataclasses import dataclass, field

from .atari import ATARI_GAMES
from .device import check_device_name
from .lab import is_lab_task
from .ranges import ConfigError, check_fields

BUDGETS = ("ci", "small", "full")

# Per-budget defaults for TrainConfig fields left as None. ``full`` is the paper protocol
# (PlayVirtual: 100k env steps, evaluation every 5000 env steps over 10 episodes, 1000 random agent
# steps first). ``small`` is what this 2-core CPU affords for an honest small-budget experiment;
# ``ci`` only exercises every code path.
BUDGET_DEFAULTS = {
    "ci": dict(env_steps=2000, eval_every=1000, eval_episodes=1, init_agent_steps=100, batch_size=32),
    "small": dict(env_steps=40_000, eval_every=4000, eval_episodes=5, init_agent_steps=1000, batch_size=128),
    "full": dict(env_steps=100_000, eval_every=5000, eval_episodes=10, init_agent_steps=1000, batch_size=None),
}

# Atari-100k (``atari.py``), chosen by TrainConfig.resolved() when the task is an Atari game. Counts are
# still ENV steps (frames): "100k" on Atari is 100k AGENT steps = 400k env steps at frame skip 4
# (baselines.md §2). ``full`` is SPR's protocol: 2000 uniform-random agent steps first, evaluation at
# step 0 and at the end only, over 100 episodes (mila-iqia/spr:scripts/run.py:78,119,124-128). ``small``
# (a quarter of the run, 10 evaluation episodes) and ``ci`` are sized for this 2-core CPU.
BUDGET_DEFAULTS_ATARI = {
    "ci": dict(env_steps=2000, eval_every=2000, eval_episodes=1, init_agent_steps=100, batch_size=32),
    "small": dict(env_steps=100_000, eval_every=50_000, eval_episodes=10, init_agent_steps=1600, batch_size=None),
    "full": dict(env_steps=400_000, eval_every=400_000, eval_episodes=100, init_agent_steps=2000, batch_size=None),
}
# Cap on ONE Atari evaluation episode, in env steps (frames). The protocol's cap is 108k frames (27k agent
# steps, spr:src/rlpyt_atari_env.py:76); ``ci`` cuts evaluation episodes at 2000 frames so a smoke run
# stays short (an untrained Pong agent plays ~3-4k agent steps per game). DMC ignores it.
ATARI_EVAL_MAX_ENV_STEPS = {"ci": 2000, "small": 108_000, "full": 108_000}


# The confounder lab (``lab.py``: DMC tasks from state vectors, no rendering). ``small`` is sized so that
# the base clearly learns cartpole_swingup on the training distribution within a few minutes on one
# core (measured: docs/performance.md), with 250 random agent steps first instead of 1000 (state-based
# SAC needs no long warm-up of pixel statistics); ``full`` is DMC's pixel protocol length. ``small``
# evaluates every 8000 env steps (0, 8k, 16k, 24k): each evaluation plays 5 episodes on each of the two
# distributions, so at every 4000 it took 28 % of a run. Evaluation leaves the training RNG streams alone,
# so runs made at 4000 (``data/results/lab_small``) end on the same returns.
BUDGET_DEFAULTS_LAB = {
    "ci": BUDGET_DEFAULTS["ci"],
    "small": dict(env_steps=24_000, eval_every=8000, eval_episodes=5, init_agent_steps=250, batch_size=128),
    "full": dict(env_steps=100_000, eval_every=5000, eval_episodes=10, init_agent_steps=1000, batch_size=None),
}


def budget_defaults(task: str, budget_name: str) -> dict:
    """The budget's defaults for a task: :data:`BUDGET_DEFAULTS_ATARI` for Atari games,
    :data:`BUDGET_DEFAULTS_LAB` for the confounder lab's state tasks, else DMC's."""
    if task in ATARI_GAMES:
        return BUDGET_DEFAULTS_ATARI[budget_name]
    return (BUDGET_DEFAULTS_LAB if is_lab_task(task) else BUDGET_DEFAULTS)[budget_name]


def eval_max_env_steps(cfg) -> int | None:
    """The evaluation-episode cap (env steps) of a resolved TrainConfig: Atari only, else None."""
    return ATARI_EVAL_MAX_ENV_STEPS[cfg.budget] if cfg.task in ATARI_GAMES else None


def int_at_least(low: int):
    """An argparse ``type`` for whole numbers >= ``low`` (``--seed``: 0, ``--jobs``: 1), whose refusal
    argparse prints in one line naming the flag."""
    what = "a positive integer" if low == 1 else "a non-negative integer" if low == 0 else f"an integer >= {low}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return value

    parse.__name__ = what  # argparse names the type by it in some messages
    return parse


def budget(default: str = "small") -> str:
    """The budget in force: ``$DR2_BUDGET`` if set, else ``default``; checked against :data:`BUDGETS`."""
    value = os.environ.get("DR2_BUDGET", default).strip().lower() or default
    if value not in BUDGETS:
        raise ConfigError(f"DR2_BUDGET must be one of {', '.join(BUDGETS)}, got {value!r}")
    return value


HOW_NOT_WHICH = ("threads", "device", "checkpoint_every")
"""TrainConfig fields that say how a run is computed, not which run it is: a resume may change them, and
they name no folder of their own (``experiments.run_label``)."""

@dataclass
class TrainConfig:
    """Everything that defines a training run. ``None`` fields take the budget's default."""

    agent: str = "sac"
    """Agent name from the registry (``python -m dr2_lite agents``)."""
    task: str = "cartpole_swingup"
    """Task name (``domain_task`` for DMC, a Table 1 game such as ``Pong`` for Atari)."""
    variant: str = "base"
    """``base``, ``dr2``, ``dr2_no_rr`` or ``dr2_no_mask``."""
    seed: int = 1
    budget: str = field(default_factory=budget)
    """``ci``, ``small`` or ``full``; sets the None fields below."""
    env_steps: int | None = None
    """Training length in ENVIRONMENT steps (= agent steps x action repeat), as DMC-100k counts;
    on Atari env steps are frames, so Atari-100k is 400k."""
    eval_every: int | None = None
    """Evaluate every this many environment steps (and at the end)."""
    checkpoint_every: int | None = None
    """Save a checkpoint to resume from at the first episode end after every this many environment steps;
    None: after every evaluation (``eval_every``). Like ``threads``, not part of the run's identity: a
    resumed run gives the rows an uninterrupted one would, whatever the checkpoints. For runs longer than
    a sitting whose evaluations are far apart (``full`` Atari evaluates at 0 and 400k frames only)."""
    eval_episodes: int | None = None
    """Episodes per evaluation, deterministic actions (paper protocol: 10)."""
    init_agent_steps: int | None = None
    """AGENT steps of uniform random actions before updates start (CURL: 1000)."""
    batch_size: int | None = None
    """Update batch; None at the ``full`` budget means the agent's paper value."""
    replay_size: int = 100_000
    """Replay capacity in transitions (CURL/PlayVirtual: 100k)."""
    agent_args: dict = field(default_factory=dict)
    """Overrides of the agent's config dataclass fields."""
    dr2_args: dict = field(default_factory=dict)
    """Overrides of DR2Config fields (beta_rr, meta_every, meta_mode, ...)."""
    threads: int | None = None
    """torch intra-op threads; None keeps torch's default."""
    device: str = "auto"
    """Where the networks run: ``auto`` (the first CUDA GPU torch sees, else the CPU), ``cpu``, ``cuda`` or
    ``cuda:N`` (``dr2_lite.device``). Like ``threads``, not part of the run's identity: a run resumes on
    any device."""
    render_shadow_size: int | None = None
    """DMC only: MuJoCo's shadow-map size for training and evaluation frames. None keeps dm_control's
    2048 (the paper's pixels); 256 makes an agent step (mostly rendering) 1.6-2x faster for under 0.1
    intensity levels of difference on average (docs/implementation-details.md)."""

    def resolved(self) -> TrainConfig:
        """A copy with the budget's defaults filled in, validated."""
        check_device_name(self.device)  # named with its valid values, before the type check would name it
        check_fields(self)  # every field of its type (``env_steps="1000"`` is refused here), floats finite
        if self.budget not in BUDGETS:
            raise ConfigError(f"budget must be one of {', '.join(BUDGETS)}, got {self.budget!r}")
        filled = {k: v for k, v in budget_defaults(self.task, self.budget).items() if getattr(self, k) is None}
        cfg = dataclasses.replace(self, **filled)
        if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int) or cfg.seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {cfg.seed!r}")
        for name in ("env_steps", "eval_every", "eval_episodes", "replay_size"):
            if getattr(cfg, name) <= 0:
                raise ConfigError(f"{name} must be positive, got {getattr(cfg, name)}")
        if cfg.checkpoint_every is not None and cfg.checkpoint_every <= 0:
            raise ConfigError(f"checkpoint_every must be positive (or None: after every evaluation), "
                              f"got {cfg.checkpoint_every}")
        if cfg.init_agent_steps < 0:
            raise ConfigError(f"init_agent_steps must be >= 0, got {cfg.init_agent_steps}")
        if cfg.render_shadow_size is not None:
            if cfg.task in ATARI_GAMES:
                raise ConfigError(f"render_shadow_size is a MuJoCo rendering option; {cfg.task} is an Atari game")
            if cfg.render_shadow_size <= 0:
                raise ConfigError(f"render_shadow_size must be positive, got {cfg.render_shadow_size}")
        check_device_name(cfg.device)
        if cfg.threads is not None and cfg.threads < 1:
            raise ConfigError(f"threads must be positive (or None: torch's default), got {cfg.threads}")
        if cfg.batch_size is not None and cfg.batch_size < 2:
            raise ConfigError(f"batch_size must be >= 2, got {cfg.batch_size}")
        return cfg

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"unknown config keys: {', '.join(sorted(unknown))}")
        return cls(**d)
