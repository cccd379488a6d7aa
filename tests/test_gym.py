"""Our environments are Gymnasium environments: registered ids, Gymnasium's own checker, its wrappers."""
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dr2_lite  # noqa: F401  (importing registers the ids)
from dr2_lite.atari import AtariEnv
from dr2_lite.envs import DMCEnv, UnknownTaskError, env_id, make_env, register_envs
from dr2_lite.lab import StateEnv, UnknownLabTaskError

IDS = ["dr2_lite/cartpole_swingup-v0", "dr2_lite/Pong-v0", "dr2_lite/cartpole_swingup-states-v0"]


@pytest.mark.parametrize("name", IDS)
def test_gymnasium_check_env_passes_on_one_task_of_each_family(name):
    env = gym.make(name, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any of the checker's warnings fails the test, as its errors do
        # but one: a state vector (velocities) is unbounded, as in Gymnasium's own MuJoCo tasks
        warnings.filterwarnings("ignore", message=".*Box observation space (min|max)imum value is .?infinity")
        check_env(env.unwrapped)
    env.close()


def test_ids_map_task_names_and_registration_is_idempotent():
    ids = register_envs()
    assert register_envs() == ids and len(ids) == len(set(ids)) and set(IDS) <= set(ids)
    assert env_id("RoadRunner") == "dr2_lite/RoadRunner-v0"
    assert env_id("cartpole_swingup-states+noise8+spurious5") == "dr2_lite/cartpole_swingup-states-v0"
    with pytest.raises(UnknownTaskError, match="valid DMC tasks"):
        env_id("cartpole_balance")


def test_made_envs_are_the_classes_the_training_loop_uses():
    pixel = gym.make("dr2_lite/cartpole_swingup-v0", seed=4)
    assert type(pixel.unwrapped) is DMCEnv and type(make_env("cartpole_swingup")) is DMCEnv
    ours = make_env("cartpole_swingup", seed=4)
    np.testing.assert_array_equal(pixel.reset()[0], ours.reset()[0])
    lab = gym.make("dr2_lite/cartpole_swingup-states-v0", noise=8, spurious=5, mode="eval").unwrapped
    assert type(lab) is StateEnv and lab.name == "cartpole_swingup-states+noise8+spurious5" and lab.mode == "eval"
    assert lab.observation_space.shape == (len(lab.layout),) == (5 + 8 + 5,)
    atari = gym.make("dr2_lite/Pong-v0", mode="eval").unwrapped
    assert type(atari) is AtariEnv and atari.mode == "eval" and atari.action_space == gym.spaces.Discrete(6)
    with pytest.raises(UnknownLabTaskError, match="noise=-1 must be a whole number >= 0"):
        gym.make("dr2_lite/cartpole_swingup-states-v0", noise=-1)
    with pytest.raises(ValueError, match="render_mode must be one of"):
        gym.make("dr2_lite/cartpole_swingup-v0", render_mode="ansi")
    for env in (pixel, ours, lab, atari):
        env.close()


def test_gymnasium_wrappers_stack_on_our_envs():
    env = gym.wrappers.RecordEpisodeStatistics(
        gym.wrappers.FrameStackObservation(gym.make("dr2_lite/cartpole_swingup-v0", seed=0), stack_size=3))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 3, 84, 84) and obs.dtype == np.uint8 and obs in env.observation_space
    steps, info = 0, {}
    while True:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        assert not terminated
        if truncated:
            break
    assert steps == 1000 // 8 and info["episode"]["l"] == steps  # the wrapper saw our episode end
    np.testing.assert_array_equal(obs[-1], env.unwrapped._render())  # the newest frame is last
    image = env.render()
    assert image.shape == (256, 256, 3) and image.dtype == np.uint8
    env.close()
