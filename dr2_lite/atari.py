"""Atari-100k games from pixels, with the ALE protocol of the SPR / PlayVirtual line (baselines.md §2).

Counting: an **agent step** is one decision, held for ``action_repeat = 4`` ALE frames; the package's
**env steps** are ALE frames, so "Atari-100k" (100k agent steps) is 400k env steps
(mila-iqia/spr:scripts/run.py:78, src/rlpyt_atari_env.py:70).

The protocol, each part with its source (``spr:`` is mila-iqia/spr:src/rlpyt_atari_env.py):

- frame skip 4, reward summed over the 4 frames, the observation is the pixel-wise max of the last
  two (spr: 143-149, 185-189); 84x84 grayscale resized with cv2 INTER_LINEAR (spr: 78-79, 189-199);
  4 stacked frames (done by :class:`dr2_lite.envs.FrameStack`, ``frame_stack = 4``);
- no sticky actions (``repeat_action_probability=0``), the minimal action set, 1-30 NOOP frames after
  each reset (spr: 74-75, 91, 96, 134-136);
- an episode is capped at 27,000 agent steps = 108k frames (spr: 76, 155);
- ``mode="train"``: a lost life ends the *episode* (``terminal`` and ``last``) but not the game: the
  next :meth:`AtariEnv.reset` continues from there (rlpyt's ``episodic_lives``); rewards are
  ``sign(r)`` (spr: 72, 150-156). ``mode="eval"``: full games, raw game score.
  Every step's ``info`` carries ``raw_reward`` (the game score) and ``life_lost``.

:class:`AtariEnv` is a ``gymnasium.Env`` (``gymnasium.make("dr2_lite/RoadRunner-v0")``, see ``envs.py``):
``terminated`` is the no-bootstrap end (game over; a lost life in train mode), ``truncated`` the length cap.

gymnasium's ``AtariPreprocessing`` is not used: it resizes with INTER_AREA (SPR: INTER_LINEAR) and its
``terminal_on_life_loss`` resets the whole game on the next ``reset()``, which is not the protocol.
We drive the ALE of gymnasium's ``ALE/<Game>-v5`` (``frameskip=1``) directly, which is also faster.

Ground floor: imports nothing of ours (``envs.make_env`` dispatches here).
"""
from __future__ import annotations

import base64

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: The 26 games of the paper's Table 1, in its order, spelled as ALE's ``ALE/<Game>-v5`` ids
#: (``tests/test_atari.py`` checks this tuple against ``data/paper/atari100k.csv``).
ATARI_GAMES = ("Alien", "Amidar", "Assault", "Asterix", "BankHeist", "BattleZone", "Boxing", "Breakout",
               "ChopperCommand", "CrazyClimber", "DemonAttack", "Freeway", "Frostbite", "Gopher", "Hero",
               "Jamesbond", "Kangaroo", "Krull", "KungFuMaster", "MsPacman", "Pong", "PrivateEye", "Qbert",
               "RoadRunner", "Seaquest", "UpNDown")
FRAME_SKIP = 4
EPISODE_AGENT_STEPS = 27_000  # 108k frames
NOOP_MAX = 30
MODES = ("train", "eval")


def check_render_mode(render_mode: str | None, metadata: dict) -> None:
    """A clear error for a render mode an env does not offer (every env of this package uses it)."""
    if render_mode is not None and render_mode not in metadata["render_modes"]:
        raise ValueError(f"render_mode must be one of {metadata['render_modes']} or None, got {render_mode!r}")


class UnknownGameError(ValueError):
    """A name that is not one of :data:`ATARI_GAMES`."""


def check_game(name: str) -> str:
    """``name`` if it is a Table 1 game, else a clear error listing the valid names."""
    if name not in ATARI_GAMES:
        raise UnknownGameError(f"unknown Atari game {name!r}; valid games: {', '.join(ATARI_GAMES)}")
    return name


