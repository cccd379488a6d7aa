"""DMC wrapper: shapes, action repeat, seeding, errors."""
import numpy as np
import pytest

from dr2_lite.envs import TASKS, DMCEnv, FrameStack, UnknownTaskError, make_env


@pytest.fixture(scope="module")
def cartpole():
    env = make_env("cartpole_swingup", seed=3)
    yield env
    env.close()


def test_shapes_and_action_repeat(cartpole):
    frame, info = cartpole.reset()
    assert info == {} and frame.shape == (3, 84, 84) and frame.dtype == np.uint8
    assert cartpole.action_repeat == 8 and cartpole.action_shape == (1,)
    steps = 0
    while True:
        _, reward, terminated, truncated, _ = cartpole.step(np.zeros(1, np.float32))
        steps += 1
        assert 0.0 <= reward <= 8.0  # at most 1 per env step, 8 env steps per agent step
        assert not terminated  # the time limit truncates; DMC tasks have no terminal state
        if truncated:
            break
    assert steps == 1000 // 8


def test_seeding_reproduces_episodes():
    a, b = make_env("cartpole_swingup", seed=5), make_env("cartpole_swingup", seed=5)
    c = make_env("cartpole_swingup", seed=6)
    fa, fb, fc = a.reset()[0], b.reset()[0], c.reset()[0]
    np.testing.assert_array_equal(fa, fb)
    assert not np.array_equal(fa, fc)
    action = np.array([0.7], np.float32)
    np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])
    state = a.get_state()
    first = a.reset()[0]
    a.set_state(state)
    np.testing.assert_array_equal(a.reset()[0], first)
    np.testing.assert_array_equal(c.reset(seed=5)[0], fa)  # reset(seed=) re-seeds as the constructor does
    for env in (a, b, c):
        env.close()


def test_unknown_task_lists_valid_ones():
    with pytest.raises(UnknownTaskError, match="cartpole_swingup"):
        DMCEnv("cartpole_balance")


def test_bad_action_shape(cartpole):
    cartpole.reset()
    with pytest.raises(ValueError, match="shape"):
        cartpole.step(np.zeros(3, np.float32))


def test_all_paper_tasks_known():
    paper = {"finger_spin", "cartpole_swingup", "reacher_easy", "cheetah_run", "walker_walk", "ball_in_cup_catch"}
    assert paper <= set(TASKS)
    assert {t: TASKS[t][2] for t in paper} == {"finger_spin": 2, "cartpole_swingup": 8, "reacher_easy": 4,
                                              "cheetah_run": 4, "walker_walk": 2, "ball_in_cup_catch": 4}


def test_frame_stack():
    fs = FrameStack(3)
    f0, f1 = np.zeros((3, 2, 2), np.uint8), np.ones((3, 2, 2), np.uint8)
    assert fs.reset(f0).shape == (9, 2, 2)
    obs = fs.push(f1)
    np.testing.assert_array_equal(obs[:6], 0)
    np.testing.assert_array_equal(obs[6:], 1)


def test_a_smaller_shadow_map_is_opt_in_and_changes_few_pixels():
    default, small = make_env("cartpole_swingup", seed=2), make_env("cartpole_swingup", seed=2, shadow_size=256)
    frames = [(default.reset()[0], small.reset()[0])]
    for _ in range(4):
        action = np.array([0.5], np.float32)
        frames.append((default.step(action)[0], small.step(action)[0]))
    diff = np.abs(np.stack([a for a, _ in frames]).astype(int) - np.stack([b for _, b in frames]))
    assert diff.max() > 0  # the option reaches the renderer
    assert diff.mean() < 1.0  # shadow edges move; the picture stays
    for env in (default, small):
        env.close()
    with pytest.raises(ValueError, match="shadow_size"):
        DMCEnv("cartpole_swingup", shadow_size=0)


def test_shadow_size_is_refused_where_it_means_nothing():
    from dr2_lite.config import ConfigError, TrainConfig

    with pytest.raises(ConfigError, match="Atari"):
        TrainConfig(agent="der", task="Pong", budget="ci", render_shadow_size=256).resolved()
    with pytest.raises(ConfigError, match="positive"):
        TrainConfig(budget="ci", render_shadow_size=-1).resolved()
