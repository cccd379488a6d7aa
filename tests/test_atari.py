"""Atari-100k: the env protocol against the raw ALE, HNS against Table 1, budgets, and CLI smoke runs."""
import math
import os
import subprocess
import sys
from types import SimpleNamespace

import cv2
import numpy as np
import pandas as pd
import pytest
import torch

from dr2_lite import paper
from dr2_lite.agents import UnknownAgentError, make_agent
from dr2_lite.resolve import agent_config
from dr2_lite.atari import ATARI_GAMES, AtariEnv, UnknownGameError
from dr2_lite.config import TrainConfig, eval_max_env_steps
from dr2_lite.envs import FrameStack, UnknownTaskError, make_env, task_kind
from dr2_lite.losses import project_distribution
from dr2_lite.nets import NoisyLinear
from dr2_lite.replay import PrioritizedReplayBuffer
from dr2_lite.loop import make_replay


def take(env, action):
    """One ``env.step`` as named fields: frame, reward, terminated, truncated, last, raw_reward, life_lost."""
    frame, reward, terminated, truncated, info = env.step(action)
    return SimpleNamespace(frame=frame, reward=reward, terminated=terminated, truncated=truncated,
                           last=terminated or truncated, **info)


def test_games_are_table_1():
    assert list(ATARI_GAMES) == paper.atari_games() and len(ATARI_GAMES) == 26


def test_unknown_game_lists_valid_names():
    with pytest.raises(UnknownGameError, match="MsPacman"):
        AtariEnv("Pacman")
    with pytest.raises(UnknownTaskError, match="KungFuMaster"):
        make_env("Pacman")


def test_shapes_and_dispatch():
    env = make_env("Pong", seed=0)
    frame, info = env.reset()
    assert info == {"lives": 0} and isinstance(env, AtariEnv) and task_kind("Pong") == "discrete" and task_kind("cartpole_swingup") == "continuous"
    assert frame.shape == (1, 84, 84) and frame.dtype == np.uint8
    assert (env.kind, env.action_repeat, env.frame_stack, env.action_shape, env.num_actions) == ("discrete", 4, 4, (), 6)
    with pytest.raises(ValueError, match="integer action"):
        env.step(6)
    env.close()


def test_frame_skip_and_max_pool_match_raw_ale():
    """4 raw frames per step, rewards summed, max of the last two grayscale screens, INTER_LINEAR 84x84."""
    import ale_py
    import gymnasium as gym

    gym.register_envs(ale_py)
    raw = gym.make("ALE/Pong-v5", frameskip=1, repeat_action_probability=0.0, full_action_space=False,
                   obs_type="grayscale", max_num_frames_per_episode=0)
    first, _ = raw.reset(seed=4)
    env = AtariEnv("Pong", seed=4, mode="eval", noop_max=0)
    np.testing.assert_array_equal(env.reset()[0][0], cv2.resize(first, (84, 84), interpolation=cv2.INTER_LINEAR))
    actions = np.random.default_rng(0).integers(6, size=60)
    for a in actions:
        total, screens = 0.0, []
        for _ in range(4):
            obs, r, *_ = raw.step(int(a))
            total += r
            screens.append(obs)
        expected = cv2.resize(np.maximum(screens[2], screens[3]), (84, 84), interpolation=cv2.INTER_LINEAR)
        step = take(env, a)
        np.testing.assert_array_equal(step.frame[0], expected)
        assert step.raw_reward == total
    raw.close()
    env.close()


def test_noop_starts():
    frames = set()
    for seed in range(6):
        env = AtariEnv("Pong", seed=seed)
        env.reset()
        n = env._ale.getEpisodeFrameNumber()
        assert 1 <= n <= 30
        frames.add(n)
        env.close()
    assert len(frames) > 1
    env = AtariEnv("Pong", seed=0, noop_max=0)
    env.reset()
    assert env._ale.getEpisodeFrameNumber() == 0


def _play_to_life_loss(env, seed=0, limit=2000):
    rng = np.random.default_rng(seed)
    for _ in range(limit):
        step = take(env, int(rng.integers(env.num_actions)))
        if step.life_lost or step.last:
            return step
    raise AssertionError("no life lost")


