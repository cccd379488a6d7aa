"""The real CLI at the ci budget: smoke runs, resume == uninterrupted, and bad input."""
import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

# Small but real: 2 cartpole episodes (2000 env steps = 250 agent steps), updates from agent step 100.
TRAIN = ["train", "--budget", "ci", "--task", "cartpole_swingup", "--seed", "3", "--env-steps", "2000",
         "--eval-every", "1000", "--batch-size", "16", "--no-progress"]


CRASHING_CLI = Path(__file__).with_name("crashing_cli.py")


def cli(*args, env=None, check=True, crash_at=None):
    """``python -m dr2_lite ARGS``; with ``crash_at``, the process exits (status 3) at that env step."""
    command = [sys.executable, "-m", "dr2_lite"] if crash_at is None else [sys.executable, str(CRASHING_CLI), str(crash_at)]
    result = subprocess.run([*command, *args], capture_output=True, text=True,
                            env={**os.environ, **(env or {})}, timeout=600)
    if check and result.returncode != 0:
        raise AssertionError(f"exit {result.returncode}\n{result.stdout}\n{result.stderr}")
    return result


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "sac-base"
    cli(*TRAIN, "--out", str(out))
    return out


def test_sac_smoke(base_run):
    evals = pd.read_csv(base_run / "eval.csv")
    assert list(evals["env_step"]) == [0, 1000, 2000]
    assert set(evals[["agent", "variant", "task", "budget"]].iloc[0]) == {"sac", "base", "cartpole_swingup", "ci"}
    train = pd.read_csv(base_run / "train.csv")
    assert list(train["env_step"]) == [1000, 2000] and "critic_loss" in train
    assert json.loads((base_run / "status.json").read_text())["finished"]


def test_sac_dr2_smoke(tmp_path):
    out = tmp_path / "sac-dr2"
    cli(*TRAIN, "--dr2", "--env-steps", "1000", "--init-agent-steps", "100", "--out", str(out))
    train = pd.read_csv(out / "train.csv")
    for column in ("rr_loss", "rr_invariance", "rr_redundancy", "rr_mean_abs_offdiag", "meta_grad_norm",
                   "mask_min", "mask_mean", "mask_max", "mask_below_half_max"):
        assert column in train, column
    assert (train["mask_mean"] != 0.5).all()  # the mask was updated


def test_resume_after_kill_equals_uninterrupted(base_run, tmp_path):
    out = tmp_path / "resumed"
    crashed = cli(*TRAIN, "--out", str(out), crash_at=1500, check=False)
    assert crashed.returncode == 3  # died like kill -9, after the checkpoint at the 1000-step episode end
    assert not (out / "status.json").exists()
    cli(*TRAIN, "--out", str(out))
    timing = ["eval_s"]  # wall-clock seconds: the only columns allowed to differ
    resumed_eval, whole_eval = pd.read_csv(out / "eval.csv"), pd.read_csv(base_run / "eval.csv")
    assert (resumed_eval[timing] >= 0).all().all()
    pd.testing.assert_frame_equal(resumed_eval.drop(columns=timing), whole_eval.drop(columns=timing))
    cols = ["env_step", "episode_return", "critic_loss"]
    pd.testing.assert_frame_equal(pd.read_csv(out / "train.csv")[cols], pd.read_csv(base_run / "train.csv")[cols])


def test_finished_run_is_not_redone(base_run):
    before = (base_run / "eval.csv").read_text()
    result = cli(*TRAIN, "--out", str(base_run))
    assert "already finished" in result.stdout
    assert (base_run / "eval.csv").read_text() == before


