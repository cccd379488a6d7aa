"""How far SAM's ascent moves the ``plastic`` encoder, under two normalisations (issue 54's diagnosis).

    python scripts/measure_sam_radius.py RUN_DIR [--steps 1000] [--batches 20]

PLASTIC's SAM (``atari/src/agents/optimizer/sam.py`` as ``atari/src/agents/base.py`` drives it with
``sam_head=False``) divides rho by the norm of the *whole* model's clipped gradient, head included, so
the encoder moves by ``rho * ||g_enc|| / ||g_all||``; dividing by the encoder's gradient alone moves it by
``rho``. This loads a run's checkpointed agent, plays ``--steps`` agent steps of its task with it
(eps 0.1) into a fresh replay buffer, and on ``--batches`` batches of the agent's own TD loss prints the
median ``||g_enc|| / ||g_all||`` (the gradient clipped to ``grad_clip`` first, as PLASTIC's is), the
encoder's weight norm, and what each normalisation gives at the run's own ``sam_rho``. Nothing is trained.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dr2_lite.analysis import fill_replay  # noqa: E402
from dr2_lite.envs import make_env  # noqa: E402
from dr2_lite.loop import make_replay  # noqa: E402
from dr2_lite.run_reader import load_run_agent  # noqa: E402


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--batches", type=int, default=20)
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    agent = load_run_agent(args.run_dir).train()
    cfg = agent.train_config
    env = make_env(cfg.task, seed=cfg.seed + 1000)
    replay = make_replay(env, agent, args.steps + 10, total_agent_steps=args.steps, seed=0)
    fill_replay(agent, env, replay, args.steps, np.random.default_rng(0), eps=0.1)
    shares = []

    def measure(loss, objective, logs):  # in place of the agent's theta step: gradients only, no step
        agent.theta_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(agent.theta_parameter_list(), agent.cfg.grad_clip)
        enc = {id(p) for p in agent.encoder.parameters()}
        norm = lambda ps: float(torch.sqrt(sum(p.grad.square().sum() for p in ps if p.grad is not None)))  # noqa: E731
        shares.append(norm([p for p in agent.theta_parameter_list() if id(p) in enc])
                      / norm(agent.theta_parameter_list()))

    agent.theta_step = measure
    agent.after_update = lambda *a, **k: None  # no target update, no head reset
    for _ in range(args.batches):
        agent.update_once(replay, agent.cfg.batch_size, None)
    weights = float(torch.sqrt(sum(p.detach().square().sum() for p in agent.encoder.parameters())))
    rho = json.loads((args.run_dir / "config.json").read_text())["agent_config"]["sam_rho"]  # the run's own
    share = float(np.median(shares))
    print(f"{args.run_dir}: median ||g_enc|| / ||g_all|| {share:.3f} (range {min(shares):.3f}-{max(shares):.3f}) over "
          f"{len(shares)} batches; encoder weight norm {weights:.2f}; the encoder's ascent at rho {rho:g}: "
          f"{rho:g} normalised by the encoder's gradient, {rho * share:.3g} by the whole model's (PLASTIC's)")


if __name__ == "__main__":
    main()
