"""Evaluation's policy columns: episode length, the most frequent action and its share, action entropy."""
import math

import numpy as np
import pytest

from dr2_lite.evaluate import evaluate, evaluate_episodes


class CountdownEnv:
    """An episode of ``5 + seed % 3`` steps; reward 1 for action 2 (discrete) or for any action."""

    frame_stack, frame_shape = 1, (1,)

    def __init__(self, kind: str):
        self.kind, self.num_actions = kind, (4 if kind == "discrete" else None)

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.left = 5 + seed % 3
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.left -= 1
        reward = float(action == 2) if self.kind == "discrete" else 1.0
        return np.zeros(1, np.float32), reward, False, self.left == 0, {}


class Scripted:
    """Actions from a fixed cycle; remembers the train/eval mode it is put in."""

    def __init__(self, cycle):
        self.cycle, self.t, self.training = cycle, 0, True

    def act(self, obs, deterministic=False):
        self.t += 1
        return self.cycle[(self.t - 1) % len(self.cycle)]

    def eval(self):
        self.training = False

    def train(self, mode=True):
        self.training = mode


def test_discrete_columns_count_the_greedy_actions():
    agent = Scripted([2, 2, 2, 1])
    evaluation = evaluate_episodes(agent, CountdownEnv("discrete"), episodes=3, seed=0)
    assert list(evaluation.lengths) == [5, 6, 7] and agent.training  # seeds 0, 1, 2: 5 + seed % 3 steps
    counts = evaluation.action_counts()
    assert list(counts) == [0, 4, 14, 0] and evaluation.returns.sum() == 14
    cols = evaluation.columns()
    share = 14 / 18
    assert cols["episode_length"] == 6.0 and cols["top_action"] == 2
    assert cols["top_action_share"] == pytest.approx(share)
    assert cols["action_entropy"] == pytest.approx(-(share * math.log(share) + (1 - share) * math.log(1 - share)))


def test_a_held_action_has_share_one_and_zero_entropy():
    cols = evaluate_episodes(Scripted([3]), CountdownEnv("discrete"), episodes=2).columns()
    assert cols["top_action"] == 3 and cols["top_action_share"] == 1.0 and cols["action_entropy"] == 0.0


def test_continuous_actions_log_only_the_length():
    agent = Scripted([np.zeros(1, np.float32)])
    evaluation = evaluate_episodes(agent, CountdownEnv("continuous"), episodes=2, seed=1)
    assert evaluation.action_counts() is None
    assert evaluation.columns() == {"episode_length": 6.5}  # seeds 1000, 1001: 1000 % 3 = 1 -> 6, then 7
    assert list(evaluate(agent, CountdownEnv("continuous"), 2, seed=1)) == [6.0, 7.0]
