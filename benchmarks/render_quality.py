"""What a smaller MuJoCo shadow map costs and buys: render time, pixels, and a trained policy's returns.

    .venv/bin/python benchmarks/render_quality.py [--tasks cartpole_swingup,finger_spin,walker_walk]
        [--shadow-size 256] [--steps 100] [--policy RUN_DIR] [--episodes 10] [--json FILE]

Per task, two environments with the same seed take the same random actions, one rendering at
dm_control's default shadow map (2048 texels) and one at ``--shadow-size``. Printed: milliseconds per
agent step of each (render included; the two are timed alternately in the same run, so read the ratio),
and how their frames differ: mean and max absolute difference in intensity levels (of 255) and the share
of pixel values that differ by more than 8 levels.

With ``--policy RUN_DIR`` (a finished run with its checkpoint), that run's trained policy is evaluated at
both settings on the same episode seeds and the returns and evaluation seconds are printed: the effect on
what the agent does is then measured, not assumed. Used for docs/implementation-details.md and
docs/performance.md.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def compare_rendering(task: str, shadow_size: int, steps: int, seed: int = 0) -> dict:
    from dr2_lite.envs import make_env

    envs = {"default": make_env(task, seed=seed), "small": make_env(task, seed=seed, shadow_size=shadow_size)}
    seconds = dict.fromkeys(envs, 0.0)
    rng = np.random.default_rng(seed)
    diffs = []
    try:
        frames = {name: env.reset()[0] for name, env in envs.items()}
        for i in range(steps):
            diffs.append(np.abs(frames["default"].astype(np.int16) - frames["small"]))
            action = envs["default"].random_action(rng)
            order = ("default", "small") if i % 2 == 0 else ("small", "default")  # alternate: drift cancels
            for name in order:
                start = time.perf_counter()
                frames[name], _, terminated, truncated, _ = envs[name].step(action)
                seconds[name] += time.perf_counter() - start
            if terminated or truncated:
                frames = {name: env.reset()[0] for name, env in envs.items()}
    finally:
        for env in envs.values():
            env.close()
    diff = np.stack(diffs)
    ms = {name: 1e3 * s / steps for name, s in seconds.items()}
    return {"task": task, "shadow_size": shadow_size, "agent_steps": steps,
            "ms_per_agent_step_default": round(ms["default"], 2), "ms_per_agent_step_small": round(ms["small"], 2),
            "speedup": round(ms["default"] / ms["small"], 2), "mean_abs_diff": round(float(diff.mean()), 4),
            "max_abs_diff": int(diff.max()), "share_over_8": round(float((diff > 8).mean()), 5)}


def compare_returns(run_dir: Path, shadow_size: int, episodes: int) -> dict:
    from dr2_lite.config import TrainConfig
    from dr2_lite.evaluate import evaluate
    from dr2_lite.pretrained import export_policy, load_policy
    from dr2_lite.loop import make_eval_env

    cfg = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text())["config"])
    with tempfile.TemporaryDirectory() as tmp:
        agent = load_policy(export_policy(run_dir, Path(tmp) / "policy.pt"))
    out = {"run": str(run_dir), "task": cfg.task, "episodes": episodes}
    for name, size in (("default", None), ("small", shadow_size)):
        env = make_eval_env(cfg, agent.cfg.render_size, shadow_size=size)  # the run's own evaluation env
        start = time.perf_counter()
        returns = evaluate(agent, env, episodes, seed=cfg.seed)
        out[f"eval_s_{name}"] = round(time.perf_counter() - start, 1)
        out[f"returns_{name}"] = [round(float(r), 1) for r in returns]
        out[f"mean_{name}"] = round(float(returns.mean()), 1)
        env.close()
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default="cartpole_swingup,finger_spin,walker_walk")
    parser.add_argument("--shadow-size", type=int, default=256)
    parser.add_argument("--steps", type=int, default=100, help="agent steps per task for the timing and pixels")
    parser.add_argument("--policy", type=Path, help="a finished run folder whose policy to evaluate both ways")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    report = {"rendering": [], "returns": None}
    for task in args.tasks.split(","):
        row = compare_rendering(task, args.shadow_size, args.steps)
        report["rendering"].append(row)
        print(f"{task}: {row['ms_per_agent_step_default']} ms -> {row['ms_per_agent_step_small']} ms per agent "
              f"step ({row['speedup']}x); pixels: mean |diff| {row['mean_abs_diff']}, max {row['max_abs_diff']}, "
              f"{100 * row['share_over_8']:.3f} % differ by > 8 levels")
    if args.policy:
        ret = compare_returns(args.policy, args.shadow_size, args.episodes)
        report["returns"] = ret
        print(f"policy {ret['run']}: return {ret['mean_default']} (default, {ret['eval_s_default']} s) vs "
              f"{ret['mean_small']} (shadow {args.shadow_size}, {ret['eval_s_small']} s) over {args.episodes} "
              f"episodes")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
