"""Where one agent update spends its time, part by part of the agent (what is left to speed up, issue 27).

    .venv/bin/python benchmarks/update_profile.py --agent playvirtual_atari_cpu [--dr2] [--actions 14]
        [--batch B] [--updates 4] [--threads 1] [--json FILE]

Runs ``--updates`` updates under ``torch.profiler`` (after two untimed ones) on the bench's random-pixel
replay and splits the CPU time of every operator, forward and backward, among the agent's top-level
modules (encoder, head, transition models, ...). A backward operator is charged to the module whose
forward pass created its autograd node (matched by the node's sequence number); optimiser steps are
``optimiser``; everything else outside the modules (losses, augmentation, sampling, the DR2 mask's
arithmetic) is ``other``. On a loaded machine the seconds move, the shares much less: read the shares.
"""
from __future__ import annotations

import sys
from collections import defaultdict

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile, record_function

SCOPE = "scope::"
BACKWARD = "autograd::engine::evaluate_function"


def _scope_hooks(agent) -> list:
    """Mark every submodule's forward as a profiler range ``scope::NAME``, NAME its top-level module's name
    (an agent that calls ``encoder.conv_maps`` directly is still charged to ``encoder``)."""
    stack, handles = [], []
    for path, module in agent.named_modules():
        if not path:
            continue
        def enter(_module, _args, name=path.split(".")[0]):
            stack.append(record_function(SCOPE + name))
            stack[-1].__enter__()

        def leave(_module, _args, _out):
            stack.pop().__exit__(None, None, None)

        handles += [module.register_forward_pre_hook(enter), module.register_forward_hook(leave)]
    return handles


def _ancestor(event, test):
    while event is not None and not test(event.name):
        event = event.cpu_parent
    return event


def split_by_module(events) -> dict:
    """``{part: {"forward": us, "backward": us}}`` of the events' self CPU time (microseconds)."""
    def scope_name(event):
        hit = _ancestor(event, lambda n: n.startswith(SCOPE))
        return hit.name[len(SCOPE):] if hit is not None else None

    created = {}  # autograd node sequence number -> module whose forward made it
    for event in events:
        if event.sequence_nr >= 0 and _ancestor(event, lambda n: n.startswith(BACKWARD)) is None:
            part = scope_name(event)
            if part is not None:
                created.setdefault(event.sequence_nr, part)
    parts = defaultdict(lambda: {"forward": 0.0, "backward": 0.0})
    for event in events:
        if event.name.startswith(SCOPE):
            continue
        node = _ancestor(event, lambda n: n.startswith(BACKWARD))
        if _ancestor(event, lambda n: n.startswith("Optimizer.")) is not None:
            part, way = "optimiser", "forward"
        elif node is not None:
            part, way = created.get(node.sequence_nr, "other"), "backward"
        else:
            part, way = scope_name(event) or "other", "forward"
        parts[part][way] += event.self_cpu_time_total
    return dict(parts)


def update_profile(agent_name: str, dr2: bool, actions: int, batch: int | None, updates: int,
                   threads: int, log=print) -> dict:
    from dr2_lite.agents import AGENTS
    from dr2_lite.bench_inputs import bench_replays, build_agent, filled_replay
    from dr2_lite.runfolder import cpu_name

    torch.set_num_threads(threads)
    spec = AGENTS[agent_name]
    batch = batch or spec.config().batch_size
    agent = build_agent(agent_name, "dr2" if dr2 else "base", batch, num_actions=actions)
    if spec.kind == "discrete":  # a buffer of its own, with the random actions of a real game's action set
        replay = filled_replay(600, (1, 84, 84), action_shape=(), action_dtype=np.int64)
        replay.actions[:] = np.random.default_rng(0).integers(actions, size=replay.actions.shape)
    else:
        replay = bench_replays()[agent.cfg.render_size]
    step = iter(range(10 ** 9))
    update = lambda: agent.update(replay, batch, env_step=60_000 + next(step))  # noqa: E731 (after the warm-ups)
    for _ in range(2):
        update()
    handles = _scope_hooks(agent)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(updates):
            update()
    for handle in handles:
        handle.remove()
    parts = split_by_module(prof.events())
    total = sum(p["forward"] + p["backward"] for p in parts.values())
    rows = {name: {"forward_s_per_update": round(p["forward"] / 1e6 / updates, 4),
                   "backward_s_per_update": round(p["backward"] / 1e6 / updates, 4),
                   "share": round((p["forward"] + p["backward"]) / total, 3)}
            for name, p in sorted(parts.items(), key=lambda kv: -sum(kv[1].values()))}
    label = f"{agent_name}{' --dr2' if dr2 else ''}"
    shape = f"{actions} actions, " if spec.kind == "discrete" else ""
    log(f"{label}: batch {batch}, {shape}{updates} updates, {total / 1e6 / updates:.2f} s of operator "
        f"time per update ({cpu_name()}, {threads} thread(s))")
    log(f"  {'part':<18} {'forward s':>10} {'backward s':>11} {'share':>6}")
    for name, row in rows.items():
        log(f"  {name:<18} {row['forward_s_per_update']:>10.3f} {row['backward_s_per_update']:>11.3f} "
            f"{100 * row['share']:>5.1f}%")
    return {"machine": cpu_name(), "torch_threads": threads, "agent": label, "batch": batch,
            "num_actions": actions if spec.kind == "discrete" else None, "updates": updates,
            "operator_s_per_update": round(total / 1e6 / updates, 3),
            "parts": rows}


def main(argv=None) -> int:
    from dr2_lite.bench import script_main

    def options(parser):
        parser.add_argument("--agent", default="playvirtual_atari_cpu", help="any agent of `python -m dr2_lite train`")
        parser.add_argument("--dr2", action="store_true", help="profile the agent with DR2 (default settings)")
        parser.add_argument("--actions", type=int, default=14, help="Atari action-set size (default: 14, KungFuMaster)")
        parser.add_argument("--batch", type=int, help="default: the agent's own")
        parser.add_argument("--updates", type=int, default=4, help="profiled updates (default: 4)")

    return script_main(__doc__, lambda a: update_profile(a.agent, a.dr2, a.actions, a.batch, a.updates, a.threads),
                       options, argv)


if __name__ == "__main__":
    sys.exit(main())
