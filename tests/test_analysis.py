"""Fig. 1 / Fig. 2 / Fig. 6 helpers on tiny inputs with known answers."""
import numpy as np
import pytest
import torch

from dr2_lite import analysis
from dr2_lite.agents.sac import SACAgent, SACConfig


def test_embedding_image_scales_and_packs_rgb():
    z = np.array([[0.0, 10.0, 5.0, 1.0], [2.0, 20.0, 5.0, 3.0]])
    img = analysis.embedding_image(z)
    assert img.shape == (2, 2, 3)
    np.testing.assert_allclose(img[:, 0], [[0, 0, 0], [1, 1, 0]])  # dim 2 is constant -> 0
    np.testing.assert_allclose(img[:, 1], [[0, 0, 0], [1, 0, 0]])  # dim 3, then zero padding


def test_redundancy_stats_known_cases():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(500, 1))
    duplicated = np.hstack([x, 2 * x, -x])  # one direction, three copies
    s = analysis.redundancy_stats(duplicated)
    assert s["mean_abs_offdiag_corr"] == pytest.approx(1.0)
    assert s["effective_rank"] == pytest.approx(1.0, abs=1e-6)
    white = np.linalg.qr(rng.normal(size=(500, 4)))[0] * np.sqrt(500)  # orthogonal columns
    w = analysis.redundancy_stats(white - white.mean(0))
    assert w["effective_rank"] == pytest.approx(4.0, rel=0.05) and w["mean_abs_offdiag_corr"] < 0.1
    assert analysis.redundancy_stats(np.hstack([x, np.ones((500, 1))]))["dead_dims"] == 1
    with pytest.raises(ValueError, match=r"\(N, D\)"):
        analysis.redundancy_stats(np.zeros(5))


def test_random_masks_zero_the_requested_share():
    m = analysis.random_masks(50, 0.2, 4, seed=1)
    assert m.shape == (4, 50) and set((m == 0).sum(1)) == {10}
    assert not np.array_equal(m[0], m[1])
    with pytest.raises(ValueError, match="ratio"):
        analysis.random_masks(5, 1.5, 1)


def tiny_agent():
    torch.manual_seed(0)
    return SACAgent((9, 84, 84), (1,), SACConfig(hidden_dim=16, num_filters=4))


def test_test_time_mask_changes_features_and_grad_cam_is_a_map():
    agent = tiny_agent()
    frames = np.random.default_rng(0).integers(0, 255, (3, 9, 84, 84), dtype=np.uint8)
    z = analysis.encode(agent, frames)
    agent.test_mask = torch.zeros(agent.cfg.feature_dim)
    assert np.all(analysis.encode(agent, frames) == 0)
    agent.test_mask = None
    assert z.shape == (3, agent.cfg.feature_dim) and np.abs(z).sum() > 0
    for target in ("q", "actor"):
        cam = analysis.grad_cam(agent, frames[0], target=target)
        assert cam.shape == (84, 84) and cam.min() >= 0 and cam.max() <= 1
    with pytest.raises(ValueError, match="target"):
        analysis.grad_cam(agent, frames[0], target="value")


class _Env:
    """A one-step env whose reward is the action: returns reveal the test-time mask's effect."""
    frame_stack = 3

    def reset(self, *, seed=None, options=None):
        return np.zeros((3, 84, 84), np.uint8), {}

    def step(self, action):
        return np.zeros((3, 84, 84), np.uint8), float(action[0]), False, True, {}


def test_masked_evaluation_rows_and_restores_the_agent():
    agent = tiny_agent()
    df = analysis.masked_evaluation(agent, _Env(), ratios=(0.0, 0.5), masks_per_ratio=3, episodes=1)
    assert list(df["ratio"]) == [0.0, 0.5, 0.5, 0.5] and list(df["dims_zeroed"]) == [0, 25, 25, 25]
    assert agent.test_mask is None
    assert df["episode_return"].nunique() > 1  # different masks, different actions
    assert list(df["beats_band"]) == list(df["beats_unmasked"])  # one unmasked evaluation: the band is that one



