"""scripts/atari_representation.py: one set of random-policy states per game, each run's features and Q
on them, and DR2 read against the base of its game and seed."""
import importlib.util
import json
import types
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("atari_representation", ROOT / "scripts" / "atari_representation.py")
rep = importlib.util.module_from_spec(spec)
spec.loader.exec_module(rep)


class _Env:
    frame_stack = 1

    def __init__(self):
        from gymnasium import spaces

        self.action_space = spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        return np.zeros((1, 2, 2), np.uint8), {}

    def step(self, action):
        return np.full((1, 2, 2), action, np.uint8), 0.0, False, False, {}

    def close(self):
        pass


class _Agent(torch.nn.Module):
    """Features: the frame's 4 pixels and a constant 0; Q: the features' sum times ``scale`` per action."""

    def __init__(self, variant, scale):
        super().__init__()
        self.train_config = types.SimpleNamespace(agent="drq_eps", variant=variant, task="Pong", seed=1)
        self.env, self.scale = _Env(), scale

    def encoder(self, x):
        return torch.cat([x.float().flatten(1), torch.zeros(len(x), 1)], 1)

    def masked(self, h):
        return h

    def head(self, h):
        return h.sum(1, keepdim=True) * torch.tensor([[0.0, 1.0, -1.0]]) * self.scale

    def q_values(self, out):
        return out


def test_every_run_of_a_game_sees_the_same_states_and_dr2_is_read_against_its_base(tmp_path, monkeypatch):
    agents, made = {"base": _Agent("base", 1.0), "dr2": _Agent("dr2", 2.0)}, []
    runs = []
    for variant in agents:
        run = tmp_path / variant
        (run / "checkpoint").mkdir(parents=True)
        (run / "checkpoint" / "state.json").write_text(json.dumps({"agent_step": 7}))
        runs.append(run)
    monkeypatch.setattr(rep, "load_run_agent", lambda run: agents[run.name])
    monkeypatch.setattr(rep, "make_env", lambda task, seed, mode: made.append(task) or _Env())
    table = rep.describe(runs, states=30, seed=0)
    assert made == ["Pong"]  # one set of states for the game's two runs
    assert list(table["variant"]) == ["base", "dr2"] and (table["agent_step"] == 7).all()
    assert (table["dims"] == 5).all() and (table["dead_dims"] == 1).all() and (table["live_dims"] == 4).all()
    # the four pixels of a frame are equal: perfectly correlated among the varying dims, diluted over all five
    assert table["live_mean_abs_offdiag_corr"].tolist() == pytest.approx([1.0, 1.0])
    assert table["mean_abs_offdiag_corr"].tolist() == pytest.approx([12 / 20] * 2)
    # same states, Q twice as steep: the advantage moves twice as much with the state
    base, dr2 = table["advantage_std_over_states"]
    assert base > 0 and dr2 == pytest.approx(2 * base)
    lines = rep.reading(table)
    assert len(lines) == 3 and lines[-1].startswith("Pong drq_eps seed 1, dr2 against base")


def test_mean_pair_cosine_leaves_out_each_state_with_itself():
    assert rep.mean_pair_cosine(np.array([[1.0, 0.0], [0.0, 1.0]])) == 0.0
    assert rep.mean_pair_cosine(np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])) == pytest.approx(1.0)