def test_life_loss_is_terminal_in_training_only():
    train, evaluation = AtariEnv("Breakout", seed=2, mode="train"), AtariEnv("Breakout", seed=2, mode="eval")
    train.reset(), evaluation.reset()
    s_train, s_eval = _play_to_life_loss(train), _play_to_life_loss(evaluation)
    assert s_train.life_lost and s_train.terminated and s_train.last
    assert s_eval.life_lost and not s_eval.terminated and not s_eval.last
    lives = train._ale.lives()
    train.reset()  # carries on with the same game: no lives restored
    assert train._ale.lives() == lives < 5


def test_reward_clipping_in_training_only():
    train, evaluation = AtariEnv("Asterix", seed=1, mode="train"), AtariEnv("Asterix", seed=1, mode="eval")
    train.reset(), evaluation.reset()
    rng = np.random.default_rng(1)
    for _ in range(1000):
        a = int(rng.integers(train.num_actions))
        st, se = take(train, a), take(evaluation, a)
        assert st.raw_reward == se.raw_reward == se.reward and st.reward == np.sign(se.raw_reward)
        if se.raw_reward > 1:
            break
        assert not st.life_lost
    assert se.raw_reward == 50 and st.reward == 1.0


def test_episode_cap_is_not_terminal():
    env = AtariEnv("Pong", seed=0, max_agent_steps=10)
    env.reset()
    steps = [take(env, 0) for _ in range(10)]
    assert [s.last for s in steps] == [False] * 9 + [True] and steps[-1].truncated and not steps[-1].terminated
    env.reset()  # a new game
    assert env._ale.getEpisodeFrameNumber() <= 30
    capped = make_env("Pong", mode="eval", eval_max_env_steps=2000)
    assert capped.max_agent_steps == 500 and make_env("Pong", mode="train").max_agent_steps == 27_000


def test_state_resumes_after_a_lost_life():
    a = AtariEnv("Breakout", seed=3)
    a.reset()
    _play_to_life_loss(a)
    state = a.get_state()
    assert state["continue"] and state["ale"] is not None
    b = AtariEnv("Breakout", seed=99)
    b.set_state(state)
    np.testing.assert_array_equal(a.reset()[0], b.reset()[0])
    for action in (1, 2, 3, 1, 0):
        np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])


def test_seeding_reproduces_episodes():
    a, b = AtariEnv("MsPacman", seed=5), AtariEnv("MsPacman", seed=5)
    np.testing.assert_array_equal(a.reset()[0], b.reset()[0])
    for action in (1, 2, 3, 4):
        np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])


def test_hns_against_table_1():
    # Table 1: Pong Human 14.6, Random -20.7; Breakout Human 30.5, Random 1.7.
    assert math.isclose(paper.human_normalized_score(0.0, "Pong"), 20.7 / 35.3)
    assert math.isclose(paper.human_normalized_score(14.6, "Pong"), 1.0)
    assert math.isclose(paper.human_normalized_score(1.7, "Breakout"), 0.0)
    assert math.isclose(paper.human_normalized_score(16.1, "Breakout"), 14.4 / 28.8)


def test_atari_budgets():
    full = TrainConfig(task="Pong", budget="full").resolved()
    assert (full.env_steps, full.eval_every, full.eval_episodes, full.init_agent_steps) == (400_000, 400_000, 100, 2000)
    assert TrainConfig(task="cartpole_swingup", budget="full").resolved().env_steps == 100_000
    assert eval_max_env_steps(TrainConfig(task="Pong", budget="ci").resolved()) == 2000
    assert eval_max_env_steps(TrainConfig(task="cartpole_swingup", budget="ci").resolved()) is None


def test_c51_projection_exact():
    support = torch.tensor([-1.0, 0.0, 1.0])
    probs = torch.tensor([[0.0, 1.0, 0.0], [0.2, 0.3, 0.5]])
    out = project_distribution(probs, torch.tensor([[0.5], [0.0]]), torch.tensor([[0.0], [1.0]]), support)
    torch.testing.assert_close(out, torch.tensor([[0.0, 0.5, 0.5], [0.2, 0.3, 0.5]]))
    # r = 1, discount 0.5: atoms -> 0.5, 1, 1.5 (clipped to 1): mass 0.2 split 0.1/0.1, the rest on 1.
    out = project_distribution(probs[1:], torch.tensor([[1.0]]), torch.tensor([[0.5]]), support)
    torch.testing.assert_close(out, torch.tensor([[0.0, 0.1, 0.9]]))