def test_mask_ranking_zeroes_the_masks_lowest_highest_and_random_dims_on_paired_episodes():
    from dr2_lite.plugin import DR2Config

    torch.manual_seed(0)
    agent = SACAgent((9, 84, 84), (1,), SACConfig(hidden_dim=16, num_filters=4), dr2=DR2Config())
    with torch.no_grad():  # weights rising with the dim index: lowest = 0..2, highest = 47..49
        agent.dr2.mask.logits.copy_(torch.linspace(-2.0, 2.0, agent.cfg.feature_dim))
    df = analysis.mask_ranking_evaluation(agent, _Env(), k=3, episodes=2, n_random=2, seed=5)
    assert list(dict.fromkeys(df["setting"])) == ["none", "lowest 3", "highest 3", "random 3 #1", "random 3 #2"]
    dims = df.groupby("setting", sort=False)["dims"].first()
    assert dims["none"] == "" and dims["lowest 3"] == "0 1 2" and dims["highest 3"] == "47 48 49"
    rng = np.random.default_rng(5)
    assert dims["random 3 #1"] == " ".join(str(d) for d in rng.choice(50, 3, replace=False))
    assert df.groupby("setting").size().tolist() == [2] * 5 and agent.test_mask is None
    # the returns are the action with those dims zeroed: the same as evaluating by hand with that test mask
    keep = torch.ones(50)
    keep[[47, 48, 49]] = 0
    agent.test_mask = keep
    by_hand = analysis.evaluate(agent, _Env(), 2, seed=5)
    agent.test_mask = None
    assert df.loc[df["setting"] == "highest 3", "episode_return"].tolist() == pytest.approx(list(by_hand))

def test_masked_evaluation_unmasked_band():
    agent = tiny_agent()
    df = analysis.masked_evaluation(agent, _Env(), ratios=(0.0, 0.5), masks_per_ratio=4, episodes=1,
                                    unmasked_repeats=3)
    unmasked = df[df["ratio"] == 0]
    assert list(unmasked["mask"]) == [0, 1, 2] and (unmasked["dims_zeroed"] == 0).all()
    assert (df["episode_return"] > unmasked["episode_return"].max()).tolist() == df["beats_band"].tolist()
    assert not (df["beats_band"] & ~df["beats_unmasked"]).any()  # beyond the band is beyond the paired one
    with pytest.raises(ValueError, match="unmasked_repeats must be >= 1"):
        analysis.masked_evaluation(agent, _Env(), ratios=(0.0,), unmasked_repeats=0)


@pytest.mark.parametrize("training", [True, False])
def test_analysis_functions_leave_the_agents_mode_as_it_was(training):
    # A DER agent in eval mode turns its noisy nets off: an analysis between training steps must not.
    agent = tiny_agent()
    agent.train(training)
    frames = analysis.collect_observations(agent, _Env(), 2)
    assert agent.training is training and frames.shape == (2, 9, 84, 84)
    analysis.masked_evaluation(agent, _Env(), ratios=(0.0,), episodes=1)
    assert agent.training is training
    analysis.encode(agent, frames)
    analysis.grad_cam(agent, frames[0])
    assert agent.training is training and all(m.training is training for m in agent.modules())


class _ActionEchoEnv:
    """Each frame is filled with the last action taken, so the observations spell out the policy."""
    frame_stack = 1

    def __init__(self):
        from gymnasium import spaces

        self.action_space = spaces.Discrete(5)

    def reset(self, *, seed=None, options=None):
        return np.zeros((1, 84, 84), np.uint8), {}

    def step(self, action):
        return np.full((1, 84, 84), action, np.uint8), 0.0, False, False, {}


def test_observations_of_the_random_policy_depend_on_the_seed_only():
    first = analysis.collect_observations(None, _ActionEchoEnv(), 40, seed=3)
    actions = first[1:, 0, 0, 0]  # frame t+1 holds action t
    assert first.shape == (40, 1, 84, 84) and len(set(actions)) == 5  # all five actions drawn
    assert np.array_equal(first, analysis.collect_observations(None, _ActionEchoEnv(), 40, seed=3))
    assert not np.array_equal(first, analysis.collect_observations(None, _ActionEchoEnv(), 40, seed=4))


