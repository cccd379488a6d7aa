"""One-off check that a Stable-Baselines3 agent runs on our pixel tasks (SB3 is not a dependency).

    pip install --no-deps stable-baselines3      # into the .venv: its other requirements are already there
    python scripts/check_sb3.py

SB3's own ``check_env`` on ``dr2_lite/cartpole_swingup-v0``, then PPO with its ``CnnPolicy`` (SB3 sees the
``(3, 84, 84)`` uint8 frames as a channel-first image) for 256 steps, and one greedy action.
"""
import time

import gymnasium as gym
from stable_baselines3 import PPO, __version__
from stable_baselines3.common.env_checker import check_env

import dr2_lite  # noqa: F401  (registers the dr2_lite/ ids)

env = gym.make("dr2_lite/cartpole_swingup-v0", seed=0)
check_env(env.unwrapped)
model = PPO("CnnPolicy", env, n_steps=128, batch_size=32, n_epochs=1, seed=0, verbose=0)
start = time.time()
model.learn(total_timesteps=256)
obs, _ = env.reset(seed=1)
action, _ = model.predict(obs, deterministic=True)
print(f"stable-baselines3 {__version__}: check_env passed; PPO CnnPolicy learned for 256 agent steps in "
      f"{time.time() - start:.1f} s; greedy action {action} in {env.action_space}")
env.close()
