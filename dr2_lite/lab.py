"""The confounder lab: DMC tasks from proprioceptive states, with planted confounder dimensions.

In pixel features nobody knows which latent dimensions are confounders. Here we do, because we add
them ourselves. A lab task is named ``<dmc task>-states[+<kind><k>]...``, e.g.

- ``cartpole_swingup-states``: the true state vector alone (the *oracle*'s observation);
- ``cartpole_swingup-states+noise8``: plus 8 dimensions of loud Gaussian noise that carry nothing;
- ``cartpole_swingup-states+spurious5``: plus 5 dimensions that, in training, track a state dimension
  (``spurious_j`` follows state dimension ``j mod S``, with a little noise) and, in evaluation, are the
  same signal **inverted**: a policy that leans on them fails at test time;
- ``cartpole_swingup-states+noise8+spurious5``: both.

The observation is ``[true state (S dims), noise dims, spurious dims]`` in that order; :attr:`StateEnv.layout`
names every dimension (``state:<name>``, ``noise``, ``spurious:<state name>``), so a mask's weights or a
probe's scores can be read per kind. The agent is the library's ``sac`` with a state encoder in place of
the conv encoder (``agents/sac.py``), trained by the same loop, logged to the same CSVs, swept by the same
``sweep`` command. Design notes and how this relates to published distractor benchmarks (arXiv 2506.00563's
IID Gaussian distractors, arXiv 2603.18257's masked observation dimensions) are in
``docs/implementation-details.md``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import gl
from .atari import check_render_mode
from .dmc import TASKS, DMCEnv, repeat_action

NOISE_STD = 1.0
"""Standard deviation of a noise dimension: as large as the cart's position spread, "loud"."""
SPURIOUS_NOISE_STD = 0.1
"""Standard deviation of the noise on a spurious dimension (it tracks its state dimension closely)."""
CONFOUNDER_KINDS = {
    "noise": "IID N(0, 1) noise, new every step, in training and evaluation alike",
    "spurious": "tracks state dimension j mod S in training; the same signal inverted in evaluation",
}
SUFFIX = "-states"
FORMS = (f"<dmc task>{SUFFIX}, <dmc task>{SUFFIX}+noise<k>, <dmc task>{SUFFIX}+spurious<k>, or both "
         f"(+noise<k>+spurious<k>), k >= 0, each kind at most once")


class UnknownLabTaskError(ValueError):
    """A lab task name that does not parse, names an unknown confounder kind, or a bad count."""


@dataclass(frozen=True)
class LabTask:
    """A parsed lab task name: the DMC task and how many dimensions of each confounder kind it adds."""

    base: str
    noise: int = 0
    spurious: int = 0

    @property
    def name(self) -> str:
        extra = "".join(f"+{kind}{getattr(self, kind)}" for kind in CONFOUNDER_KINDS if getattr(self, kind))
        return f"{self.base}{SUFFIX}{extra}"

    @property
    def oracle(self) -> str:
        """The task of the same DMC task on the true state alone (the upper bound)."""
        return f"{self.base}{SUFFIX}"


def is_lab_task(name: str) -> bool:
    """Whether ``name`` is meant as a lab task (it contains ``-states``); it may still be malformed."""
    return SUFFIX in name


def parse_lab_task(name: str) -> LabTask:
    """Parse a lab task name; a one-line :class:`UnknownLabTaskError` lists the valid forms on any fault."""
    base, sep, rest = name.partition(SUFFIX)
    if not sep or base not in TASKS:
        raise UnknownLabTaskError(f"unknown lab task {name!r}: the part before {SUFFIX!r} must be one of "
                                  f"{', '.join(TASKS)}; valid forms: {FORMS}")
    if rest and not rest.startswith("+"):
        raise UnknownLabTaskError(f"bad lab task {name!r}: {rest!r} after {SUFFIX!r}; valid forms: {FORMS}")
    counts: dict[str, int] = {}
    for part in rest.split("+")[1:]:
        m = re.fullmatch(r"([a-z_]+)(-?\d+)", part)
        if m is None or m.group(1) not in CONFOUNDER_KINDS or m.group(1) in counts or int(m.group(2)) < 0:
            why = ("a negative count" if m and int(m.group(2)) < 0 else
                   f"{m.group(1)!r} given twice" if m and m.group(1) in counts else
                   f"unknown confounder {part!r} (kinds: {', '.join(CONFOUNDER_KINDS)})")
            raise UnknownLabTaskError(f"bad lab task {name!r}: {why}; valid forms: {FORMS}")
        counts[m.group(1)] = int(m.group(2))
    return LabTask(base, **counts)


