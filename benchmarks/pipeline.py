"""Pipeline speed and memory on this machine: env steps/s per task (render included), updates/s of
``sac`` and ``sac --dr2`` (each DR2 meta mode), and the memory of a 100k-env-step replay buffer.

    .venv/bin/python benchmarks/pipeline.py [--quick] [--json FILE]

Update speeds are also given as a ratio to base ``sac`` measured in the same run (machines are noisy).
"""
from __future__ import annotations

import argparse
import json
import platform
import resource
import time

import numpy as np
import torch

from dr2_lite.agents.sac import SACAgent, SACConfig
from dr2_lite.envs import TASKS, make_env
from dr2_lite.plugin import DR2Config
from dr2_lite.replay import ReplayBuffer


def env_speed(task: str, agent_steps: int) -> float:
    env = make_env(task, seed=0)
    env.reset()
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(agent_steps):
        if env.step(env.random_action(rng)).last:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return agent_steps * env.action_repeat / elapsed


def filled_replay(transitions: int, frame_shape=(3, 84, 84), episode=125) -> ReplayBuffer:
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(transitions + transitions // episode + 2, frame_shape, (1,), 3)
    frame = rng.integers(0, 255, frame_shape, dtype=np.uint8)
    buf.start_episode(frame)
    for t in range(transitions):
        end = (t + 1) % episode == 0
        buf.add(np.zeros(1, np.float32), 0.0, frame, episode_end=end)
        if end and t + 1 < transitions:
            buf.start_episode(frame)
    return buf


def update_speed(dr2: DR2Config | None, batch: int, replay: ReplayBuffer, n: int) -> float:
    torch.manual_seed(0)
    agent = SACAgent((9, 84, 84), (1,), SACConfig(batch_size=batch), dr2)
    for _ in range(2):
        agent.update(replay)
    start = time.perf_counter()
    for _ in range(n):
        agent.update(replay)
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json")
    parser.add_argument("--batch", type=int, default=128)
    args = parser.parse_args()
    n_env, n_upd = (50, 3) if args.quick else (300, 15)
    report = {"machine": platform.processor() or platform.machine(), "torch_threads": torch.get_num_threads(),
              "batch": args.batch, "env_steps_per_s": {}, "updates_per_s": {}, "update_ratio": {}}

    tasks = ["cartpole_swingup"] if args.quick else [t for t in TASKS if t != "walker_stand"]
    for task in tasks:
        report["env_steps_per_s"][task] = round(env_speed(task, n_env), 1)
        print(f"env {task:<20} {report['env_steps_per_s'][task]:8.1f} env steps/s (render included)")

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    replay = filled_replay(2000 if args.quick else 50_000)  # 50k agent steps = 100k env steps at action repeat 2
    report["replay_transitions"] = 2000 if args.quick else 50_000
    report["replay_frames_MB"] = round(replay.frames.nbytes / 2**20, 1)
    report["replay_peak_rss_increase_MB"] = round((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024, 1)
    print(f"replay of {report['replay_transitions']} transitions: frames {report['replay_frames_MB']} MB, "
          f"peak RSS +{report['replay_peak_rss_increase_MB']} MB")

    variants = {"sac": None, "sac+dr2 second_order": DR2Config(),
                "sac+dr2 second_order meta_every=4": DR2Config(meta_every=4),
                "sac+dr2 first_order": DR2Config(meta_mode="first_order"),
                "sac+dr2 finite_difference": DR2Config(meta_mode="finite_difference"),
                "sac+dr2 no mask (RR only)": DR2Config(use_mask=False)}
    if args.quick:
        variants = {k: variants[k] for k in ("sac", "sac+dr2 second_order")}
    for name, cfg in variants.items():
        ups = update_speed(cfg, args.batch, replay, n_upd)
        report["updates_per_s"][name] = round(ups, 3)
        report["update_ratio"][name] = round(ups / report["updates_per_s"]["sac"], 3)
        print(f"update {name:<36} {ups:6.2f} upd/s  ({report['update_ratio'][name]:.2f} x sac)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)


if __name__ == "__main__":
    main()
