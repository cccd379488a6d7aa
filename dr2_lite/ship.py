"""Shipping trained agents: a finished run folder -> ``data/agents/<agent>-<variant>/<task>/seed<N>/``,
checked against the run's own final evaluation. ``scripts/ship_agents.py RUN_DIR...`` calls :func:`ship_run`.

What a shipped agent is worth rests on one check: the fp32 checkpoint, evaluated again here on the
episodes of the run's last evaluation (the same eval env and seeds as ``loop.py``'s ``run_eval``), must
give the mean that ``eval.csv`` recorded (relative tolerance :data:`FP32_RTOL`), or nothing is shipped.
The exported fp16 policy is then evaluated on the same episodes, and both sets of per-episode returns go
into the provenance file, so anyone can replay the first episodes and compare (``tests/test_pretrained.py``).
``data/agents/README.md`` is rewritten from every provenance file after each export: its numbers are
read, never typed.
"""
from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path

import numpy as np
import torch

from .config import TrainConfig
from .envs import make_env
from .evaluate import evaluate
from .catalogue import AGENTS_DIR, run_path, ship_command, shipped_dir, train_command, write_readme
from .pretrained import export_policy, load_policy, read_provenance
from .results import read_csv, run_finished
from .runfolder import cpu_name
from .device import run_bf16
from .loop import make_eval_env
from .resolve import agent_config, build_agent

FP32_RTOL = 1e-6
"""How far the re-evaluated fp32 mean may be from ``eval.csv``'s last row (relative): float printing only."""
COPIED = ("eval.csv", "train.csv", "config.json", "status.json", "mask.csv")  # mask.csv where the run wrote one


class ShipError(RuntimeError):
    """A run that cannot be shipped (unfinished, no checkpoint, or its evaluation does not reproduce)."""


def final_eval_seed(cfg: TrainConfig, env_step: int) -> int:
    """The seed ``loop.py``'s ``run_eval`` gives the evaluation at ``env_step``."""
    return cfg.seed * 100_000 + env_step


def final_evaluation(agent, cfg: TrainConfig, env_step: int, episodes: int | None = None) -> np.ndarray:
    """Returns of the first ``episodes`` (default: all ``cfg.eval_episodes``) episodes of the evaluation
    that run ``cfg`` made at ``env_step``: the run's eval env (``loop.make_eval_env``) and seeds, so the
    trained agent gives back the returns ``eval.csv`` recorded, episode ``i`` being episode ``i`` there."""
    cfg = cfg.resolved()
    acfg = agent_config(cfg.agent, cfg.task, cfg.agent_args, cfg.batch_size)
    env = make_eval_env(cfg, acfg.render_size)
    try:
        return evaluate(agent, env, cfg.eval_episodes if episodes is None else episodes,
                        seed=final_eval_seed(cfg, env_step))
    finally:
        env.close()


def checkpoint_agent(run_dir: Path, cfg: TrainConfig):
    """The run's last checkpoint as a full fp32 agent, in eval mode."""
    acfg = agent_config(cfg.agent, cfg.task, cfg.agent_args, cfg.batch_size)
    env = make_env(cfg.task, seed=cfg.seed, image_size=acfg.render_size)
    try:
        agent = build_agent(cfg, env, run_bf16(run_dir), agent_cfg=acfg)
    finally:
        env.close()
    agent.load_state_dict(torch.load(run_dir / "checkpoint" / "agent.pt", map_location="cpu",
                                     weights_only=True)["agent"])
    return agent.eval()


