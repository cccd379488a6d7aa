"""The one training loop, for every agent and task. ``python -m dr2_lite train`` and notebooks call :func:`train`.

A run folder holds ``config.json``, ``train.csv``, ``eval.csv``, ``checkpoint/`` and, once done,
``status.json``. Rerunning the same command resumes from the last checkpoint (taken at the first
episode end after each evaluation) and gives exactly the rows an uninterrupted run would; a finished
run is not redone; a folder holding a different run's config is refused.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from . import __version__
from .agents import agent_config, agent_spec, make_agent
from .checkpoint import checkpoint_dir, load_checkpoint, save_checkpoint
from .config import ConfigError, TrainConfig, eval_max_env_steps
from .envs import FrameStack, make_env
from .evaluate import evaluate
from .perf import tune_allocator
from .replay import ReplayBuffer
from .results import CsvLog

EVAL_SEED_OFFSET = 10_000
"""The evaluation env of a run with seed ``s`` is seeded ``s + EVAL_SEED_OFFSET`` (apart from training's)."""

# Test hook: exit abruptly (like kill -9) once this env step is reached. Never set it otherwise.
_CRASH_ENV = "DR2_TEST_CRASH_AT_ENV_STEP"


class TrainingDiverged(RuntimeError):
    """A loss became NaN/inf; the last good checkpoint is kept."""


class RunConflict(ValueError):
    """The output folder holds a different run."""


# TrainConfig fields added after runs were written: an older config.json lacks them and means the default.
_ADDED_FIELDS = {"render_shadow_size": None}


def make_eval_env(cfg: TrainConfig, render_size: int, **overrides):
    """The evaluation env of the resolved run ``cfg``: seeded apart from training's env, at the agent's
    ``render_size``, with the run's shadow map and (Atari) evaluation cap; ``overrides`` replace
    :func:`make_env` arguments (e.g. ``shadow_size``)."""
    kwargs = dict(image_size=render_size, mode="eval", eval_max_env_steps=eval_max_env_steps(cfg),
                  shadow_size=cfg.render_shadow_size)
    return make_env(cfg.task, seed=cfg.seed + EVAL_SEED_OFFSET, **{**kwargs, **overrides})


def _comparable(cfg: dict) -> dict:
    return {**_ADDED_FIELDS, **{k: v for k, v in cfg.items() if k not in ("threads",)}}


def _claim(out: Path, cfg: TrainConfig) -> None:
    """Write ``config.json``, or check that the one already there describes this same run."""
    path = out / "config.json"
    mine = cfg.to_dict()
    if path.exists():
        try:
            theirs = json.loads(path.read_text())["config"]
        except (ValueError, KeyError) as err:
            raise RunConflict(f"{path} is not a dr2_lite run config ({err}); choose another --out") from err
        if _comparable(theirs) != _comparable(mine):
            diff = sorted(k for k in set(theirs) | set(mine) if theirs.get(k) != mine.get(k) and k != "threads")
            raise RunConflict(f"{out} holds a different run (differs in: {', '.join(diff)}); "
                              f"choose another --out or delete it")
        return
    out.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"dr2_lite": __version__, "config": mine}, indent=2))
    os.replace(tmp, path)


def _check_finite(logs: dict, env_step: int, out: Path) -> None:
    for key, value in logs.items():
        if not math.isfinite(value):
            raise TrainingDiverged(f"{key} became {value} at env step {env_step}; stopping. The last good "
                                   f"checkpoint in {out / 'checkpoint'} is kept")