def test_q_spread_separates_state_from_action_dependence():
    states_only = np.array([[1.0, 1.0, 1.0], [3.0, 3.0, 3.0]])  # values move with the state, actions tie
    s = analysis.q_spread(states_only)
    assert s["value_std_over_states"] == pytest.approx(1.0)
    assert s["advantage_std_over_states"] == 0.0 and s["advantage_std_over_actions"] == 0.0
    held = np.array([[0.0, 1.0], [5.0, 6.0], [2.0, 3.0]])  # action 1 is 1 better everywhere
    s = analysis.q_spread(held)
    assert s["advantage_std_over_actions"] == pytest.approx(0.5) and s["advantage_std_over_states"] == 0.0
    assert s["greedy_top_share"] == 1.0
    flip = np.array([[0.0, 2.0], [2.0, 0.0]])  # the best action depends on the state
    s = analysis.q_spread(flip)
    assert s["advantage_std_over_states"] == pytest.approx(1.0) and s["greedy_top_share"] == 0.5
    with pytest.raises(ValueError, match="at least 2 actions"):
        analysis.q_spread(np.ones((3, 1)))


def test_notebooks_read_the_committed_tables_only_where_they_would_compute_them_from_the_shipped_agents():
    import pandas as pd

    from dr2_lite.experiments import NOTEBOOK_TABLES, notebook_table

    table = notebook_table("masked_evaluation", "small")
    committed = pd.read_csv(NOTEBOOK_TABLES / "masked_evaluation.csv")
    pd.testing.assert_frame_equal(table, committed)
    assert set(table["agent"]) == {"sac/base", "sac/dr2"}
    for kwargs in (dict(budget="ci"), dict(budget="small", train=True), dict(budget="small", seed=2)):
        assert notebook_table("masked_evaluation", **kwargs) is None
    assert notebook_table("no_such_table", "small") is None


class _CountingEnv:
    """Frames 0, 1, 2, ... (one channel, 1x1); an episode ends (terminated) every third step."""

    frame_stack = 2

    def __init__(self):
        self.t = 0

    def reset(self):
        self.t += 1
        return np.full((1, 1, 1), self.t, np.uint8), {}

    def step(self, action):
        self.t += 1
        return np.full((1, 1, 1), self.t, np.uint8), 0.0, self.t % 3 == 0, False, {}

    def random_action(self, rng):
        return 7


class _Recorder:
    def __init__(self):
        self.calls = []

    def start_episode(self, frame):
        self.calls.append(("start", int(frame[0, 0, 0])))

    def add(self, action, reward, frame, terminal, episode_end):
        self.calls.append(("add", action, int(frame[0, 0, 0]), terminal))


class _GreedyAgent:
    def __init__(self):
        self.seen = []

    def act(self, obs, deterministic):
        assert deterministic
        self.seen.append(obs[:, 0, 0].tolist())
        return 1


def test_fill_replay_plays_the_warm_up_without_the_agent_and_the_greedy_policy_with_it():
    env, replay = _CountingEnv(), _Recorder()
    analysis.fill_replay(None, env, replay, 4, np.random.default_rng(0))  # eps=1: the agent is never called
    assert replay.calls == [("start", 1), ("add", 7, 2, False), ("add", 7, 3, True),
                            ("start", 4), ("add", 7, 5, False), ("add", 7, 6, True)]
    env, replay, agent = _CountingEnv(), _Recorder(), _GreedyAgent()
    analysis.fill_replay(agent, env, replay, 3, np.random.default_rng(0), eps=0.0)
    assert [c[1] for c in replay.calls if c[0] == "add"] == [1, 1, 1]
    assert agent.seen == [[1, 1], [1, 2], [4, 4]]  # the stacked frames, reset repeating the first
