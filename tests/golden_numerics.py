"""What every agent computes, with and without each DR2 variant, fingerprinted so that a refactor which
changes a number cannot pass: ``python -m tests.golden_numerics`` records this CPU kind's numbers in
``tests/data/golden_numerics/<cpu slug>.json`` (``--add``: only the cases it lacks, e.g. a new agent's),
``tests/test_golden_numerics.py`` checks the code against them.
A record is made once per CPU kind, from a commit whose numbers are the reference (say which in the commit):
torch's kernels round differently on each kind, and some cases amplify that (see the test).

One case is an agent, a DR2 variant (with the absolute beta; ``dr2+relative``: with the relative one) and an
observation kind (pixels; the confounder lab's state vectors for ``sac``), built small (narrow MLPs, 8 conv filters,
batch 8) from torch seed 0, then: three updates on a replay buffer filled from a seeded generator (``env_step``
1000-1002, so the actor, the target updates and the meta step all run), every logged float of every update, the sum
and the sum of squares of every parameter and buffer afterwards, and a greedy and a sampled action. The updates are
the agents' own (``agent.update``), so the fingerprint covers the whole update: sampling, augmentation, TD targets,
auxiliary losses, ``beta * L_RR``, the optimiser steps, the meta step and the target updates. The environment is
left out: its pixels depend on the GL backend, not on our code.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from dr2_lite.agents import AGENTS, make_agent
from dr2_lite.resolve import agent_config
from dr2_lite.dr2_config import VARIANTS
from dr2_lite.runfolder import cpu_name, cpu_slug
from dr2_lite.loop import make_replay

RECORDS = Path(__file__).parent / "data" / "golden_numerics"
"""One record per CPU kind, ``<cpu slug>.json`` (:func:`dr2_lite.runfolder.cpu_slug`)."""
SMALL = {"continuous": dict(batch_size=8, hidden_dim=32, num_filters=8, state_hidden_dim=32),
         "discrete": dict(batch_size=8, hidden=32)}
LAB_TASK = "cartpole_swingup-states+noise3+spurious4"
RELATIVE = "+relative"
"""A variant name ending so is that variant with the relative beta (``beta_mode="relative"``, ``rr_share``
0.03); every other case pins the absolute beta its record was made with, the default until issue 55."""
BETA = {"absolute": {"beta_mode": "absolute"}, "relative": {"beta_mode": "relative", "rr_share": 0.03}}
CASES = [(name, variant, "pixels") for name in AGENTS for variant in VARIANTS] + \
        [("sac", variant, obs) for obs in ("state_mlp", "state_dimwise") for variant in ("base", "dr2")] + \
        [(name, "dr2" + RELATIVE, "pixels") for name in AGENTS] + [("sac", "dr2" + RELATIVE, "state_mlp")]
UPDATES = 3
EPISODES, EPISODE_LENGTH = 3, 20


def case_id(case) -> str:
    return "/".join(case)


def fake_env(kind: str, obs: str, render_size: int):
    """What ``make_agent`` and ``make_replay`` read from an env: DMC pixels (3 x size^2, 3 frames),
    Atari frames (1 x 84^2, 4 frames, 6 actions) or a state vector (12 dims, 1 frame)."""
    if kind == "discrete":
        return SimpleNamespace(kind="discrete", name="golden", frame_shape=(1, 84, 84), frame_stack=4,
                               action_shape=(), num_actions=6, frame_dtype=np.uint8)
    if obs != "pixels":
        return SimpleNamespace(kind="continuous", name="golden", frame_shape=(12,), frame_stack=1,
                               action_shape=(1,), frame_dtype=np.float32)
    return SimpleNamespace(kind="continuous", name="golden", frame_shape=(3, render_size, render_size),
                           frame_stack=3, action_shape=(1,), frame_dtype=np.uint8)


def fill(replay, env, rng: np.random.Generator) -> None:
    """``EPISODES`` episodes of ``EPISODE_LENGTH`` random transitions."""
    def frame():
        if env.frame_dtype == np.uint8:
            return rng.integers(0, 255, env.frame_shape, dtype=np.uint8)
        return rng.standard_normal(env.frame_shape).astype(np.float32)

    def action():
        if env.kind == "discrete":
            return int(rng.integers(env.num_actions))
        return rng.uniform(-1, 1, env.action_shape).astype(np.float32)

    for _ in range(EPISODES):
        replay.start_episode(frame())
        for t in range(EPISODE_LENGTH):
            replay.add(action(), float(rng.standard_normal()), frame(), episode_end=t == EPISODE_LENGTH - 1)


def fingerprint(name: str, variant: str, obs: str) -> dict:
    """The case's numbers (see the module docstring), computed on one torch thread."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        spec = AGENTS[name]
        task = LAB_TASK if obs != "pixels" else "cartpole_swingup" if spec.kind == "continuous" else "pong"
        overrides = dict(SMALL[spec.kind])
        if obs != "pixels":
            overrides["state_encoder"] = obs.removeprefix("state_")
        cfg = agent_config(name, task, overrides)
        env = fake_env(spec.kind, obs, getattr(cfg, "render_size", 84))
        torch.manual_seed(0)
        relative = variant.endswith(RELATIVE)
        variant = variant.removesuffix(RELATIVE)
        dr2_args = None if variant == "base" else BETA["relative" if relative else "absolute"]
        agent = make_agent(name, env, variant, cfg, dr2_args)
        replay = make_replay(env, agent, 200, total_agent_steps=100, seed=0)
        fill(replay, env, np.random.default_rng(0))
        logs = [{k: float(v) for k, v in agent.update(replay, env_step=1000 + i).items()} for i in range(UPDATES)]
        state = {k: [float(v.double().sum()), float(v.double().square().sum())]
                 for k, v in agent.state_dict().items() if torch.is_tensor(v) and v.is_floating_point()}
        probe = np.random.default_rng(1)
        x = (probe.integers(0, 255, (env.frame_shape[0] * env.frame_stack, *env.frame_shape[1:]), dtype=np.uint8)
             if env.frame_dtype == np.uint8 else probe.standard_normal(env.frame_shape).astype(np.float32))
        actions = [np.asarray(agent.act(x, deterministic=d), dtype=np.float64).ravel().tolist() for d in (True, False)]
        return {"logs": logs, "state": state, "actions": actions}
    finally:
        torch.set_num_threads(threads)


def record(path: Path | None = None, add: bool = False) -> dict:
    """Record every case in ``path`` (this CPU kind's record by default); with ``add``, only the cases
    ``path`` lacks (an agent added since), keeping the recorded ones as they are."""
    path = RECORDS / f"{cpu_slug()}.json" if path is None else path
    if add:
        data = json.loads(path.read_text())
        if data["cpu"] != cpu_name():
            raise SystemExit(f"{path} was recorded on {data['cpu']}, this is {cpu_name()}")
        data["cases"].update({case_id(c): fingerprint(*c) for c in CASES if case_id(c) not in data["cases"]})
    else:
        data = {"cpu": cpu_name(), "torch": torch.__version__,
                "cases": {case_id(c): fingerprint(*c) for c in CASES}}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    return data


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--add"]
    out = Path(args[0]) if args else RECORDS / f"{cpu_slug()}.json"
    before = len(json.loads(out.read_text())["cases"]) if "--add" in sys.argv[1:] else 0
    data = record(out, add="--add" in sys.argv[1:])
    print(f"recorded {len(data['cases']) - before} cases in {out}")
