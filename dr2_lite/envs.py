"""DeepMind Control Suite tasks from pixels, as the DMC-100k/500k (PlaNet) benchmark uses them.

Budgets in this package are counted in **environment steps** (simulator steps): one agent step
(one policy decision) is ``action_repeat`` env steps. An episode is 1000 env steps, so
``1000 / action_repeat`` agent steps. Time-limit ends are not terminal (no MDP terminal exists in
these tasks), so the agent bootstraps through them (CURL ``train.py``; DrQ ``train.py``).
Atari games live in ``atari.py``; :func:`make_env` builds either from a name.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from . import gl
from .atari import ATARI_GAMES, FRAME_SKIP, AtariEnv
from .lab import FORMS, StateEnv, is_lab_task, parse_lab_task

# name -> (domain, task, action repeat). Action repeats of PlaNet / CURL / PlayVirtual
# (PlayVirtual DMControl/src/configs/<task>.yaml line 7; PLASTIC dmc/train_pixels.py:71-78).
# walker_stand is not in that benchmark; it takes walker_walk's repeat (same domain).
TASKS = {
    "cartpole_swingup": ("cartpole", "swingup", 8),
    "finger_spin": ("finger", "spin", 2),
    "reacher_easy": ("reacher", "easy", 4),
    "cheetah_run": ("cheetah", "run", 4),
    "walker_walk": ("walker", "walk", 2),
    "ball_in_cup_catch": ("ball_in_cup", "catch", 4),
    "walker_stand": ("walker", "stand", 2),
}
EPISODE_ENV_STEPS = 1000


class UnknownTaskError(ValueError):
    """A task name that is not in :data:`TASKS`."""


def check_task(name: str) -> tuple[str, str, int]:
    """``(domain, task, action_repeat)`` of a DMC task name (a lab task's: its DMC task's), or a clear
    error listing the valid names."""
    if is_lab_task(name):
        return TASKS[parse_lab_task(name).base]
    if name not in TASKS:
        raise UnknownTaskError(f"unknown DMC task {name!r}; valid tasks: {', '.join(TASKS)}")
    return TASKS[name]


@dataclass
class Step:
    """What one agent step returns. ``terminal``: MDP end (no bootstrap); ``last``: episode over."""

    frame: np.ndarray
    reward: float
    terminal: bool
    last: bool


class DMCEnv:
    """A dm_control task rendered to ``(3, size, size)`` uint8 frames from camera 0, with action repeat.

    Args:
        task: a name from :data:`TASKS` (``domain_task``).
        seed: seeds the task's random initial states; the same seed gives the same episodes.
        image_size: render size (84; 100 for CURL/PlayVirtual-style 100 -> 84 random crops).
        action_repeat: override the benchmark's per-task value.
        shadow_size: MuJoCo's shadow-map size for rendering; None keeps dm_control's 2048 (the paper's
            pixels). 256 makes an agent step 1.6-2x faster; frames differ by under 0.1 intensity levels on
            average, more at shadow edges (``benchmarks/render_quality.py``, docs/implementation-details.md).
    """

    kind = "continuous"

    def __init__(self, task: str, seed: int = 0, image_size: int = 84, action_repeat: int | None = None,
                 camera_id: int = 0, shadow_size: int | None = None):
        domain, task_name, default_repeat = check_task(task)
        if shadow_size is not None and shadow_size <= 0:
            raise ValueError(f"shadow_size must be a positive number of texels, got {shadow_size}")
        gl.ensure_backend()
        from dm_control import suite  # after the GL backend is chosen

        self.name = task
        self.action_repeat = action_repeat or default_repeat
        self.image_size, self.camera_id = image_size, camera_id
        self._env = suite.load(domain, task_name, task_kwargs={"random": seed})
        if shadow_size is not None:  # read when the rendering context is made, at the first render
            self._env.physics.model.vis.quality.shadowsize = shadow_size
        spec = self._env.action_spec()
        self._low, self._high = spec.minimum.astype(np.float32), spec.maximum.astype(np.float32)
        self.action_shape = spec.shape
        self.frame_shape = (3, image_size, image_size)
        self.frame_stack = 3
        self.num_actions = None

    def _render(self) -> np.ndarray:
        pixels = self._env.physics.render(self.image_size, self.image_size, camera_id=self.camera_id)
        return np.ascontiguousarray(pixels.transpose(2, 0, 1))

    def reset(self) -> np.ndarray:
        """Start an episode; returns its first frame."""
        self._env.reset()
        return self._render()

    def step(self, action: np.ndarray) -> Step:
        """Apply ``action`` in ``[-1, 1]^A`` for ``action_repeat`` env steps; rewards are summed."""
        _, reward, last = repeat_action(self, action)
        return Step(self._render(), reward, False, last)

    def random_action(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, self.action_shape).astype(np.float32)

    def seed(self, seed: int) -> None:
        """Re-seed the random initial states of the following episodes."""
        self._env.task.random.seed(seed)

    def get_state(self) -> dict:
        """JSON-able RNG state of the task (enough to continue identically from an episode boundary)."""
        name, keys, pos, has_gauss, cached = self._env.task.random.get_state()
        return {"task_random": [name, keys.tolist(), int(pos), int(has_gauss), float(cached)]}

    def set_state(self, state: dict) -> None:
        name, keys, pos, has_gauss, cached = state["task_random"]
        self._env.task.random.set_state((name, np.array(keys, np.uint32), pos, has_gauss, cached))

    def close(self) -> None:
        self._env.physics.free()


def repeat_action(env, action: np.ndarray):
    """Step a dm_control-backed env (``env._env``, with ``_low``/``_high``, ``action_shape``, ``action_repeat``)
    with ``action`` in ``[-1, 1]^A`` rescaled to the task's bounds, ``action_repeat`` times or until the
    episode ends: ``(last time step, summed reward, episode over)``."""
    action = np.asarray(action, np.float32)
    if action.shape != env.action_shape:
        raise ValueError(f"{env.name} expects actions of shape {env.action_shape}, got {action.shape}")
    scaled = env._low + (np.clip(action, -1.0, 1.0) + 1.0) * 0.5 * (env._high - env._low)
    reward, last, ts = 0.0, False, None
    for _ in range(env.action_repeat):
        ts = env._env.step(scaled)
        reward += ts.reward or 0.0
        if ts.last():
            last = True
            break
    return ts, reward, last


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
        raise UnknownTaskError(f"unknown DMC task or Atari game {task!r}; valid DMC tasks: {', '.join(TASKS)}; "
                               f"valid Atari games: {', '.join(ATARI_GAMES)}; confounder-lab tasks: {FORMS}")
    return DMCEnv(task, seed=seed, **kwargs)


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
