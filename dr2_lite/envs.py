"""Every task by its name: DMC pixel tasks (``dmc.py``), Atari games (``atari.py``) and the confounder lab's
state tasks (``lab.py``); :func:`make_env` builds any of them.

Every environment here is a ``gymnasium.Env`` (``reset(seed=, options=)`` -> ``(frame, info)``, the
5-tuple ``step``, ``render``), and the training loop uses these same classes. Each is registered with
Gymnasium under our namespace (:func:`register_envs`, run on import): ``gymnasium.make("dr2_lite/cartpole_swingup-v0")``,
``"dr2_lite/RoadRunner-v0"``, ``"dr2_lite/cartpole_swingup-states-v0"`` (``noise=8, spurious=5`` as keyword
arguments give a confounder-lab task). An observation is one frame; stacking is the caller's
(the loop's :class:`FrameStack`, or Gymnasium's ``FrameStackObservation``).
"""
from __future__ import annotations

from collections import deque

import gymnasium as gym
import numpy as np

from .atari import ATARI_GAMES, FRAME_SKIP, AtariEnv
from .dmc import TASKS, DMCEnv, UnknownTaskError, dmc_task
from .lab import FORMS, StateEnv, is_lab_task, parse_lab_task

NAMESPACE = "dr2_lite"


def check_task(name: str) -> tuple[str, str, int]:
    """``(domain, task, action_repeat)`` of a DMC task name (a lab task's: its DMC task's), or a clear
    error listing the valid names."""
    if is_lab_task(name):
        return TASKS[parse_lab_task(name).base]
    return dmc_task(name)


def make_env(task: str, seed: int = 0, mode: str = "train", eval_max_env_steps: int | None = None, **kwargs):
    """Build the environment for a task name: a DMC task of :data:`TASKS` or an Atari game of
    :data:`ATARI_GAMES` (``dr2_lite/atari.py``).

    ``mode`` (``train``/``eval``) matters for Atari games (life loss, reward clipping) and lab tasks
    (``<dmc task>-states+...``, ``dr2_lite/lab.py``: their spurious dimensions flip in evaluation);
    DMC's pixel tasks ignore it. ``eval_max_env_steps`` (a cap on evaluation episodes, in env steps =
    frames; None: the protocol's 108k) matters for Atari only.
    """
    if task in ATARI_GAMES:
        cap = {}
        if mode == "eval" and eval_max_env_steps is not None:
            cap = {"max_agent_steps": max(1, eval_max_env_steps // FRAME_SKIP)}
        return AtariEnv(task, seed=seed, mode=mode, **cap, image_size=kwargs.get("image_size", 84))
    if is_lab_task(task):
        return StateEnv(task, seed=seed, mode=mode, action_repeat=kwargs.get("action_repeat"))
    if task not in TASKS:
        raise unknown_task(task)
    return DMCEnv(task, seed=seed, **kwargs)


def unknown_task(task: str) -> UnknownTaskError:
    """The error for a name that is no DMC task, Atari game or lab task: it lists all three."""
    return UnknownTaskError(f"unknown DMC task or Atari game {task!r}; valid DMC tasks: {', '.join(TASKS)}; "
                            f"valid Atari games: {', '.join(ATARI_GAMES)}; confounder-lab tasks: {FORMS}")


def task_kind(task: str) -> str:
    """``continuous`` (DMC) or ``discrete`` (Atari) for a task name, without building the env."""
    if task in ATARI_GAMES:
        return "discrete"
    check_task(task)
    return "continuous"


class FrameStack:
    """The last ``k`` frames as one ``(k*C, H, W)`` observation; reset repeats the first frame."""

    def __init__(self, k: int):
        self.k = k
        self._frames: deque = deque(maxlen=k)

    def reset(self, frame: np.ndarray) -> np.ndarray:
        self._frames.clear()
        self._frames.extend([frame] * self.k)
        return self.observation()

    def push(self, frame: np.ndarray) -> np.ndarray:
        self._frames.append(frame)
        return self.observation()

    def observation(self) -> np.ndarray:
        return np.concatenate(list(self._frames), axis=0)


def env_id(task: str) -> str:
    """The Gymnasium id of a task name: ``dr2_lite/<task>-v0`` (a DMC task, an Atari game, or
    ``<dmc task>-states`` for the proprioceptive tasks, whose confounders are keyword arguments)."""
    if is_lab_task(task):
        lab = parse_lab_task(task)
        return f"{NAMESPACE}/{lab.oracle}-v0"
    if task not in TASKS and task not in ATARI_GAMES:
        raise unknown_task(task)
    return f"{NAMESPACE}/{task}-v0"


def register_envs() -> list[str]:
    """Register every task with Gymnasium (idempotent; ``import dr2_lite`` runs it); returns the ids.

    ``gymnasium.make(id, seed=, mode=, ...)`` passes its keyword arguments to the class: :class:`DMCEnv`,
    :class:`dr2_lite.atari.AtariEnv` (``mode="train"`` is the training protocol, ``"eval"`` full games) or
    :func:`dr2_lite.lab.state_env` (``noise=``, ``spurious=``, ``mode=``). Episodes end inside the envs
    themselves, so no ``TimeLimit`` is added."""
    entries = ([(f"{NAMESPACE}/{t}-v0", "dr2_lite.dmc:DMCEnv", {"task": t}) for t in TASKS]
               + [(f"{NAMESPACE}/{g}-v0", "dr2_lite.atari:AtariEnv", {"game": g}) for g in ATARI_GAMES]
               + [(f"{NAMESPACE}/{t}-states-v0", "dr2_lite.lab:state_env", {"base": t}) for t in TASKS])
    for env_name, entry_point, kwargs in entries:
        if env_name not in gym.registry:
            gym.register(env_name, entry_point=entry_point, kwargs=kwargs)
    return [e[0] for e in entries]


register_envs()