def test_a_config_written_before_a_field_existed_is_the_same_run(base_run, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(base_run, old)
    blob = json.loads((old / "config.json").read_text())
    del blob["config"]["render_shadow_size"]  # as written before the field was added
    (old / "config.json").write_text(json.dumps(blob))
    assert "already finished" in cli(*TRAIN, "--out", str(old)).stdout
    result = cli(*TRAIN, "--shadow-size", "256", "--out", str(old), check=False)
    assert result.returncode == 1 and "render_shadow_size" in result.stderr


@pytest.mark.parametrize("args, message", [
    (["--agent", "dqn"], "invalid choice: 'dqn'"),
    (["--task", "cartpole_balance"], "unknown DMC task"),
    (["--env-steps", "0"], "positive"),
    (["--env-steps", "-5"], "positive"),
    (["--dr2", "--dr2-no-rr"], "at most one"),
    (["--set", "lr"], "KEY=VALUE"),
    (["--set", "learning_rate=1"], "unknown SACConfig field"),
    (["--dr2", "--dr2-set", "meta_mode=exact"], "meta_mode"),
    (["--shadow-size", "0"], "positive"),
])
def test_bad_input_one_line_error(tmp_path, args, message):
    result = cli(*TRAIN, "--out", str(tmp_path / "x"), *args, check=False)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr, result.stderr


def test_bad_budget_env(tmp_path):
    result = cli(*TRAIN[:1], "--out", str(tmp_path / "x"), env={"DR2_BUDGET": "huge"}, check=False)
    assert result.returncode == 1 and "DR2_BUDGET" in result.stderr


def test_out_with_another_runs_config_is_refused(base_run):
    before = (base_run / "eval.csv").read_text()
    result = cli(*TRAIN, "--seed", "4", "--out", str(base_run), check=False)
    assert result.returncode == 1 and "different run" in result.stderr and "seed" in result.stderr
    assert (base_run / "eval.csv").read_text() == before


def test_corrupt_checkpoint_is_refused(base_run, tmp_path):
    out = tmp_path / "corrupt"
    cli(*TRAIN, "--out", str(out), crash_at=1500, check=False)
    (out / "checkpoint" / "agent.pt").write_bytes(b"not a checkpoint")
    result = cli(*TRAIN, "--out", str(out), check=False)
    assert result.returncode == 1 and "unreadable" in result.stderr
    assert (out / "checkpoint" / "agent.pt").read_bytes() == b"not a checkpoint"  # nothing destroyed


def test_help_and_listings():
    assert "ENVIRONMENT steps" in cli("train", "--help").stdout
    agents = cli("agents").stdout
    assert "sac" in agents and "dr2_no_mask" in agents
    assert "cartpole_swingup" in cli("tasks").stdout
    assert cli("--version").stdout.strip()
    result = cli("fly", check=False)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    result = cli(check=False)  # no command: a usage line and exit status 2, as git and pip do
    assert result.returncode == 2 and result.stderr.startswith("usage: python -m dr2_lite") and not result.stdout


def _parsers(parser, name="python -m dr2_lite"):
    """Every (name, parser) of the CLI, subcommands included."""
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _parsers(sub, f"{name} {sub_name}")


def test_every_flag_has_help_with_its_default_and_no_markup():
    from dr2_lite.cli import build_parser

    for name, parser in _parsers(build_parser()):
        text = parser.format_help()
        assert "``" not in text and ":func:" not in text and "{'" not in text, (name, text)
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)) or not action.option_strings:
                continue
            flag = action.option_strings[-1]
            assert action.help, f"{name} {flag} has no help"
            shows_default = "default" in action.help or action.choices or action.required
            if not isinstance(action, argparse._StoreTrueAction):  # a switch's default is off
                assert shows_default, f"{name} {flag}: help does not say its default: {action.help!r}"
            if action.dest != flag.lstrip("-").replace("-", "_") and action.nargs != 0:  # e.g. --shadow-size
                assert action.metavar, f"{name} {flag} shows its internal name {action.dest.upper()}"


@pytest.mark.parametrize("args, message", [
    (["train", "--agent", "dqn"], "invalid choice: 'dqn'"),
    (["train", "--task", "Pacman"], "valid Atari games"),
    (["sweep", "--out", "x", "--agents", "sac,dqn"], "unknown agent 'dqn'"),
    (["sweep", "--out", "x", "--variants", "dr3"], "unknown variant 'dr3'"),
    (["sweep", "--out", "x", "--tasks", "cartpole_swingup,Pacman"], "unknown DMC task or Atari game 'Pacman'"),
])
def test_names_are_checked_where_they_are_parsed(args, message):
    result = cli(*args, check=False)
    assert result.returncode == 2 and message in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_exported_policy_acts_like_the_checkpoint(base_run, tmp_path):
    import numpy as np
    import torch

    from dr2_lite.pretrained import export_policy, load_policy

    path = export_policy(base_run, tmp_path / "policy.pt", command="test")
    assert json.loads((tmp_path / "policy.pt.json").read_text())["trained_env_steps"] == 2000
    policy = load_policy(path)
    blob = torch.load(base_run / "checkpoint" / "agent.pt", weights_only=True)["agent"]
    full = load_policy(path)
    full.load_state_dict(blob)  # the fp32 weights of the same run
    obs = np.random.default_rng(0).integers(0, 255, (9, 84, 84), dtype=np.uint8)
    np.testing.assert_allclose(policy.act(obs, deterministic=True), full.act(obs, deterministic=True), atol=2e-2)
    with pytest.raises(FileNotFoundError, match="not found"):
        load_policy(tmp_path / "missing.pt")


def test_summarize_copies_finished_runs_and_measures_their_time(base_run, tmp_path):
    unfinished = base_run.parent / "sac-dr2-unfinished"
    unfinished.mkdir(exist_ok=True)
    (unfinished / "eval.csv").write_text((base_run / "eval.csv").read_text().splitlines()[0] + "\n")
    out = tmp_path / "collected"
    result = cli("summarize", str(base_run.parent), "--out", str(out), "--copy-runs", "--random-episodes", "1")
    assert "copied 1 finished run(s)" in result.stdout and "not finished" in result.stderr
    copy = out / "runs" / "sac-base"
    assert sorted(p.name for p in copy.iterdir()) == ["config.json", "eval.csv", "status.json", "train.csv"]
    timing = pd.read_csv(out / "wall_time.csv")
    assert list(timing["run_dir"]) == ["sac-base"] and (timing["updates"] > 0).all()
    assert ((timing["eval_fraction"] > 0) & (timing["eval_fraction"] < 1)).all()
    scores = pd.read_csv(out / "final_scores.csv")
    assert list(scores["env_step"]) == [2000] and (out / "learning_curve.png").stat().st_size > 0