class StateEnv(gym.Env):
    """A DMC task observed through its state vector (flattened in dm_control's key order) plus the
    confounder dimensions of a lab task. Same interface as :class:`dr2_lite.dmc.DMCEnv` (a
    ``gymnasium.Env``); a "frame" is the float32 observation vector and ``frame_stack`` is 1.

    ``mode='train'`` or ``'eval'``: the spurious dimensions track their state dimensions in training and
    are inverted in evaluation. The confounders' generator is seeded with the task (``seed``) and saved
    in :meth:`get_state`, so runs resume exactly.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}
    kind = "continuous"
    frame_stack = 1
    frame_dtype = np.float32
    num_actions = None

    def __init__(self, task: str, seed: int = 0, mode: str = "train", action_repeat: int | None = None,
                 render_mode: str | None = None):
        check_render_mode(render_mode, self.metadata)

        try:  # nothing is rendered, but dm_control picks a GL backend when imported
            gl.ensure_backend()
        except gl.RenderBackendError:
            pass
        from dm_control import suite

        if mode not in ("train", "eval"):
            raise ValueError(f"mode must be 'train' or 'eval', got {mode!r}")
        self.lab = parse_lab_task(task)
        domain, task_name, default_repeat = TASKS[self.lab.base]
        self.name, self.mode = self.lab.name, mode
        self.action_repeat = action_repeat or default_repeat
        self._env = suite.load(domain, task_name, task_kwargs={"random": seed})
        self.rng = np.random.default_rng([seed, 1])
        spec = self._env.action_spec()
        self._low, self._high = spec.minimum.astype(np.float32), spec.maximum.astype(np.float32)
        self.action_shape = spec.shape
        names = [f"{key}{i}" if int(np.prod(shape.shape)) > 1 else key
                 for key, shape in self._env.observation_spec().items()
                 for i in range(int(np.prod(shape.shape)))]
        self.state_dim = len(names)
        self.layout = ([f"state:{n}" for n in names] + ["noise"] * self.lab.noise
                       + [f"spurious:{names[j % self.state_dim]}" for j in range(self.lab.spurious)])
        self.frame_shape = (len(self.layout),)
        self.camera_id, self.render_mode = 0, render_mode
        self.observation_space = spaces.Box(-np.inf, np.inf, self.frame_shape, np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, self.action_shape, np.float32)

    def kinds(self) -> np.ndarray:
        """The kind of every observation dimension: ``state``, ``noise`` or ``spurious``."""
        return np.array([entry.split(":")[0] for entry in self.layout])

    def _observe(self, ts) -> np.ndarray:
        state = np.concatenate([np.ravel(v) for v in ts.observation.values()]).astype(np.float32)
        noise = self.rng.normal(0.0, NOISE_STD, self.lab.noise)
        tracked = state[np.arange(self.lab.spurious) % self.state_dim]
        sign = 1.0 if self.mode == "train" else -1.0
        spurious = sign * tracked + self.rng.normal(0.0, SPURIOUS_NOISE_STD, self.lab.spurious)
        return np.concatenate([state, noise, spurious]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode: ``(first observation, {})``; ``seed`` re-seeds as :meth:`dr2_lite.dmc.DMCEnv.reset`."""
        super().reset(seed=seed)
        if seed is not None:
            self._reseed(seed)
        return self._observe(self._env.reset()), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """As :meth:`dr2_lite.dmc.DMCEnv.step`, observing the state and confounder vector."""
        ts, reward, last = repeat_action(self, action)
        return self._observe(ts), reward, False, last, {}

    def render(self) -> np.ndarray:
        """The scene as an RGB image (nothing the agent sees; :meth:`dr2_lite.dmc.DMCEnv.render`)."""
        return DMCEnv.render(self)

    def random_action(self, rng: np.random.Generator) -> np.ndarray:
        return DMCEnv.random_action(self, rng)

    def _reseed(self, seed: int) -> None:
        """Re-seed the initial states and the confounders of the following episodes."""
        self._env.task.random.seed(seed)
        self.rng = np.random.default_rng([seed, 1])

    def get_state(self) -> dict:
        return {**DMCEnv.get_state(self), "confounder_random": self.rng.bit_generator.state}

    def set_state(self, state: dict) -> None:
        DMCEnv.set_state(self, state)
        self.rng.bit_generator.state = state["confounder_random"]

    def close(self) -> None:
        DMCEnv.close(self)


def state_env(base: str, noise: int = 0, spurious: int = 0, **kwargs) -> StateEnv:
    """The lab task ``<base>-states[+noise<k>][+spurious<k>]`` (what ``gymnasium.make("dr2_lite/<base>-states-v0",
    noise=, spurious=)`` builds); other keyword arguments go to :class:`StateEnv`."""
    return StateEnv(LabTask(base, noise, spurious).name, **kwargs)
