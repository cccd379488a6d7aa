"""Replay buffer of frames (uint8 pixels, or float32 state vectors) that stores every frame once.

A stacked observation ``o_t = (f_{t-k+1}, ..., f_t)`` and its successor share ``k - 1`` frames, so
storing stacks (and again as next-observations) costs ``2k`` times the memory. Here each *slot* holds
one frame ``f_t`` together with the action ``a_t``, reward ``r_t`` and terminal flag of the transition
that leaves it; stacks are rebuilt at sample time by index arithmetic. At the start of an episode the
first frame is repeated, as dm_control/Atari frame stacks do at reset.

Indices below are *global* slot numbers ``g`` (0, 1, 2, ... over the whole run); a slot's storage
position is ``g % capacity``, so the buffer is a ring that overwrites its oldest slots.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch


class ReplayBuffer:
    """Frame-deduplicated ring buffer.

    Args:
        capacity: number of frame slots (one per agent step plus one per episode).
        frame_shape: shape of one frame, e.g. ``(3, 84, 84)``.
        action_shape: ``(A,)`` for continuous actions, ``()`` for discrete ones.
        frame_stack: frames per observation ``k``.
        action_dtype: ``np.float32`` (continuous) or ``np.int64`` (discrete).
        frame_dtype: ``np.uint8`` (pixels) or ``np.float32`` (state vectors of the confounder lab).
        seed: seed of the sampling generator (its state is saved with the buffer).
    """

    def __init__(self, capacity: int, frame_shape: tuple[int, ...], action_shape: tuple[int, ...] = (),
                 frame_stack: int = 3, action_dtype=np.float32, seed: int = 0, frame_dtype=np.uint8):
        if capacity < 2:
            raise ValueError(f"replay capacity must be >= 2, got {capacity}")
        self.capacity, self.frame_stack = capacity, frame_stack
        self.frames = np.zeros((capacity, *frame_shape), frame_dtype)
        self.actions = np.zeros((capacity, *action_shape), action_dtype)
        self.rewards = np.zeros(capacity, np.float32)
        self.terminal = np.zeros(capacity, bool)      # transition leaving slot g ends in a true terminal
        self.step = np.zeros(capacity, np.int64)      # index of slot g inside its episode
        self.episode_end = np.zeros(capacity, np.int64)  # global slot of the episode's last frame; -1 if open
        self.count = 0                                # global slots written so far
        self._episode_start = None
        self.rng = np.random.default_rng(seed)

    # ---------------------------------------------------------------- writing
    def _write_frame(self, frame: np.ndarray, step: int) -> None:
        i = self.count % self.capacity
        self.frames[i] = frame
        self.step[i] = step
        self.episode_end[i] = -1
        self.count += 1

    def start_episode(self, frame: np.ndarray) -> None:
        """Begin an episode with its first frame (after a reset, or after a life loss in Atari)."""
        if self._episode_start is not None:
            self._close_episode()
        self._episode_start = self.count
        self._write_frame(frame, 0)

    def add(self, action, reward: float, next_frame: np.ndarray, terminal: bool = False,
            episode_end: bool = False) -> None:
        """Record ``(a_t, r_t, terminal)`` on the newest slot and append ``f_{t+1}``.

        ``terminal`` is a true end of the MDP (no bootstrap); ``episode_end`` also covers time limits.
        """
        if self._episode_start is None:
            raise RuntimeError("call start_episode(first_frame) before add()")
        i = (self.count - 1) % self.capacity
        self.actions[i], self.rewards[i], self.terminal[i] = action, reward, terminal
        self._write_frame(next_frame, int(self.step[i]) + 1)
        if episode_end or terminal:
            self._close_episode()

    def _close_episode(self) -> None:
        first = max(self._episode_start, self.count - self.capacity)
        slots = np.arange(first, self.count) % self.capacity
        self.episode_end[slots] = self.count - 1
        self._episode_start = None

    def __len__(self) -> int:
        """Number of transitions currently stored (slots that have an action)."""
        return min(self.count, self.capacity) - self._open_slots()

    def _open_slots(self) -> int:
        if self.count == 0:
            return 0
        ends = self.episode_end[np.arange(max(0, self.count - self.capacity), self.count) % self.capacity]
        return int(np.unique(ends).size)  # one action-less last slot per episode in the window

    # ---------------------------------------------------------------- sampling
    def _valid(self, g: np.ndarray, horizon: int, allow_short: bool) -> np.ndarray:
        """Which global slots can start a window of ``horizon`` transitions."""
        i = g % self.capacity
        oldest = self.count - self.capacity
        stack_ok = g - np.minimum(self.step[i], self.frame_stack - 1) >= oldest
        end = self.episode_end[i]
        closed = end >= 0
        last = np.where(closed, end, self.count - 1)
        need = 1 if allow_short else horizon
        # Closed episodes may end a window early (terminal or time limit); open ones must reach horizon.
        enough = np.where(closed, last - g >= need, last - g >= horizon)
        return stack_ok & enough

    def _draw_uniform(self, batch_size: int, horizon: int, allow_short: bool) -> np.ndarray:
        low = max(0, self.count - self.capacity)
        if self.count - low < horizon + 1:
            raise ValueError(f"replay holds {len(self)} transitions; cannot sample windows of {horizon}")
        g = self.rng.integers(low, self.count, size=batch_size)
        for _ in range(1000):
            bad = ~self._valid(g, horizon, allow_short)
            if not bad.any():
                return g
            g[bad] = self.rng.integers(low, self.count, size=int(bad.sum()))
        raise ValueError("could not find valid replay windows: too few complete transitions stored")

    _draw = _draw_uniform  # how sample() draws its slots (by priority in PrioritizedReplayBuffer)

    def _stack(self, g: np.ndarray) -> np.ndarray:
        """Stacked observations at global slots ``g``: ``(B, k*C, H, W)``."""
        i = g % self.capacity
        back = np.arange(self.frame_stack - 1, -1, -1)                 # k-1, ..., 0
        idx = g[:, None] - np.minimum(back[None, :], self.step[i][:, None])
        frames = self.frames[idx % self.capacity]                      # (B, k, C, H, W)
        return frames.reshape(len(g), -1, *frames.shape[3:])

    def sample(self, batch_size: int, n_step: int = 1, gamma: float = 0.99) -> dict[str, torch.Tensor]:
        """A batch of n-step transitions ``obs, action, reward, next_obs, discount``.

        ``reward = sum_{k<n} gamma^k r_{t+k}`` and ``discount = gamma^n`` (0 after a terminal), with
        ``n`` cut short where the episode ends first. ``obs``/``next_obs`` are uint8 ``(B, k*C, H, W)``.
        """
        g = self._draw(batch_size, n_step, allow_short=True)
        i = g % self.capacity
        end = self.episode_end[i]
        last = np.where(end >= 0, end, self.count - 1)
        n = np.minimum(n_step, last - g)
        reward = np.zeros(batch_size, np.float32)
        alive = np.ones(batch_size, np.float32)
        for k in range(n_step):
            use = k < n
            j = (g + k) % self.capacity
            reward += np.where(use, alive * gamma ** k * self.rewards[j], 0.0).astype(np.float32)
            alive *= np.where(use & self.terminal[j], 0.0, 1.0).astype(np.float32)
        discount = (gamma ** n * alive).astype(np.float32)
        return {
            "obs": torch.from_numpy(self._stack(g)),
            "action": torch.from_numpy(self.actions[i]),
            "reward": torch.from_numpy(reward)[:, None],
            "next_obs": torch.from_numpy(self._stack(g + n)),
            "discount": torch.from_numpy(discount)[:, None],
        }

    def sample_sequences(self, batch_size: int, length: int) -> dict[str, torch.Tensor]:
        """Windows of ``length`` consecutive transitions inside one episode (for SPR/PlayVirtual losses).

        ``obs: (B, length+1, k*C, H, W)``, ``action: (B, length, ...)``, ``reward``/``terminal: (B, length)``.
        """
        g = self._draw_uniform(batch_size, length, allow_short=False)
        steps = g[:, None] + np.arange(length + 1)[None, :]
        obs = np.stack([self._stack(steps[:, t]) for t in range(length + 1)], axis=1)
        j = steps[:, :-1] % self.capacity
        return {"obs": torch.from_numpy(obs), "action": torch.from_numpy(self.actions[j]),
                "reward": torch.from_numpy(self.rewards[j]), "terminal": torch.from_numpy(self.terminal[j])}

    # ---------------------------------------------------------------- persistence
    _ARRAYS = ("frames", "actions", "rewards", "terminal", "step", "episode_end")

    def save(self, file) -> None:
        """Write the filled part of the buffer and the sampler state as an ``.npz`` to ``file`` (a path or
        a binary file object: the checkpoint passes one it flushes and fsyncs)."""
        n = min(self.count, self.capacity)
        meta = np.array([self.count, -1 if self._episode_start is None else self._episode_start], np.int64)
        np.savez(file, meta=meta, rng=np.array(json.dumps(self.rng.bit_generator.state)), **self._extra_scalars(),
                 **{k: getattr(self, k)[:n] for k in self._ARRAYS})

    def _extra_scalars(self) -> dict[str, np.ndarray]:
        """Further scalars :meth:`save` writes (none here; a subclass's sampler state)."""
        return {}

    def load(self, path: Path) -> None:
        """Restore a buffer written by :meth:`save` into this (same-shaped) buffer."""
        with np.load(path, allow_pickle=False) as data:
            n = len(data["frames"])
            if (n > self.capacity or data["frames"].shape[1:] != self.frames.shape[1:]
                    or data["frames"].dtype != self.frames.dtype):
                raise ValueError(f"replay file {path} does not match this buffer's shape")
            for k in self._ARRAYS:
                getattr(self, k)[:n] = data[k]
            self.count, start = (int(x) for x in data["meta"])
            self._episode_start = None if start < 0 else start
            self.rng.bit_generator.state = json.loads(str(data["rng"]))


class PrioritizedReplayBuffer(ReplayBuffer):
    """Proportional prioritised replay (Schaul et al. 2016), as SPR and DER use it (baselines.md §6).

    :meth:`sample` draws a transition with probability ``P(i) = p_i^alpha / sum_j p_j^alpha`` over the
    transitions that can start a window, and gives it the importance weight ``w_i = (N P(i))^-beta``
    divided by the batch's largest (rlpyt/SPR's normalisation; ``N`` = transitions that can be drawn).
    ``beta`` anneals linearly from ``beta0`` to 1 over the first ``beta_steps`` slots written (one per
    agent step: over training). A new transition gets the largest priority seen so far;
    :meth:`update_priorities` sets ``p_i = |value_i| + eps`` after an update. :meth:`sample_sequences`
    (the auxiliary losses' windows) stays uniform.

    Sampling is ``O(N)`` per batch (the validity of every stored slot, then a cumulative sum; no sum
    tree): 17.8 ms per batch of 32 at n-step 10 with 100k slots against 2.1 ms uniform, 4.3 against
    2.2 ms at the 25k slots of a ``small`` Atari run (``benchmarks/replay_sampling.py``, the Xeon of
    2026-12-16), beside a ``der`` update of about 80 ms; most of it is the validity check.
    """

    def __init__(self, capacity: int, frame_shape: tuple[int, ...], action_shape: tuple[int, ...] = (),
                 frame_stack: int = 3, action_dtype=np.float32, seed: int = 0, frame_dtype=np.uint8,
                 alpha: float = 0.5, beta0: float = 0.4, beta_steps: int = 100_000, eps: float = 1e-6):
        if alpha < 0 or not 0 <= beta0 <= 1 or beta_steps < 1 or eps <= 0:
            raise ValueError(f"prioritised replay needs alpha >= 0, 0 <= beta0 <= 1, beta_steps >= 1 and "
                             f"eps > 0; got alpha={alpha}, beta0={beta0}, beta_steps={beta_steps}, eps={eps}")
        super().__init__(capacity, frame_shape, action_shape, frame_stack, action_dtype, seed, frame_dtype)
        self.alpha, self.beta0, self.beta_steps, self.eps = alpha, beta0, beta_steps, eps
        self.priority = np.zeros(capacity, np.float64)
        self.max_priority = 1.0
        self._last_draw = None

    @property
    def beta(self) -> float:
        """The importance-sampling exponent now: ``beta0`` at the start, 1 after ``beta_steps`` slots."""
        return self.beta0 + (1.0 - self.beta0) * min(1.0, self.count / self.beta_steps)

    def _write_frame(self, frame: np.ndarray, step: int) -> None:
        self.priority[self.count % self.capacity] = self.max_priority
        super()._write_frame(frame, step)

    def probabilities(self, horizon: int = 1, allow_short: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``(g, P)``: the stored global slots and each one's sampling probability (0 where no window of
        ``horizon`` transitions can start there)."""
        g = np.arange(max(0, self.count - self.capacity), self.count)
        p = self.priority[g % self.capacity] ** self.alpha * self._valid(g, horizon, allow_short)
        total = p.sum()
        if not total > 0:
            raise ValueError(f"replay holds {len(self)} transitions; cannot sample windows of {horizon}")
        return g, p / total

    def _draw(self, batch_size: int, horizon: int, allow_short: bool) -> np.ndarray:
        g, prob = self.probabilities(horizon, allow_short)
        cdf = np.cumsum(prob)
        pick = np.minimum(np.searchsorted(cdf, self.rng.random(batch_size) * cdf[-1], side="right"), len(g) - 1)
        self._last_draw = (g[pick], prob[pick], int((prob > 0).sum()))
        return g[pick]

    def sample(self, batch_size: int, n_step: int = 1, gamma: float = 0.99) -> dict[str, torch.Tensor]:
        """:meth:`ReplayBuffer.sample` drawn by priority, plus ``weights (B, 1)`` (importance weights, at
        most 1) and ``index (B,)`` (the global slots drawn, for :meth:`update_priorities`)."""
        batch = super().sample(batch_size, n_step, gamma)
        index, prob, n = self._last_draw
        weights = (n * prob) ** -self.beta
        batch["weights"] = torch.from_numpy((weights / weights.max()).astype(np.float32))[:, None]
        batch["index"] = torch.from_numpy(index)
        return batch

    def update_priorities(self, index, values) -> None:
        """``p_i = |value_i| + eps`` for the global slots ``index`` (a batch's ``index``; e.g. each
        transition's loss). Slots overwritten since the batch was drawn are left alone."""
        index = np.asarray(index, np.int64)
        values = np.abs(np.asarray(values, np.float64)) + self.eps
        if index.shape != values.shape:
            raise ValueError(f"index {index.shape} and values {values.shape} differ in shape")
        live = index >= self.count - self.capacity
        self.priority[index[live] % self.capacity] = values[live]
        if live.any():
            self.max_priority = max(self.max_priority, float(values[live].max()))

    _ARRAYS = ReplayBuffer._ARRAYS + ("priority",)

    def _extra_scalars(self) -> dict[str, np.ndarray]:
        return {"max_priority": np.array(self.max_priority)}

    def load(self, path: Path) -> None:
        with np.load(path, allow_pickle=False) as data:
            if "priority" not in data:
                raise ValueError(f"replay file {path} has no priorities: it was saved by a uniform buffer")
            self.max_priority = float(data["max_priority"])
        super().load(path)
