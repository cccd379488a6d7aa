"""The one training loop, for every agent and task: :func:`train_loop`, which ``python -m dr2_lite train`` and
``dr2.train`` (``api.py``) call.

A run folder holds ``config.json`` (the run's TrainConfig, the resolved agent and DR2 configs, and the
code and machine that wrote it), ``train.csv``, ``eval.csv``, ``mask.csv`` (DR2's mask weights at every
evaluation, with a mask), ``meta_grad.csv`` (what the mask's meta step saw since the previous evaluation,
per mask dimension: ``DR2.drain_meta_window``), ``checkpoint/``, ``run.lock`` and, once done, ``status.json``. Rerunning the
same command resumes from the last checkpoint (taken at the first episode end after each evaluation, or
after every ``checkpoint_every`` env steps) and gives exactly the rows an uninterrupted run would; a
finished run is not redone. Refused, with the folder left as it was: a folder holding a different run (or
the same run under other agent/DR2 defaults), by its ``config.json`` or by the run its checkpoint records
(``checkpoint/run.json``), a folder another process is training in, and a folder whose rows have no
checkpoint to resume them from (starting over would delete them). Everything that can be checked before
work starts is checked before the folder is written: the config (every field's range), then the folder's
lock, then the checkpoint's run; ``config.json`` is written only after all of them, and a folder this
call created is removed again if it fails before writing anything else.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from .version import __version__
from .checkpoint import checkpoint_dir, load_checkpoint, save_checkpoint
from .config import TrainConfig, eval_max_env_steps
from .envs import FrameStack, make_env
from .identity import (RunConflict, check_checkpoint_run, check_same_run, checkpoint_every,  # noqa: F401 (RunConflict: raised here, caught by its callers)
                       rows_without_checkpoint, run_identity, run_record)
from .tblog import TensorBoardLog, require_tensorboard
from .lab import is_lab_task
from .evaluate import evaluate, evaluate_episodes
from .perf import tune_allocator
from .replay import PrioritizedReplayBuffer, ReplayBuffer
from .results import CsvLog, run_finished, write_json_atomic
from .device import describe, on_device, resolve_device, run_bf16
from .resolve import RunSetup, build_agent, resolve
from .runfolder import FolderLock, provenance

EVAL_SEED_OFFSET = 10_000
"""The evaluation env of a run with seed ``s`` is seeded ``s + EVAL_SEED_OFFSET`` (apart from training's)."""



class TrainingDiverged(RuntimeError):
    """A loss or an action became NaN/inf; the last good checkpoint, if any, is kept."""


def make_eval_env(cfg: TrainConfig, render_size: int, **overrides):
    """The evaluation env of the resolved run ``cfg``: seeded apart from training's env, at the agent's
    ``render_size``, with the run's shadow map and (Atari) evaluation cap; ``overrides`` replace
    :func:`make_env` arguments (e.g. ``shadow_size``)."""
    kwargs = dict(image_size=render_size, mode="eval", eval_max_env_steps=eval_max_env_steps(cfg),
                  shadow_size=cfg.render_shadow_size)
    return make_env(cfg.task, seed=cfg.seed + EVAL_SEED_OFFSET, **{**kwargs, **overrides})


def _computed_on(agent) -> dict:
    """Where a run computes, for its provenance: the device, and whether the convs run in bf16 (DMC agents:
    what ``bf16_convs=auto`` chose there)."""
    where = {"device": describe(agent.device)}
    if hasattr(agent.cfg, "bf16_convs"):
        where["bf16_convs"] = bool(agent.cfg.bf16_convs)
    return where


def _diverged(what: str, value, env_step: int, out: Path) -> TrainingDiverged:
    """The error that stops a run at ``env_step`` because ``what`` became ``value`` (NaN/inf), saying what is
    kept in ``out`` and what the same command will do."""
    ckpt = checkpoint_dir(out)
    if ckpt is not None:
        kept = (f"The last good checkpoint ({ckpt}) is kept: the same command resumes from it, and most likely "
                f"diverges again")
    else:
        kept = ("No checkpoint had been written yet, so there is none to resume from: the same command starts "
                "the run over, and most likely diverges again")
    return TrainingDiverged(f"{what} became {value} at env step {env_step}; stopping. {kept}; to try other "
                            f"settings, choose another --out")


def _check_finite(logs: dict, env_step: int, out: Path) -> None:
    for key, value in logs.items():
        if not math.isfinite(value):
            raise _diverged(key, value, env_step, out)


def _check_action(action, env_step: int, out: Path) -> None:
    """Stop (:class:`TrainingDiverged`) on a NaN/inf action before the env is stepped with it (the
    networks diverged between two logged losses, e.g. under a huge learning rate)."""
    values = np.asarray(action)
    if values.dtype.kind == "f" and not np.isfinite(values).all():
        bad = values[~np.isfinite(values)].flat[0]
        raise _diverged("the policy's action", float(bad), env_step, out)


def _finished(out: Path, record: dict) -> bool:
    """Whether ``out`` holds this run, finished (refuses another run's folder)."""
    if not (out / "config.json").exists():
        return False
    check_same_run(out, record)
    if run_finished(out):
        print(f"{out}: run already finished; nothing to do")
        return True
    return False


def train_loop(cfg: TrainConfig, out: str | Path, progress: bool = True,
               on_step: Callable[[int], None] | None = None, tensorboard: bool = False) -> Path:
    """Train (or resume, or skip if finished) the run ``cfg`` in folder ``out``; returns ``out``.

    ``tensorboard``: also write the CSVs' scalars under ``out/tensorboard`` (:mod:`dr2_lite.tblog`; a
    logging choice, not part of the run: a run may resume with it on or off).

    ``on_step(env_step)``, if given, is called after every agent step, once its logging and any
    checkpoint are done (a progress sink, or a fault injected by the tests: ``tests/crashing_cli.py``)."""
    setup = resolve(cfg)  # every field in its range: nothing is built or written before
    cfg = setup.cfg
    if tensorboard:
        require_tensorboard()  # fails before anything is built
    record = run_record(cfg, setup.agent_cfg)
    out = Path(out)
    if _finished(out, record):
        return out
    device = resolve_device(cfg.device)  # a CUDA device that is not there fails before anything is built
    created = next((p for p in (*reversed(out.absolute().parents), out.absolute()) if not p.exists()), None)
    out.mkdir(parents=True, exist_ok=True)
    with FolderLock(out / "run.lock", "training", "wait for it to end, or choose another --out"):
        try:  # the lock first: a second trainer is refused before anything is built
            if _finished(out, record):  # again: another process may have finished it meanwhile
                return out
            ckpt = checkpoint_dir(out)
            if ckpt is not None:
                check_checkpoint_run(out, ckpt, record)  # with or without config.json: only this run resumes it
            reason = None if ckpt else rows_without_checkpoint(out, cfg)
            if reason:
                raise RunConflict(reason)
            _build_and_train(setup, record, out, ckpt, device, progress, on_step, tensorboard)
        except BaseException:
            if created is not None:
                _remove_if_untouched(out, created)
            raise
    return out


def _remove_if_untouched(out: Path, created: Path) -> None:
    """Remove the folder ``out`` that this call created (from ``created``, its first missing ancestor, down)
    while it holds nothing but the lock: a refused or failed start leaves no folder behind."""
    out = out.absolute()
    if [p.name for p in out.iterdir()] != ["run.lock"]:
        return
    (out / "run.lock").unlink()
    for folder in (out, *out.parents):
        try:
            folder.rmdir()
        except OSError:
            return
        if folder == created:
            return


def _build_and_train(setup: RunSetup, record: dict, out: Path, ckpt: Path | None, device, progress: bool,
                     on_step, tensorboard: bool) -> None:
    """Build the envs and the agent, write ``config.json`` if the folder has none (the command is known to be
    this folder's run by now), and train, in a folder this process holds."""
    cfg, acfg = setup.cfg, setup.agent_cfg
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    tune_allocator()
    env = make_env(cfg.task, seed=cfg.seed, image_size=acfg.render_size, mode="train",
                   shadow_size=cfg.render_shadow_size)
    eval_env = train_dist_env = None
    try:
        eval_env = make_eval_env(cfg, acfg.render_size)
        # A lab task's evaluation episodes flip its spurious dimensions; this env scores the training distribution.
        train_dist_env = make_eval_env(cfg, acfg.render_size, mode="train") if is_lab_task(cfg.task) else None
        torch.manual_seed(cfg.seed)
        agent = build_agent(cfg, env, run_bf16(out), device, acfg)
        record["provenance"].update(_computed_on(agent))
        if not (out / "config.json").exists():
            write_json_atomic(out / "config.json", record)
        _train(cfg, out, env, eval_env, agent, ckpt, progress, train_dist_env, on_step, tensorboard,
               run_identity(record))
    finally:
        for e in (env, eval_env, train_dist_env):
            if e is not None:
                e.close()


def _mask_row(agent) -> dict:
    """DR2's mask weights, one column per representation dimension (``mask.csv``); empty without a mask."""
    omega = None if getattr(agent, "dr2", None) is None else agent.dr2.weights()
    return {} if omega is None else {f"w{i}": float(w) for i, w in enumerate(omega)}


def make_replay(env, agent, capacity: int, total_agent_steps: int, seed: int) -> ReplayBuffer:
    """The run's replay buffer: prioritised (beta annealed over ``total_agent_steps``) if the agent's config
    asks for it (``prioritized_replay``), else uniform."""
    args = (capacity, env.frame_shape, env.action_shape, env.frame_stack,
            np.float32 if env.kind == "continuous" else np.int64)
    kwargs = dict(seed=seed, frame_dtype=getattr(env, "frame_dtype", np.uint8))
    acfg = getattr(agent, "cfg", None)
    if getattr(acfg, "prioritized_replay", False):
        return PrioritizedReplayBuffer(*args, **kwargs, alpha=acfg.priority_alpha, beta0=acfg.priority_beta0,
                                       beta_steps=total_agent_steps)
    return ReplayBuffer(*args, **kwargs)


def _train(cfg: TrainConfig, out: Path, env, eval_env, agent, ckpt: Path | None, progress: bool,
           train_dist_env=None, on_step: Callable[[int], None] | None = None, tensorboard: bool = False,
           identity: dict | None = None) -> None:
    """The loop itself, in a folder this process holds (:func:`train_loop`), from checkpoint ``ckpt`` if not None.
    ``train_dist_env``: a second evaluation env on the training distribution (lab tasks), scored in
    ``eval.csv``'s ``train_dist_return``; ``tensorboard``: mirror the train and eval rows there; ``identity``
    (:func:`run_identity`): recorded in every checkpoint."""
    tb = TensorBoardLog(out) if tensorboard else None
    try:
        _loop(cfg, out, env, eval_env, agent, ckpt, progress, train_dist_env, on_step, tb, identity)
    finally:
        if tb is not None:
            tb.close()


def _loop(cfg: TrainConfig, out: Path, env, eval_env, agent, ckpt: Path | None, progress: bool, train_dist_env,
          on_step: Callable[[int], None] | None, tb: TensorBoardLog | None, identity: dict | None) -> None:
    repeat = env.action_repeat
    total_agent_steps = math.ceil(cfg.env_steps / repeat)
    transitions = min(cfg.replay_size, total_agent_steps)
    replay = make_replay(env, agent, transitions + transitions // 50 + 2, total_agent_steps, cfg.seed)
    sampler = on_device(replay, agent.device)  # the buffer stays in host memory; batches go to the agent
    rng = np.random.default_rng(cfg.seed + 1)  # uniform exploration actions
    train_log = CsvLog(out / "train.csv", mirror=tb.mirror("train") if tb else None)
    eval_log = CsvLog(out / "eval.csv", mirror=tb.mirror("eval") if tb else None)
    mask_log = CsvLog(out / "mask.csv")
    meta_log = CsvLog(out / "meta_grad.csv")
    ident = dict(agent=cfg.agent, variant=cfg.variant, task=cfg.task, seed=cfg.seed)

    state = dict(agent_step=0, episode=0, next_eval=0, next_checkpoint=checkpoint_every(cfg))
    if ckpt is not None:
        state = load_checkpoint(ckpt, agent, replay)
        rng.bit_generator.state = state.pop("rng")
        env.set_state(state.pop("env"))
    resumed_at = state["agent_step"] * repeat
    for log in (train_log, eval_log, mask_log, meta_log):
        log.truncate(resumed_at if ckpt else -1)

    def run_eval(env_step: int) -> None:
        t0 = time.time()
        seed = cfg.seed * 100_000 + env_step
        evaluation = evaluate_episodes(agent, eval_env, cfg.eval_episodes, seed=seed)
        returns = evaluation.returns
        extra = evaluation.columns()
        if train_dist_env is not None:
            extra["train_dist_return"] = float(evaluate(agent, train_dist_env, cfg.eval_episodes, seed=seed).mean())
        eval_log.append({**ident, "env_step": env_step, "episode_return": float(returns.mean()),
                         "return_std": float(returns.std()), "eval_episodes": cfg.eval_episodes,
                         "budget": cfg.budget, "eval_s": round(time.time() - t0, 2), **extra})
        weights = _mask_row(agent)
        if weights:
            mask_log.append({**ident, "env_step": env_step, **weights})
        window = agent.dr2.drain_meta_window() if getattr(agent, "dr2", None) is not None else {}
        if window:
            meta_log.append({**ident, "env_step": env_step, **window})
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
            frame, _ = env.reset()
            obs = stack.reset(frame)
            replay.start_episode(frame)
            ep_return = 0.0
        if state["agent_step"] < cfg.init_agent_steps:
            action = env.random_action(rng)
        else:
            action = agent.act(obs)
            _check_action(action, state["agent_step"] * repeat, out)
        frame, reward, terminated, truncated, _ = env.step(action)
        last = terminated or truncated  # a time-limit end (truncated) is bootstrapped through
        replay.add(action, reward, frame, terminal=terminated, episode_end=last)
        obs = stack.push(frame)
        ep_return += reward
        state["agent_step"] += 1
        env_step = state["agent_step"] * repeat
        bar.update(repeat)

        if state["agent_step"] > cfg.init_agent_steps:
            logs = agent.update(sampler, agent.cfg.batch_size, env_step=env_step)  # what config.json records
            _check_finite(logs, env_step, out)
            for k, v in logs.items():  # some logs (DR2's meta step) come only every few updates
                total, count = sums.get(k, (0.0, 0))
                sums[k] = (total + v, count + 1)
            n_updates += 1
        finished = state["agent_step"] >= total_agent_steps
        if env_step >= state["next_eval"] or finished:
            run_eval(env_step)
            state["next_eval"] += cfg.eval_every
        if last:
            state["episode"] += 1
            elapsed = time.time() - t_start
            train_log.append({**ident, "env_step": env_step, "agent_step": state["agent_step"],
                              "episode": state["episode"], "episode_return": ep_return, "budget": cfg.budget,
                              "updates": n_updates, "wall_s": round(elapsed, 2),
                              **{k: total / count for k, (total, count) in sums.items()}})
            bar.set_postfix_str(f"return {ep_return:.1f}, {n_updates / max(elapsed, 1e-9):.2f} upd/s")
            obs, sums, n_updates, t_start = None, {}, 0, time.time()
        if (last and env_step >= state["next_checkpoint"]) or finished:
            state["next_checkpoint"] = env_step + checkpoint_every(cfg)
            save_checkpoint(out, agent, replay, {**state, "rng": rng.bit_generator.state, "env": env.get_state()},
                            identity)
        if on_step is not None:
            on_step(env_step)
    bar.close()
    write_json_atomic(out / "status.json", {"finished": True, "env_steps": state["agent_step"] * repeat,
                                            "provenance": {**provenance(__version__), **_computed_on(agent)}})