class AtariEnv(gym.Env):
    """One Atari game as ``(1, 84, 84)`` uint8 grayscale frames, 4 frames per agent step.

    Args:
        game: a name from :data:`ATARI_GAMES`.
        seed: seeds the ALE and the no-op starts; the same seed gives the same episodes.
        mode: ``"train"`` (life loss ends an episode, ``sign`` rewards) or ``"eval"`` (full games, raw score).
        max_agent_steps: episode cap in agent steps (protocol: 27,000 = 108k frames); small in tests
            and in the ``ci`` budget's evaluation.
        noop_max: at most this many NOOP frames after a reset (at least 1; protocol 30; 0 turns them off).
        image_size: output size (84, as SPR).
        render_mode: ``"rgb_array"`` or None; :meth:`render` gives the ALE's RGB screen either way.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}
    kind = "discrete"
    action_repeat = FRAME_SKIP
    frame_stack = 4
    action_shape = ()

    def __init__(self, game: str, seed: int = 0, mode: str = "train", max_agent_steps: int = EPISODE_AGENT_STEPS,
                 noop_max: int = NOOP_MAX, image_size: int = 84, render_mode: str | None = None):
        check_game(game)
        check_render_mode(render_mode, self.metadata)
        if mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        if max_agent_steps < 1:
            raise ValueError(f"max_agent_steps must be >= 1, got {max_agent_steps}")
        import ale_py
        import cv2
        import gymnasium as gym

        gym.register_envs(ale_py)
        self._cv2 = cv2
        self.name, self.mode = game, mode
        self.max_agent_steps, self.noop_max, self.image_size = max_agent_steps, noop_max, image_size
        # max_num_frames_per_episode=0: no ALE-side limit; the cap above counts agent steps itself.
        self._env = gym.make(f"ALE/{game}-v5", frameskip=1, repeat_action_probability=0.0,
                             full_action_space=False, max_num_frames_per_episode=0)
        self._env.reset(seed=seed)  # seeds the ALE (loads the ROM with this seed)
        self._ale = self._env.unwrapped.ale
        self._actions = list(self._env.unwrapped._action_set)
        self.num_actions = len(self._actions)
        self.frame_shape = (1, image_size, image_size)
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0, 255, self.frame_shape, np.uint8)
        self.action_space = spaces.Discrete(self.num_actions)
        h, w = self._ale.getScreenDims()
        self._screens = np.zeros((2, h, w), np.uint8)
        self._rng = np.random.default_rng(seed)
        self._continue = False  # the last episode ended on a lost life: reset() carries on with the game
        self._steps = 0         # agent steps in the current game
        self._lives = self._ale.lives()

    # ---------------------------------------------------------------- frames
    def _frame(self, screen: np.ndarray) -> np.ndarray:
        small = self._cv2.resize(screen, (self.image_size, self.image_size), interpolation=self._cv2.INTER_LINEAR)
        return small[None]

    def _repeat(self, ale_action) -> tuple[np.ndarray, float]:
        """Act for 4 frames; reward summed, frame = max of the last two screens (SPR: 143-149)."""
        reward = 0.0
        for t in range(FRAME_SKIP):
            reward += self._ale.act(ale_action)
            if t >= FRAME_SKIP - 2:
                self._ale.getScreenGrayscale(self._screens[t - (FRAME_SKIP - 2)])
        return self._frame(np.maximum(self._screens[0], self._screens[1])), reward

    # ---------------------------------------------------------------- episodes
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode: ``(first frame, {"lives": ...})``.

        After a lost life (train mode) the game goes on: one NOOP agent step moves past the life-loss
        screen (as gym's ``EpisodicLifeEnv``; rlpyt takes one NOOP frame). Otherwise the game restarts
        with 1 to ``noop_max`` NOOP frames. ``seed`` re-seeds the no-op starts and starts a new game.
        """
        super().reset(seed=seed)
        if seed is not None:
            self._reseed(seed)
        return self._start(), {"lives": int(self._ale.lives())}

    def _start(self) -> np.ndarray:
        if self._continue:
            self._continue = False
            frame, _ = self._repeat(self._actions[0])
            self._steps += 1
            if not self._ale.game_over():
                self._lives = self._ale.lives()
                return frame
        self._ale.reset_game()
        noops = int(self._rng.integers(1, self.noop_max + 1)) if self.noop_max > 0 else 0
        for _ in range(noops):
            self._ale.act(self._actions[0])
            if self._ale.game_over():
                self._ale.reset_game()
        self._steps, self._lives = 0, self._ale.lives()
        self._ale.getScreenGrayscale(self._screens[0])
        return self._frame(self._screens[0])

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply discrete ``action`` in ``[0, num_actions)`` for 4 frames: ``(frame, reward, terminated,
        truncated, {"raw_reward", "life_lost"})``; ``reward`` is what the agent learns from (clipped in
        train mode), ``raw_reward`` the game score; truncated: the length cap, when not terminated."""
        a = int(action)
        if a != action or not 0 <= a < self.num_actions:
            raise ValueError(f"{self.name} expects an integer action in [0, {self.num_actions}), got {action!r}")
        frame, raw = self._repeat(self._actions[a])
        self._steps += 1
        game_over = self._ale.game_over()
        lives = self._ale.lives()
        life_lost = lives < self._lives and not game_over
        self._lives = lives
        capped = self._steps >= self.max_agent_steps
        if self.mode == "train":
            terminal = game_over or life_lost
            self._continue = life_lost and not capped
            reward = float(np.sign(raw))
        else:
            terminal, reward = game_over, raw
        return frame, reward, bool(terminal), bool(capped and not terminal), \
            {"raw_reward": float(raw), "life_lost": bool(life_lost)}

    def render(self) -> np.ndarray:
        """The ALE's current ``(210, 160, 3)`` RGB screen."""
        return self._ale.getScreenRGB()

    def random_action(self, rng: np.random.Generator) -> int:
        """A uniform action drawn from ``rng`` (the loop's own stream, saved in its checkpoints)."""
        return int(rng.integers(self.num_actions))

    def _reseed(self, seed: int) -> None:
        """Re-seed the no-op starts; the next :meth:`reset` starts a new game."""
        self._rng = np.random.default_rng(seed)
        self._continue = False

    def get_state(self) -> dict:
        """JSON-able state at an episode boundary: the no-op RNG and, when the game goes on after a
        lost life, the ALE's full state (emulator and its RNG), so a resumed run continues exactly."""
        ale = None
        if self._continue:
            ale = base64.b64encode(self._ale.cloneState(include_rng=True).serialize()).decode("ascii")
        return {"noop_rng": self._rng.bit_generator.state, "continue": self._continue, "ale": ale,
                "steps": self._steps, "lives": self._lives}

    def set_state(self, state: dict) -> None:
        import ale_py

        self._rng.bit_generator.state = state["noop_rng"]
        self._continue, self._steps, self._lives = state["continue"], state["steps"], state["lives"]
        if state["ale"] is not None:
            self._ale.restoreState(ale_py.ALEState(base64.b64decode(state["ale"])))

    def close(self) -> None:
        self._env.close()