class DelayedCue:
    """A two-step pixel task: the first frame lights the left or the right half; the action taken on it
    is rewarded (1 for the lit side's action, else 0) one step later, whatever the second action, so
    the value has to travel through the n-step return. Q(cue, right action) = gamma, the other 0."""

    kind, name, frame_shape, frame_stack, action_shape, num_actions = "discrete", "cue", (1, 84, 84), 4, (), 2

    @staticmethod
    def frame(cue=None):
        f = np.full((1, 84, 84), 128, np.uint8)
        if cue is not None:
            f[:] = 0
            f[:, :, cue * 42:(cue + 1) * 42] = 255
        return f


@pytest.mark.parametrize("name, variant, prioritized", [
    ("der", "base", False), ("der", "dr2", False), ("der", "base", True),
    ("drq_eps", "base", False), ("drq_eps", "dr2", False),
    ("playvirtual_atari_cpu", "base", False), ("playvirtual_atari_cpu", "dr2", False),
])
def test_der_learns_a_delayed_pixel_cue(name, variant, prioritized):
    """An agent that runs is not an agent that learns: from 300 episodes of random actions, 80 updates
    of the real DER, DrQ(eps) or PlayVirtual-Atari config (with and without DR2, with uniform or
    prioritised replay) must rank the rewarded action first and value it near gamma. Fails on a broken
    target (C51 or scalar), n-step sum, action alignment in the replay, importance weights or mask, or
    an auxiliary loss that swamps the Q-learning. PlayVirtual's windows are cut to K = 2, the length of
    this task's episodes (its own K, 5 or 9, cannot be drawn from them); `playvirtual_atari` is the same
    agent with the paper's sizes (K, M, batch, 2 updates per step), 3x the time of this test, so only the
    CPU-sized one runs here."""
    torch.manual_seed(0)
    env, rng = DelayedCue(), np.random.default_rng(0)
    window = {"jumps": 2} if name.startswith("playvirtual") else {}
    acfg = agent_config(name, "cue", {"prioritized_replay": prioritized, **window})
    agent = make_agent(name, env, variant, acfg)
    replay = make_replay(env, agent, 1000, total_agent_steps=1000, seed=0)
    assert isinstance(replay, PrioritizedReplayBuffer) == prioritized
    for _ in range(300):
        cue, first = int(rng.integers(2)), int(rng.integers(2))
        replay.start_episode(env.frame(cue))
        replay.add(first, 0.0, env.frame())
        replay.add(int(rng.integers(2)), float(first == cue), env.frame(), terminal=True, episode_end=True)

    def q_values(cue):
        with torch.no_grad():
            obs = torch.from_numpy(FrameStack(4).reset(env.frame(cue)))[None]
            return agent.q_values(agent.head(agent.masked(agent.encoder(obs))))[0]

    for _ in range(80):
        info = agent.update(replay, 32)
    assert not window or info["fp_loss"] > 0  # the auxiliary loss ran beside the Q-learning
    if prioritized:  # the updates wrote each sampled transition's loss back as its priority
        assert replay.max_priority > 1.0 and len(np.unique(replay.priority[:900])) > 100
    agent.eval()
    gamma = agent.cfg.gamma
    for cue in (0, 1):
        q = q_values(cue)
        assert agent.act(FrameStack(4).reset(env.frame(cue)), deterministic=True) == cue
        assert abs(q[cue] - gamma) < 0.3 and abs(q[1 - cue]) < 0.25, (cue, q)


def test_drq_eps_explores_with_a_decaying_epsilon():
    """DrQ(eps)'s training eps falls linearly from 1 to 0.01 over 5000 agent steps of learning; at 1 the
    training action is uniform, in evaluation eps is 0.001. DER draws no exploration randoms at all, so
    its runs stay what they were before eps-greedy existed."""
    env = DelayedCue()
    obs = FrameStack(4).reset(env.frame(0))
    agent = make_agent("drq_eps", env, "base", agent_config("drq_eps", "cue"))
    assert not any(isinstance(m, NoisyLinear) and m.noisy for m in agent.modules())
    assert agent.train_epsilon() == 1.0
    assert {agent.act(obs) for _ in range(40)} == {0, 1}
    agent.num_updates = 2500
    assert math.isclose(agent.train_epsilon(), 1 - 0.99 * 0.5)
    agent.num_updates = 50_000
    assert agent.train_epsilon() == 0.01
    der = make_agent("der", env, "base", agent_config("der", "cue"))
    assert der.train_epsilon() == 0.0
    before = torch.get_rng_state()
    der.act(obs)
    assert torch.equal(before, torch.get_rng_state())


