"""Evaluation: full episodes with deterministic actions (the paper protocol: 10 episodes, mean action).

Each evaluation episode is seeded from ``(seed, episode index)`` alone, so evaluating the same agent
twice gives the same returns and evaluation never disturbs the training RNG streams.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .envs import FrameStack


@dataclass
class Episode:
    """One evaluation episode: its return, its length in agent steps, and (discrete actions) how often
    each action was taken (``None`` for continuous actions)."""

    ret: float
    length: int
    action_counts: np.ndarray | None


def play_episode(agent, env, seed: int, deterministic: bool = True, max_agent_steps: int | None = None) -> Episode:
    """One episode of ``agent`` in ``env`` started from seed ``seed``."""
    discrete = getattr(env, "kind", "continuous") == "discrete"
    counts = np.zeros(env.num_actions, np.int64) if discrete else None
    stack = FrameStack(env.frame_stack)
    obs = stack.reset(env.reset(seed=seed)[0])
    total, steps = 0.0, 0
    while True:
        action = agent.act(obs, deterministic=deterministic)
        if discrete:
            counts[int(action)] += 1
        frame, reward, terminated, truncated, _ = env.step(action)
        total += reward
        steps += 1
        if terminated or truncated or (max_agent_steps is not None and steps >= max_agent_steps):
            return Episode(total, steps, counts)
        obs = stack.push(frame)


@dataclass
class Evaluation:
    """The episodes of one evaluation, and what they say about the policy beyond its return."""

    episodes: list[Episode]

    @property
    def returns(self) -> np.ndarray:
        return np.array([e.ret for e in self.episodes])

    @property
    def lengths(self) -> np.ndarray:
        """Episode lengths in agent steps."""
        return np.array([e.length for e in self.episodes])

    def action_counts(self) -> np.ndarray | None:
        """How often each action was taken over all the episodes (discrete actions; else ``None``)."""
        counts = [e.action_counts for e in self.episodes if e.action_counts is not None]
        return np.sum(counts, axis=0) if counts else None

    def columns(self) -> dict[str, float | int]:
        """``eval.csv``'s policy columns: ``episode_length`` (mean agent steps per episode) and, for discrete
        actions, ``top_action`` (the most frequent one), ``top_action_share`` (its share of all steps: 1.0
        is a held action) and ``action_entropy`` (nats of the pooled action frequencies; log(A) is uniform)."""
        out: dict[str, float | int] = {"episode_length": float(self.lengths.mean())}
        counts = self.action_counts()
        if counts is not None and counts.sum() > 0:
            p = counts / counts.sum()
            nz = p[p > 0]
            out.update(top_action=int(counts.argmax()), top_action_share=float(p.max()),
                       action_entropy=float(-(nz * np.log(nz)).sum()))
        return out


def evaluate_episodes(agent, env, episodes: int, seed: int = 0) -> Evaluation:
    """``episodes`` evaluation episodes (episode ``i`` seeded ``seed * 1000 + i``); the agent is given back
    in the mode (train or eval) it came in."""
    was_training = getattr(agent, "training", True)
    agent.eval()
    try:
        return Evaluation([play_episode(agent, env, seed=seed * 1000 + i) for i in range(episodes)])
    finally:
        agent.train(was_training)


def evaluate(agent, env, episodes: int, seed: int = 0) -> np.ndarray:
    """Returns of ``episodes`` evaluation episodes, shape ``(episodes,)`` (:func:`evaluate_episodes`)."""
    return evaluate_episodes(agent, env, episodes, seed).returns


class RandomPolicy:
    """Uniform random actions: the floor every learning curve is read against."""

    def __init__(self, env, seed: int = 0):
        self.env, self.rng = env, np.random.default_rng(seed)

    def act(self, obs, deterministic: bool = True):
        return self.env.random_action(self.rng)

    def eval(self):
        return self

    def train(self, mode: bool = True):
        return self


def random_policy_returns(task: str, episodes: int, seed: int = 0) -> np.ndarray:
    """Returns of a uniform random policy on ``task`` over ``episodes`` seeded episodes."""
    from .envs import make_env

    env = make_env(task, seed=seed, mode="eval")  # Atari: full games, raw score
    try:
        return evaluate(RandomPolicy(env, seed), env, episodes, seed=seed)
    finally:
        env.close()