def _check_run(run_dir: Path) -> tuple[TrainConfig, dict]:
    """The run's config and its final ``eval.csv`` row, or :class:`ShipError` saying why it cannot ship."""
    if not run_finished(run_dir):
        raise ShipError(f"{run_dir}: not a finished run (no status.json saying finished); let it finish first")
    try:
        cfg = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text())["config"]).resolved()
        state = json.loads((run_dir / "checkpoint" / "state.json").read_text())
    except (OSError, ValueError, KeyError) as err:
        raise ShipError(f"{run_dir}: no readable config.json and checkpoint/state.json ({err})") from None
    evals = read_csv(run_dir / "eval.csv")
    if evals.empty:
        raise ShipError(f"{run_dir}/eval.csv has no row")
    last = evals.iloc[-1]
    repeat = make_env(cfg.task, seed=0)
    try:
        at = state["agent_step"] * repeat.action_repeat
    finally:
        repeat.close()
    if int(last["env_step"]) != at or int(last["eval_episodes"]) != cfg.eval_episodes:
        raise ShipError(f"{run_dir}: the checkpoint is at env step {at} but eval.csv's last row is at "
                        f"{int(last['env_step'])} ({int(last['eval_episodes'])} episodes)")
    return cfg, last


def ship_run(run_dir: str | Path, root: str | Path | None = None, log=print) -> Path:
    """Export finished run ``run_dir`` into ``root/<agent>-<variant>/<task>/seed<N>/`` (fp16 policy,
    provenance, the run's CSVs and config) after checking that its fp32 checkpoint reproduces the final
    evaluation; rewrite ``root/README.md``. Returns the folder. Nothing is written when a check fails."""
    run_dir, root = Path(run_dir), Path(AGENTS_DIR if root is None else root)
    t0 = time.time()
    cfg, last = _check_run(run_dir)
    if cfg.threads:  # the thread count the run evaluated with: float sums can depend on it
        torch.set_num_threads(cfg.threads)
    env_step, recorded = int(last["env_step"]), float(last["episode_return"])
    log(f"{run_dir}: re-evaluating the fp32 checkpoint on the final evaluation's {cfg.eval_episodes} episodes "
        f"(env step {env_step}, seed {final_eval_seed(cfg, env_step)})")
    fp32 = final_evaluation(checkpoint_agent(run_dir, cfg), cfg, env_step)
    if not math.isclose(float(fp32.mean()), recorded, rel_tol=FP32_RTOL, abs_tol=1e-9):
        raise ShipError(f"{run_dir}: the checkpoint's final evaluation gives {fp32.mean():.6f}, eval.csv recorded "
                        f"{recorded:.6f} (per episode: {', '.join(f'{r:.3f}' for r in fp32)}); not shipped. Was it "
                        f"evaluated with other code, threads or CPU than it was trained with?")
    dest = shipped_dir(cfg.variant, cfg.task, cfg.seed, cfg.agent, root)
    staging = dest.with_name(dest.name + ".shipping")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        for name in COPIED:
            if (run_dir / name).is_file():
                shutil.copy2(run_dir / name, staging / name)
        run = run_path(cfg.agent, cfg.variant, cfg.task, cfg.seed, cfg.budget)
        path = export_policy(run_dir, staging / "policy.pt", command=train_command(cfg, run))
        log(f"{run_dir}: evaluating the exported fp16 policy on the same episodes")
        fp16 = final_evaluation(load_policy(path), cfg, env_step)
        provenance = read_provenance(f"{path}.json")
        provenance.update({
            "ship_command": ship_command(run), "shipped_from": str(run_dir.resolve()),
            "threads": torch.get_num_threads(),
            "final_evaluation": {"env_step": env_step, "seed": final_eval_seed(cfg, env_step), "cpu": cpu_name(),
                                 "episodes": cfg.eval_episodes, "eval_csv_mean": recorded,
                                 "fp32_returns": fp32.tolist(), "fp16_returns": fp16.tolist(),
                                 "fp32_mean": float(fp32.mean()), "fp16_mean": float(fp16.mean())}})
        Path(f"{path}.json").write_text(json.dumps(provenance, indent=2) + "\n")
        if dest.exists():
            shutil.rmtree(dest)
        staging.rename(dest)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    write_readme(root)
    log(f"{run_dir}: shipped to {dest} in {time.time() - t0:.0f} s (fp32 {fp32.mean():.1f} = eval.csv; "
        f"fp16 {fp16.mean():.1f}, largest episode difference {np.abs(fp16 - fp32).max():.2f})")
    return dest