def test_fused_adam_takes_the_same_step():
    """The fused Adam kernel (DERConfig.fused_adam, the default) moves the weights as the per-tensor loop does."""
    env, agents = DelayedCue(), []
    for fused in (False, True):
        torch.manual_seed(0)
        agents.append(make_agent("der", env, "base", agent_config("der", "cue", {"fused_adam": fused})))
    theta = [a.theta_optimizer.param_groups[0]["params"] for a in agents]
    for p in theta[0]:
        p.grad = torch.randn_like(p)
    for agent, params in zip(agents, theta):
        for p, g in zip(params, theta[0]):
            p.grad = g.grad.clone()
        for _ in range(3):
            agent.optimizer.step()
    assert agents[1].optimizer.defaults["fused"] and not agents[0].optimizer.defaults["fused"]
    for a, b in zip(*theta):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)


def test_continuous_agent_on_atari_is_refused():
    with pytest.raises(UnknownAgentError, match=r"continuous actions\) but task 'Pong' is one of the Atari games.*agents for it: der"):
        make_agent("sac", make_env("Pong"))


# ---------------------------------------------------------------- CLI smoke runs
def cli(*args):
    result = subprocess.run([sys.executable, "-m", "dr2_lite", "train", *args], capture_output=True, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=600)
    assert result.returncode == 0, f"exit {result.returncode}\n{result.stdout}\n{result.stderr}"


def _finite(path):
    """Rows written; no inf anywhere, and the last row (after updates began) finite in every column."""
    frame = pd.read_csv(path)
    numbers = frame.select_dtypes("number").to_numpy()
    assert len(frame) and not np.isinf(numbers).any() and np.isfinite(numbers[-1]).all(), path
    return frame


def test_der_pong_smoke(tmp_path):
    """The issue's command: 500 agent steps of Pong, evaluation at 0 and 2000 capped at 2000 frames."""
    cli("--agent", "der", "--task", "Pong", "--budget", "ci", "--env-steps", "2000", "--eval-every", "2000",
        "--eval-episodes", "1", "--init-agent-steps", "100", "--batch-size", "16", "--threads", "1",
        "--no-progress", "--out", str(tmp_path))
    evals = _finite(tmp_path / "eval.csv")
    assert list(evals.env_step) == [0, 2000] and (evals.episode_return >= -21).all()
    # What the policy did: episodes of at most the 2000-frame cap (500 agent steps), an action of Pong's 6.
    assert ((evals.episode_length > 0) & (evals.episode_length <= 500)).all()
    assert evals.top_action.between(0, 5).all() and (evals.top_action_share > 0).all()
    assert (evals.top_action_share <= 1).all() and evals.action_entropy.between(0, np.log(6) + 1e-9).all()


# Breakout loses lives every few dozen random steps, so train.csv gets rows with losses in 400 agent steps (updates from 300).
@pytest.mark.parametrize("agent, flags", [
    ("der", ["--dr2"]), ("der", ["--dr2-no-rr"]), ("der", ["--dr2-no-mask"]), ("drq_eps", ["--dr2"]),
    ("playvirtual_atari_cpu", []), ("playvirtual_atari_cpu", ["--dr2"]),
    ("playvirtual_atari_cpu", ["--dr2-no-rr"]), ("playvirtual_atari_cpu", ["--dr2-no-mask"]),
    ("playvirtual_atari", ["--set", "jumps=2"]), ("plastic", ["--set", "reset_every=40"]),
])
def test_agent_smoke(tmp_path, agent, flags):
    cli("--agent", agent, "--task", "Breakout", "--budget", "ci", "--env-steps", "1600", "--eval-every", "1600",
        "--eval-episodes", "1", "--init-agent-steps", "300", "--batch-size", "8", "--threads", "1",
        "--no-progress", "--out", str(tmp_path), *flags)
    _finite(tmp_path / "eval.csv")
    train = _finite(tmp_path / "train.csv")
    assert "rl_loss" in train
    if "--dr2" in flags:
        assert {"rr_loss", "mask_mean"} <= set(train)
    if agent.startswith("playvirtual"):
        assert {"fp_loss", "vc_loss"} <= set(train)
    if agent == "plastic":
        assert {"sam_sharpness", "head_reset", "dormant_ratio"} <= set(train)
