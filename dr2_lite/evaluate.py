"""Evaluation: full episodes with deterministic actions (the paper protocol: 10 episodes, mean action).

Each evaluation episode is seeded from ``(seed, episode index)`` alone, so evaluating the same agent
twice gives the same returns and evaluation never disturbs the training RNG streams.
"""
from __future__ import annotations

import numpy as np

from .envs import FrameStack


def run_episode(agent, env, seed: int, deterministic: bool = True, max_agent_steps: int | None = None) -> float:
    """Return of one episode of ``agent`` in ``env`` started from seed ``seed``."""
    env.seed(seed)
    stack = FrameStack(env.frame_stack)
    obs = stack.reset(env.reset())
    total, steps = 0.0, 0
    while True:
        step = env.step(agent.act(obs, deterministic=deterministic))
        total += step.reward
        steps += 1
        if step.last or (max_agent_steps is not None and steps >= max_agent_steps):
            return total
        obs = stack.push(step.frame)


def evaluate(agent, env, episodes: int, seed: int = 0) -> np.ndarray:
    """Returns of ``episodes`` evaluation episodes, shape ``(episodes,)``; the agent is given back in the
    mode (train or eval) it came in."""
    was_training = getattr(agent, "training", True)
    agent.eval()
    try:
        return np.array([run_episode(agent, env, seed=seed * 1000 + i) for i in range(episodes)])
    finally:
        agent.train(was_training)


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
