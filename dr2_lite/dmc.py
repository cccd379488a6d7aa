"""DeepMind Control Suite tasks from pixels, as the DMC-100k/500k (PlaNet) benchmark uses them.

Budgets in this package are counted in **environment steps** (simulator steps): one agent step
(one policy decision) is ``action_repeat`` env steps. An episode is 1000 env steps, so
``1000 / action_repeat`` agent steps. Time-limit ends are not terminal (no MDP terminal exists in
these tasks), so the agent bootstraps through them (CURL ``train.py``; DrQ ``train.py``): ``step``
returns ``truncated=True`` there, never ``terminated``.

:class:`DMCEnv` is a ``gymnasium.Env`` (``reset(seed=, options=)`` -> ``(frame, info)``, the 5-tuple
``step``, ``render``); the confounder lab's state tasks (``lab.py``) step the same dm_control tasks
through :func:`repeat_action`. :func:`dr2_lite.envs.make_env` builds any task from its name.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import gl
from .atari import check_render_mode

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
RENDER_SIZE = 256
"""Side of the RGB image ``render()`` returns for a DMC task (the observation stays ``image_size``)."""


class UnknownTaskError(ValueError):
    """A task name that is not in :data:`TASKS`."""


def dmc_task(name: str) -> tuple[str, str, int]:
    """``(domain, task, action_repeat)`` of a DMC task name, or a clear error listing the valid names."""
    if name not in TASKS:
        raise UnknownTaskError(f"unknown DMC task {name!r}; valid tasks: {', '.join(TASKS)}")
    return TASKS[name]


class DMCEnv(gym.Env):
    """A dm_control task rendered to ``(3, size, size)`` uint8 frames from camera 0, with action repeat.

    Args:
        task: a name from :data:`TASKS` (``domain_task``).
        seed: seeds the task's random initial states; the same seed gives the same episodes.
        image_size: render size (84; 100 for CURL/PlayVirtual-style 100 -> 84 random crops).
        action_repeat: override the benchmark's per-task value.
        shadow_size: MuJoCo's shadow-map size for rendering; None keeps dm_control's 2048 (the paper's
            pixels). 256 makes an agent step 1.6-2x faster; frames differ by under 0.1 intensity levels on
            average, more at shadow edges (``benchmarks/render_quality.py``, docs/implementation-details.md).
        render_mode: ``"rgb_array"`` or None (Gymnasium's convention; :meth:`render` works either way).

    Actions are in ``[-1, 1]^A`` (rescaled to the task's bounds); ``step`` sums the reward over the repeat.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}
    kind = "continuous"

    def __init__(self, task: str, seed: int = 0, image_size: int = 84, action_repeat: int | None = None,
                 camera_id: int = 0, shadow_size: int | None = None, render_mode: str | None = None):
        domain, task_name, default_repeat = dmc_task(task)
        check_render_mode(render_mode, self.metadata)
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
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0, 255, self.frame_shape, np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, self.action_shape, np.float32)

    def _render(self) -> np.ndarray:
        pixels = self._env.physics.render(self.image_size, self.image_size, camera_id=self.camera_id)
        return np.ascontiguousarray(pixels.transpose(2, 0, 1))

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode: ``(first frame, {})``. ``seed`` re-seeds the initial states of this and the
        following episodes (without one they go on from the constructor's seed)."""
        super().reset(seed=seed)
        if seed is not None:
            self._reseed(seed)
        self._env.reset()
        return self._render(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply ``action`` in ``[-1, 1]^A`` for ``action_repeat`` env steps, rewards summed:
        ``(frame, reward, terminated=False, truncated, {})``, truncated at the 1000-env-step time limit."""
        _, reward, last = repeat_action(self, action)
        return self._render(), reward, False, last, {}

    def render(self) -> np.ndarray:
        """The scene as an ``(RENDER_SIZE, RENDER_SIZE, 3)`` uint8 RGB image, from the observation's camera."""
        return self._env.physics.render(RENDER_SIZE, RENDER_SIZE, camera_id=self.camera_id)

    def random_action(self, rng: np.random.Generator) -> np.ndarray:
        """A uniform action drawn from ``rng`` (the loop's own stream, saved in its checkpoints)."""
        return rng.uniform(-1.0, 1.0, self.action_shape).astype(np.float32)

    def _reseed(self, seed: int) -> None:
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
        if self._env is not None:
            self._env.physics.free()
            self._env = None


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
