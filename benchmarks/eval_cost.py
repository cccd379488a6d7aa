"""What a DMC evaluation episode spends its time on: physics, rendering, the policy (issue 27, item 2).

    .venv/bin/python benchmarks/eval_cost.py [--task cartpole_swingup] [--episodes 2] [--shadow-size N]
        [--threads 1] [--json FILE]

Times ``--episodes`` evaluation episodes of an untrained ``sac`` (the trained network has the same shape and
cost) through :func:`dr2_lite.evaluate.evaluate_episodes`, then the same episodes again with each agent
step's policy forward, physics (``action_repeat`` MuJoCo steps) and rendering of the observation timed
apart. Per agent step and as shares of an evaluation: whatever is not the policy (physics and rendering)
can only shrink by rendering other frames (a smaller shadow map, ``--shadow-size``) or by evaluating fewer
steps.
"""
from __future__ import annotations

import os
import sys
import time

import torch


def eval_cost(task: str = "cartpole_swingup", episodes: int = 2, shadow_size: int | None = None,
              threads: int = 1, log=print) -> dict:
    from dr2_lite.bench_inputs import build_agent
    from dr2_lite.dmc import repeat_action
    from dr2_lite.envs import FrameStack, make_env
    from dr2_lite.evaluate import evaluate_episodes
    from dr2_lite.runfolder import cpu_name

    torch.set_num_threads(threads)
    extra = {} if shadow_size is None else {"shadow_size": shadow_size}
    env = make_env(task, seed=0, mode="eval", **extra)
    agent = build_agent("sac", "base", 128)
    evaluate_episodes(agent, env, 1, seed=99)  # warm-up: GL context, first-call allocations
    start = time.perf_counter()
    steps = int(sum(evaluate_episodes(agent, env, episodes, seed=1).lengths))
    full = time.perf_counter() - start

    # The same episodes again, each agent step's three parts timed apart, interleaved so load hits all alike.
    spent = {"physics": 0.0, "render": 0.0, "policy": 0.0}
    for i in range(episodes):
        stack = FrameStack(env.frame_stack)
        obs, last = stack.reset(env.reset(seed=1000 + i)[0]), False
        while not last:
            t0 = time.perf_counter()
            action = agent.act(obs, deterministic=True)
            t1 = time.perf_counter()
            _, _, last = repeat_action(env, action)
            t2 = time.perf_counter()
            obs = stack.push(env._render())
            t3 = time.perf_counter()
            for part, dt in (("policy", t1 - t0), ("physics", t2 - t1), ("render", t3 - t2)):
                spent[part] += dt
    env.close()
    timed = sum(spent.values())
    ms = lambda s: round(1000 * s / steps, 2)  # noqa: E731 (per agent step)
    report = {"machine": cpu_name(), "torch_threads": threads, "task": task, "shadow_size": shadow_size or 2048,
              "gl_backend": os.environ.get("MUJOCO_GL"), "agent_steps": steps, "evaluation_s": round(full, 2),
              "parts_s": round(timed, 2),
              "ms_per_agent_step": {k: ms(v) for k, v in spent.items()},
              "share": {k: round(v / timed, 3) for k, v in spent.items()}}
    log(f"{task}, shadow map {report['shadow_size']}, {report['gl_backend']}, {steps} agent steps of evaluation in "
        f"{full:.1f} s, "
        f"{timed:.1f} s again part by part ({cpu_name()}, {threads} thread(s)):")
    for part, value in report["ms_per_agent_step"].items():
        log(f"  {part:<8} {value:7.2f} ms per agent step  {100 * report['share'][part]:5.1f} %")
    return report


def main(argv=None) -> int:
    from dr2_lite.bench import script_main

    def options(parser):
        parser.add_argument("--task", default="cartpole_swingup")
        parser.add_argument("--episodes", type=int, default=2, help="timed evaluation episodes (default: 2)")
        parser.add_argument("--shadow-size", type=int, help="MuJoCo shadow map (default: dm_control's 2048)")

    return script_main(__doc__, lambda a: eval_cost(a.task, a.episodes, a.shadow_size, a.threads), options, argv)


if __name__ == "__main__":
    sys.exit(main())
