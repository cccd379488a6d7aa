"""The confounder lab: DMC tasks from proprioceptive states, with planted confounder dimensions.

In pixel features nobody knows which latent dimensions are confounders. Here we do, because we add
them ourselves. A lab task is named ``<dmc task>-states[+<kind><k>]...``, e.g.

- ``cartpole_swingup-states``: the true state vector alone (the *oracle*'s observation);
- ``cartpole_swingup-states+noise8``: plus 8 dimensions of loud Gaussian noise that carry nothing;
- ``cartpole_swingup-states+spurious5``: plus 5 dimensions that, in training, track a state dimension
  (``spurious_j`` follows state dimension ``j mod S``, with a little noise) and, in evaluation, are the
  same signal **inverted**: a policy that leans on them fails at test time;
- ``cartpole_swingup-states+noise8+spurious5``: both;
- ``cartpole_swingup-states+flaky5``: 5 spurious copies whose link to the state **breaks in training too**:
  in a share :data:`FLAKY_BREAK_SHARE` of training episodes (drawn once per episode) they are the inverted
  signal, as in every evaluation episode;
- ``cartpole_swingup-states+heavy8``: 8 dimensions of heavy-tailed noise (Student-t, :data:`HEAVY_DF`
  degrees of freedom) that carry nothing and, now and then, are huge.

Why the last two: on the training distribution a ``spurious`` copy *is* its state dimension (plus a little
noise), so nothing computed from training data, the mask's meta-gradient included, can tell them apart;
and a ``noise`` dimension is already ignored by the critic's own weights, so turning it down barely changes
``L_RL``. A ``flaky`` copy contradicts its state dimension in about one training episode in three, so a
critic that reads it mispredicts there and the TD loss (the meta-objective) rewards turning it down; a
``heavy`` dimension's rare large draws move any read-out of it by far more than its typical size, so even a
small weight shows up in the TD loss (``docs/implementation-details.md``, "The confounder lab").

The observation is ``[true state (S dims), noise, spurious, flaky, heavy dims]`` in that order;
:attr:`StateEnv.layout` names every dimension (``state:<name>``, ``noise``, ``spurious:<state name>``,
``flaky:<state name>``, ``heavy``), so a mask's weights or a probe's scores can be read per kind. The agent is the library's ``sac`` with a state encoder in place of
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
FLAKY_BREAK_SHARE = 0.3
"""Share of training episodes in which a ``flaky`` dimension is the inverted signal (drawn per episode)."""
HEAVY_DF = 3
"""Degrees of freedom of a ``heavy`` dimension's Student-t (scale 1: variance 3, median |x| 0.77, about
1 draw in 500 beyond 10)."""
CONFOUNDER_KINDS = {
    "noise": "IID N(0, 1) noise, new every step, in training and evaluation alike",
    "spurious": "tracks state dimension j mod S in training; the same signal inverted in evaluation",
    "flaky": (f"tracks state dimension j mod S, inverted in {FLAKY_BREAK_SHARE:.0%} of training episodes "
              "and in every evaluation one (the training loss can see it)"),
    "heavy": (f"IID Student-t noise ({HEAVY_DF} degrees of freedom), rare large draws, in training and "
              "evaluation alike (the training loss can see it)"),
}
SUFFIX = "-states"
FORMS = (f"<dmc task>{SUFFIX}[+<kind><k>]... with kinds {', '.join(CONFOUNDER_KINDS)}, each at most once, "
         f"k a whole number >= 0 (e.g. <dmc task>{SUFFIX}+noise8+spurious5)")


class UnknownLabTaskError(ValueError):
    """A lab task name that does not parse, names an unknown confounder kind, or a bad count."""


@dataclass(frozen=True)
class LabTask:
    """A parsed lab task name: the DMC task and how many dimensions of each confounder kind it adds."""

    base: str
    noise: int = 0
    spurious: int = 0
    flaky: int = 0
    heavy: int = 0

    def __post_init__(self):
        for kind in CONFOUNDER_KINDS:
            count = getattr(self, kind)
            if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
                raise UnknownLabTaskError(f"bad lab task: {kind}={count!r} must be a whole number >= 0; "
                                          f"valid forms: {FORMS}")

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
        m = re.fullmatch(r"([a-z_]+)(-?[\d.]*)", part)
        kind, count = (m.group(1), m.group(2)) if m else (None, "")
        if kind not in CONFOUNDER_KINDS:
            why = f"unknown confounder {part!r} (kinds: {', '.join(CONFOUNDER_KINDS)})"
        elif kind in counts:
            why = f"{kind!r} given twice"
        elif count.startswith("-"):
            why = f"a negative count in {part!r}"
        elif not count.isdigit():
            why = f"{part!r}: the count must be a whole number"
        else:
            counts[kind] = int(count)
            continue
        raise UnknownLabTaskError(f"bad lab task {name!r}: {why}; valid forms: {FORMS}")
    return LabTask(base, **counts)


class StateEnv(gym.Env):
    """A DMC task observed through its state vector (flattened in dm_control's key order) plus the
    confounder dimensions of a lab task. Same interface as :class:`dr2_lite.dmc.DMCEnv` (a
    ``gymnasium.Env``); a "frame" is the float32 observation vector and ``frame_stack`` is 1.

    ``mode='train'`` or ``'eval'``: the spurious dimensions track their state dimensions in training and
    are inverted in evaluation; the flaky ones are inverted in evaluation and in a share
    :data:`FLAKY_BREAK_SHARE` of training episodes (:attr:`broken` says whether this episode is one). The
    confounders' generator is seeded with the task (``seed``) and saved in :meth:`get_state`, so runs
    resume exactly; tasks without flaky or heavy dimensions draw exactly what they drew before those kinds
    existed.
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
        if self.state_dim == 0:
            raise UnknownLabTaskError(f"lab task {task!r} has no state dimension left: every dimension "
                                      f"would be a confounder")
        self.layout = ([f"state:{n}" for n in names] + ["noise"] * self.lab.noise
                       + [f"spurious:{names[j % self.state_dim]}" for j in range(self.lab.spurious)]
                       + [f"flaky:{names[j % self.state_dim]}" for j in range(self.lab.flaky)]
                       + ["heavy"] * self.lab.heavy)
        self.broken = mode == "eval"
        """Whether this episode's flaky dimensions are inverted (always in evaluation)."""
        self.frame_shape = (len(self.layout),)
        self.camera_id, self.render_mode = 0, render_mode
        self.observation_space = spaces.Box(-np.inf, np.inf, self.frame_shape, np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, self.action_shape, np.float32)

    def kinds(self) -> np.ndarray:
        """The kind of every observation dimension: ``state`` or one of :data:`CONFOUNDER_KINDS`."""
        return np.array([entry.split(":")[0] for entry in self.layout])

    def _observe(self, ts) -> np.ndarray:
        state = np.concatenate([np.ravel(v) for v in ts.observation.values()]).astype(np.float32)
        noise = self.rng.normal(0.0, NOISE_STD, self.lab.noise)
        tracked = state[np.arange(self.lab.spurious) % self.state_dim]
        sign = 1.0 if self.mode == "train" else -1.0
        spurious = sign * tracked + self.rng.normal(0.0, SPURIOUS_NOISE_STD, self.lab.spurious)
        parts = [state, noise, spurious]
        if self.lab.flaky:
            flaky_sign = -1.0 if self.broken else 1.0
            parts.append(flaky_sign * state[np.arange(self.lab.flaky) % self.state_dim]
                         + self.rng.normal(0.0, SPURIOUS_NOISE_STD, self.lab.flaky))
        if self.lab.heavy:
            parts.append(self.rng.standard_t(HEAVY_DF, self.lab.heavy))
        return np.concatenate(parts).astype(np.float32)

    def _new_episode(self) -> None:
        """Draw whether the coming training episode's flaky dimensions are inverted (no draw without them)."""
        if self.lab.flaky and self.mode == "train":
            self.broken = bool(self.rng.random() < FLAKY_BREAK_SHARE)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode: ``(first observation, {})``; ``seed`` re-seeds as :meth:`dr2_lite.dmc.DMCEnv.reset`."""
        super().reset(seed=seed)
        if seed is not None:
            self._reseed(seed)
        ts = self._env.reset()
        self._new_episode()
        return self._observe(ts), {}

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
        return {**DMCEnv.get_state(self), "confounder_random": self.rng.bit_generator.state, "broken": self.broken}

    def set_state(self, state: dict) -> None:
        DMCEnv.set_state(self, state)
        self.rng.bit_generator.state = state["confounder_random"]
        self.broken = state.get("broken", self.mode == "eval")

    def close(self) -> None:
        DMCEnv.close(self)


def state_env(base: str, noise: int = 0, spurious: int = 0, flaky: int = 0, heavy: int = 0, **kwargs) -> StateEnv:
    """The lab task ``<base>-states[+noise<k>][+spurious<k>][+flaky<k>][+heavy<k>]`` (what
    ``gymnasium.make("dr2_lite/<base>-states-v0", noise=, spurious=, flaky=, heavy=)`` builds); other keyword
    arguments go to :class:`StateEnv`."""
    return StateEnv(LabTask(base, noise, spurious, flaky, heavy).name, **kwargs)