def train(cfg: TrainConfig, out: str | Path, progress: bool = True) -> Path:
    """Train (or resume, or skip if finished) the run ``cfg`` in folder ``out``; returns ``out``."""
    cfg = cfg.resolved()
    agent_spec(cfg.agent)  # unknown agent: fail before touching the folder
    acfg = agent_config(cfg.agent, cfg.task, cfg.agent_args, cfg.batch_size)
    out = Path(out)
    if (out / "status.json").exists() and (out / "config.json").exists():
        _claim(out, cfg)
        print(f"{out}: run already finished; nothing to do")
        return out
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    tune_allocator()

    env = make_env(cfg.task, seed=cfg.seed, image_size=acfg.render_size, mode="train",
                   shadow_size=cfg.render_shadow_size)
    eval_env = make_eval_env(cfg, acfg.render_size)
    torch.manual_seed(cfg.seed)
    agent = make_agent(cfg.agent, env, cfg.variant, acfg, cfg.dr2_args)
    _claim(out, cfg)

    repeat = env.action_repeat
    total_agent_steps = math.ceil(cfg.env_steps / repeat)
    transitions = min(cfg.replay_size, total_agent_steps)
    replay = ReplayBuffer(transitions + transitions // 50 + 2, env.frame_shape, env.action_shape,
                          env.frame_stack, np.float32 if env.kind == "continuous" else np.int64, seed=cfg.seed)
    rng = np.random.default_rng(cfg.seed + 1)  # uniform exploration actions
    train_log, eval_log = CsvLog(out / "train.csv"), CsvLog(out / "eval.csv")
    ident = dict(agent=cfg.agent, variant=cfg.variant, task=cfg.task, seed=cfg.seed)

    state = dict(agent_step=0, episode=0, next_eval=0, next_checkpoint=cfg.eval_every)
    ckpt = checkpoint_dir(out)
    if ckpt is not None:
        state = load_checkpoint(ckpt, agent, replay)
        rng.bit_generator.state = state.pop("rng")
        env.set_state(state.pop("env"))
    resumed_at = state["agent_step"] * repeat
    train_log.truncate(resumed_at if ckpt else -1)
    eval_log.truncate(resumed_at if ckpt else -1)
    crash_at = int(os.environ.get(_CRASH_ENV, "0")) or None

    def run_eval(env_step: int) -> None:
        t0 = time.time()
        returns = evaluate(agent, eval_env, cfg.eval_episodes, seed=cfg.seed * 100_000 + env_step)
        eval_log.append({**ident, "env_step": env_step, "episode_return": float(returns.mean()),
                         "return_std": float(returns.std()), "eval_episodes": cfg.eval_episodes,
                         "budget": cfg.budget, "eval_s": round(time.time() - t0, 2)})
        bar.set_postfix_str(f"eval {returns.mean():.1f}", refresh=False)

    bar = tqdm(total=total_agent_steps * repeat, initial=resumed_at, unit=" env step", disable=not progress,
               desc=f"{cfg.agent}/{cfg.variant} {cfg.task} s{cfg.seed}", dynamic_ncols=True,
               mininterval=0.5 if sys.stderr.isatty() else 30.0)
    stack = FrameStack(env.frame_stack)
    obs, sums, n_updates, t_start, ep_return = None, {}, 0, time.time(), 0.0
    if state["next_eval"] == 0:
        run_eval(0)
        state["next_eval"] = cfg.eval_every
    while state["agent_step"] < total_agent_steps:
        if obs is None:
            frame = env.reset()
            obs = stack.reset(frame)
            replay.start_episode(frame)
            ep_return = 0.0
        if state["agent_step"] < cfg.init_agent_steps:
            action = env.random_action(rng)
        else:
            action = agent.act(obs)
        step = env.step(action)
        replay.add(action, step.reward, step.frame, terminal=step.terminal, episode_end=step.last)
        obs = stack.push(step.frame)
        ep_return += step.reward
        state["agent_step"] += 1
        env_step = state["agent_step"] * repeat
        bar.update(repeat)

        if state["agent_step"] > cfg.init_agent_steps:
            logs = agent.update(replay, cfg.batch_size, env_step=env_step)
            _check_finite(logs, env_step, out)
            for k, v in logs.items():  # some logs (DR2's meta step) come only every few updates
                total, count = sums.get(k, (0.0, 0))
                sums[k] = (total + v, count + 1)
            n_updates += 1
        finished = state["agent_step"] >= total_agent_steps
        if env_step >= state["next_eval"] or finished:
            run_eval(env_step)
            state["next_eval"] += cfg.eval_every
        if step.last:
            state["episode"] += 1
            elapsed = time.time() - t_start
            train_log.append({**ident, "env_step": env_step, "agent_step": state["agent_step"],
                              "episode": state["episode"], "episode_return": ep_return, "budget": cfg.budget,
                              "updates": n_updates, "wall_s": round(elapsed, 2),
                              **{k: total / count for k, (total, count) in sums.items()}})
            bar.set_postfix_str(f"return {ep_return:.1f}, {n_updates / max(elapsed, 1e-9):.2f} upd/s")
            obs, sums, n_updates, t_start = None, {}, 0, time.time()
        if (step.last and env_step >= state["next_checkpoint"]) or finished:
            state["next_checkpoint"] = env_step + cfg.eval_every
            save_checkpoint(out, agent, replay, {**state, "rng": rng.bit_generator.state, "env": env.get_state()})
        if crash_at is not None and env_step >= crash_at:
            os._exit(3)
    bar.close()
    (out / "status.json").write_text(json.dumps({"finished": True, "env_steps": state["agent_step"] * repeat}))
    env.close()
    eval_env.close()
    return out


def check_config(cfg: TrainConfig) -> TrainConfig:
    """Validate a config without building anything (fast errors for the CLI)."""
    cfg = cfg.resolved()
    agent_spec(cfg.agent)
    try:
        agent_config(cfg.agent, cfg.task, cfg.agent_args, cfg.batch_size)
    except TypeError as err:
        raise ConfigError(str(err)) from err
    return cfg
