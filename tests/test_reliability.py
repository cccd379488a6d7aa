"""Nothing lost, every bad input one line: the rows of docs/reliability.md for `train`, each through the real CLI.

Runs are the ci-sized ones of tests/test_cli.py (2 cartpole episodes, updates from agent step 100).
"""
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from dr2_lite.agents.sac import SACConfig
from dr2_lite.config import ConfigError, TrainConfig
from dr2_lite.runfolder import FolderBusy, FolderLock
from dr2_lite.resolve import check_config

from .test_cli import TRAIN, cli

TIMING = ["eval_s"]  # wall-clock seconds: the only evaluation column allowed to differ between two runs


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "sac-base"
    cli(*TRAIN, "--out", str(out))
    return out


def one_line_error(result, *phrases):
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 1 and len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for phrase in phrases:
        assert phrase in lines[0], lines[0]
    return lines[0]


def same_rows(a, b, train_cols=("env_step", "episode_return", "critic_loss")):
    pd.testing.assert_frame_equal(pd.read_csv(a / "eval.csv").drop(columns=TIMING),
                                  pd.read_csv(b / "eval.csv").drop(columns=TIMING))
    cols = list(train_cols)
    pd.testing.assert_frame_equal(pd.read_csv(a / "train.csv")[cols], pd.read_csv(b / "train.csv")[cols])


# ------------------------------------------------------------------------------------------ data loss


@pytest.mark.parametrize("keep_status", [False, True])
def test_rows_without_their_checkpoint_are_refused_not_deleted(finished, tmp_path, keep_status):
    # A run copied out of data/results without status.json, or one whose checkpoint was deleted.
    copy = tmp_path / "copy"
    shutil.copytree(finished, copy, ignore=shutil.ignore_patterns("checkpoint", *([] if keep_status else ["status.json"])))
    before = {name: (copy / name).read_text() for name in ("eval.csv", "train.csv")}
    result = cli(*TRAIN, "--out", str(copy), check=False)
    if keep_status:  # finished: nothing to resume, nothing touched
        assert result.returncode == 0 and "already finished" in result.stdout
    else:
        one_line_error(result, "no checkpoint", "eval.csv has 3 rows", "mv ")
    assert {name: (copy / name).read_text() for name in before} == before


def test_a_run_killed_before_its_first_checkpoint_starts_over(finished, tmp_path):
    # One episode (the first checkpoint comes at its end), killed half-way: its one row (the evaluation at
    # step 0) is what a new start writes again, so the rerun starts over instead of refusing.
    args, out = [*TRAIN, "--env-steps", "1000"], tmp_path / "early"
    assert cli(*args, "--out", str(out), crash_at=400, check=False).returncode == 3
    assert not (out / "checkpoint").exists() and len(pd.read_csv(out / "eval.csv")) == 1
    cli(*args, "--out", str(out))
    evals = pd.read_csv(out / "eval.csv").drop(columns=TIMING)
    assert list(evals["env_step"]) == [0, 1000]
    pd.testing.assert_frame_equal(evals.iloc[:1], pd.read_csv(finished / "eval.csv").drop(columns=TIMING).iloc[:1])


def test_a_torn_status_json_resumes_from_the_final_checkpoint(finished, tmp_path):
    copy = tmp_path / "torn"
    shutil.copytree(finished, copy)
    (copy / "status.json").write_text("")  # killed while writing it
    result = cli(*TRAIN, "--out", str(copy))
    assert "already finished" not in result.stdout
    assert json.loads((copy / "status.json").read_text())["finished"] is True
    same_rows(copy, finished)


def test_a_second_process_in_a_run_folder_is_refused_with_the_holders_pid(finished, tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    with FolderLock(out / "run.lock", "training"):
        result = cli(*TRAIN, "--out", str(out), check=False)
    one_line_error(result, f"pid {os.getpid()}", str(out))
    assert sorted(p.name for p in out.iterdir()) == ["run.lock"]  # nothing written


def test_a_lock_left_by_a_killed_process_is_taken_over(tmp_path):
    path = tmp_path / "run.lock"
    code = ("import os, signal, sys; from dr2_lite.runfolder import FolderLock; "
            "lock = FolderLock(sys.argv[1]).__enter__(); os.kill(os.getpid(), signal.SIGKILL)")
    child = subprocess.run([sys.executable, "-c", code, str(path)])
    assert child.returncode == -signal.SIGKILL and path.read_text().strip()  # its pid is still written there
    with FolderLock(path) as lock:
        with pytest.raises(FolderBusy, match=f"pid {os.getpid()}"):
            FolderLock(path).__enter__()  # a second holder, even in this process, is refused
    assert lock.file.closed


def _in_private_tmpfs(mount_options: str, mnt, *args):
    """Run the CLI (``args``) with folder ``mnt`` on a tmpfs of its own, mounted in a private user and
    mount namespace, so nothing outside the test sees it; stdout ends with the listing of ``mnt/run``."""
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-rm", "true"]).returncode != 0:
        pytest.skip("needs unshare -rm (user and mount namespaces) to mount a private tmpfs")
    script = ('mount -t tmpfs -o "$1" tmpfs "$2" || exit 99; dir=$2; shift 2; "$@"; rc=$?; '
              'echo LISTING; ls -A "$dir/run" 2>/dev/null; exit $rc')
    return subprocess.run(["unshare", "-rm", "sh", "-c", script, "sh", mount_options, str(mnt), *args],
                          capture_output=True, text=True, timeout=600)


def test_a_full_disk_is_named_and_leaves_no_half_written_checkpoint(tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()  # 1 MiB holds the config and CSVs but not a sac checkpoint
    result = _in_private_tmpfs("size=1m", mnt, sys.executable, "-m", "dr2_lite", *TRAIN, "--out", str(mnt / "run"))
    line = one_line_error(result, "disk full")  # at the first checkpoint: there is no previous one to keep
    assert "no checkpoint had been written yet" in line and "rerun the same command to start the run over" in line
    left = result.stdout.split("LISTING", 1)[1].split()
    assert "checkpoint.tmp" not in left and {"config.json", "eval.csv", "train.csv"} <= set(left), left


def test_a_read_only_out_is_one_line(tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    result = _in_private_tmpfs("ro,size=1m", mnt, sys.executable, "-m", "dr2_lite", *TRAIN, "--out", str(mnt / "run"))
    one_line_error(result, "read-only file system")


@pytest.mark.parametrize("below", [False, True])
def test_out_on_or_under_a_regular_file_is_one_line(tmp_path, below):
    path = tmp_path / "a_file"
    path.write_text("not a folder")
    result = cli(*TRAIN, "--out", str(path / "run" if below else path), check=False)
    one_line_error(result, "is a file, not a folder", str(path))
    assert path.read_text() == "not a folder"


@pytest.mark.parametrize("command", ["sweep", "report"])
def test_sweep_and_report_out_under_a_regular_file_is_one_line(finished, tmp_path, command):
    path = tmp_path / "a_file"
    path.write_text("not a folder")
    args = (["sweep", "--budget", "ci", "--out", str(path / "s")] if command == "sweep"
            else ["report", str(finished), "--reps", "10", "--out", str(path / "report")])
    one_line_error(cli(*args, check=False), "is a file, not a folder", str(path))
    assert path.read_text() == "not a folder"


# ------------------------------------------------------------------------------------- silently wrong


def test_overrides_take_their_fields_types():
    cfg = check_config(TrainConfig(variant="dr2", budget="ci", agent_args={"bf16_convs": "False", "lr": "5e-4"},
                                   dr2_args={"meta_every": "4", "lambda_offdiag": "none", "center": "true"}))
    assert cfg.agent_args == {"bf16_convs": False, "lr": 5e-4}
    assert cfg.dr2_args == {"meta_every": 4, "lambda_offdiag": None, "center": True}
    assert type(cfg.dr2_args["meta_every"]) is int and type(cfg.agent_args["lr"]) is float
    with pytest.raises(ConfigError, match="SACConfig.batch_size takes int, got '1.5'"):
        check_config(TrainConfig(budget="ci", agent_args={"batch_size": "1.5"}))
    for given, meant in (("Auto", "auto"), ("true", True), (False, False)):  # bool | Literal["auto"]
        assert check_config(TrainConfig(budget="ci", agent_args={"bf16_convs": given})).agent_args == {"bf16_convs": meant}


@pytest.mark.parametrize("args, phrases", [
    (["--set", "bf16_convs=maybe"], ["SACConfig.bf16_convs takes bool | 'auto'", "'maybe'"]),
    (["--set", "lr=abc"], ["SACConfig.lr takes float", "'abc'"]),
    (["--dr2", "--dr2-set", "beta_rr=abc"], ["DR2Config.beta_rr takes float"]),
    (["--dr2", "--dr2-set", "nosuch=1"], ["unknown DR2Config field(s) nosuch", "valid: beta_mode, beta_rr"]),
    (["--dr2-set", "meta_every=4"], ["given for the base agent", "--dr2"]),
    (["--seed", "-1"], ["--seed", "non-negative"]),
    (["--init-agent-steps", "-3"], ["--init-agent-steps", "non-negative"]),
    (["--seed", "one"], ["--seed", "'one'"]),
])
def test_bad_values_are_one_line_errors_naming_the_field(tmp_path, args, phrases):
    out = tmp_path / "x"
    result = cli(*TRAIN, "--out", str(out), *args, check=False)
    lines = result.stderr.strip().splitlines()
    assert result.returncode != 0 and len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert all(p in lines[0] for p in phrases), lines[0]
    assert not out.exists()


def test_config_json_holds_the_resolved_configs_and_provenance(finished):
    record = json.loads((finished / "config.json").read_text())
    assert record["agent_config"]["lr"] == SACConfig().lr and record["agent_config"]["batch_size"] == 16
    assert record["dr2_config"] is None  # the base
    prov = record["provenance"]
    assert prov["dr2_lite"] and prov["cpu"] and prov["torch"].startswith("2.")
    assert "git_commit" in prov  # None outside a git checkout
    assert json.loads((finished / "status.json").read_text())["provenance"]["cpu"] == prov["cpu"]


def test_a_resume_under_changed_defaults_is_refused_naming_the_fields(finished, tmp_path):
    copy = tmp_path / "old-defaults"
    shutil.copytree(finished, copy)
    (copy / "status.json").unlink()
    record = json.loads((copy / "config.json").read_text())
    record["agent_config"]["lr"] = 0.5  # as if the default had changed since the run started
    (copy / "config.json").write_text(json.dumps(record))
    one_line_error(cli(*TRAIN, "--out", str(copy), check=False), "different run", "agent_config.lr")


def test_a_config_field_added_since_is_taken_at_its_default(finished, tmp_path):
    """A folder written before a config field existed still resumes when this run leaves the new field at
    its default (here ``n_step``, deleted from the record as if the run predated it; ``state_encoder``, the
    field this first guarded, is now refused on pixel tasks before any folder is read), and is refused
    when it does not."""
    copy = tmp_path / "before-the-field"
    shutil.copytree(finished, copy)
    record = json.loads((copy / "config.json").read_text())
    del record["agent_config"]["n_step"]
    (copy / "config.json").write_text(json.dumps(record))
    assert "already finished" in cli(*TRAIN, "--out", str(copy)).stdout
    one_line_error(cli(*TRAIN, "--out", str(copy), "--set", "n_step=3", check=False), "different run", "n_step")


def test_a_config_json_from_before_the_resolved_configs_is_compared_on_its_train_config(finished, tmp_path):
    copy = tmp_path / "legacy"
    shutil.copytree(finished, copy)
    record = json.loads((copy / "config.json").read_text())
    legacy = {"dr2_lite": record["dr2_lite"], "config": record["config"]}  # what runs before issue 22 wrote
    (copy / "config.json").write_text(json.dumps(legacy))
    assert "already finished" in cli(*TRAIN, "--out", str(copy)).stdout


# ------------------------------------------------------------------ resume == uninterrupted, with DR2


DR2_TRAIN_COLS = ("env_step", "episode_return", "critic_loss", "rr_loss", "mask_mean", "meta_grad_norm")


def test_sac_dr2_with_meta_every_4_and_the_relative_beta_resumes_exactly(tmp_path):
    # The mask optimiser's state and DR2's update counter (which decides when the meta step runs) resume too,
    # and so do the relative beta's running averages of the gradient norms.
    # 25 updates before the checkpoint at env step 1000 (not a multiple of 4: the meta step's phase must resume).
    args = [*TRAIN, "--batch-size", "8", "--dr2", "--dr2-set", "meta_every=4", "--dr2-set", "beta_mode=relative"]
    whole, resumed = tmp_path / "whole", tmp_path / "resumed"
    cli(*args, "--out", str(whole))
    assert cli(*args, "--out", str(resumed), crash_at=1500, check=False).returncode == 3
    cli(*args, "--out", str(resumed))
    same_rows(resumed, whole, DR2_TRAIN_COLS + ("beta_rr", "grad_rr", "grad_rest", "grad_cos"))
    config = json.loads((whole / "config.json").read_text())["dr2_config"]
    assert config["meta_every"] == 4 and config["beta_mode"] == "relative"
    assert pd.read_csv(whole / "train.csv")["beta_rr"].iloc[-1] != 0.1


@pytest.mark.parametrize("agent", ["der", "playvirtual_atari_cpu", "plastic"])
def test_an_atari_agent_with_dr2_resumes_exactly(tmp_path, agent):
    # Breakout loses a life every few dozen random agent steps, so checkpoints come soon after each evaluation.
    # playvirtual_atari_cpu adds the transition and backward models and the cycle weight's ramp; plastic its
    # SAM step and head resets every 20 updates (before and after the crash).
    args = ["train", "--agent", agent, "--dr2", "--task", "Breakout", "--budget", "ci", "--seed", "2",
            "--env-steps", "800", "--eval-every", "400", "--eval-episodes", "1", "--init-agent-steps", "100",
            "--batch-size", "8", "--threads", "1", "--no-progress",
            *(["--set", "reset_every=20"] if agent == "plastic" else [])]
    whole, resumed = tmp_path / "whole", tmp_path / "resumed"
    cli(*args, "--out", str(whole))
    assert cli(*args, "--out", str(resumed), crash_at=700, check=False).returncode == 3
    assert (resumed / "checkpoint").exists()
    cli(*args, "--out", str(resumed))
    cols = ("env_step", "episode_return", "rl_loss", "rr_loss", "mask_mean")
    own = {"playvirtual_atari_cpu": ("fp_loss", "vc_loss"), "plastic": ("sam_sharpness", "dormant_ratio")}
    same_rows(resumed, whole, cols + own.get(agent, ()))


def test_checkpoint_every_saves_between_evaluations_and_is_not_part_of_the_run(tmp_path):
    # Evaluations at 0 and 2000 only: without --checkpoint-every a crash at 1500 leaves nothing to resume.
    args = [*TRAIN, "--eval-every", "2000"]
    whole, resumed, plain = tmp_path / "whole", tmp_path / "resumed", tmp_path / "plain"
    cli(*args, "--out", str(whole))
    assert cli(*args, "--out", str(plain), crash_at=1500, check=False).returncode == 3
    assert not (plain / "checkpoint").exists()
    assert cli(*args, "--checkpoint-every", "1000", "--out", str(resumed), crash_at=1500, check=False).returncode == 3
    assert (resumed / "checkpoint").exists()  # at the 1000-step episode end
    cli(*args, "--out", str(resumed))  # resumes under another checkpoint interval: the same run
    same_rows(resumed, whole)
    assert "checkpoint_every must be positive" in str(pytest.raises(ConfigError, TrainConfig(
        budget="ci", checkpoint_every=0).resolved).value)


# ----------------------------------------------------------------------- the checkpoint's own writes


class _TinyAgent(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.net = torch.nn.Linear(3, 2)
        self.opt = torch.optim.Adam(self.net.parameters())

    def optimizers(self):
        return {"net": self.opt}


def _tiny_replay():
    from dr2_lite.replay import ReplayBuffer

    replay = ReplayBuffer(8, (1, 4, 4), (1,), 1, np.float32, seed=0)
    replay.start_episode(np.zeros((1, 4, 4), np.uint8))
    return replay


def test_every_checkpoint_file_is_fsynced_before_the_rename(tmp_path, monkeypatch):
    import dr2_lite.checkpoint as ck

    synced, real_fsync = [], os.fsync
    monkeypatch.setattr(ck.os, "fsync", lambda fd: (synced.append(os.readlink(f"/proc/self/fd/{fd}")), real_fsync(fd)))
    ck.save_checkpoint(tmp_path, _TinyAgent(), _tiny_replay(), {"agent_step": 1})
    tmp = str(tmp_path / "checkpoint.tmp")
    assert [Path(p).name for p in synced[:4]] == ["agent.pt", "replay.npz", "state.json", "checkpoint.tmp"]
    assert all(p.startswith(tmp) for p in synced[:4]) and (tmp_path / "checkpoint" / "replay.npz").is_file()


def test_a_checkpoint_write_that_fails_on_a_full_disk_keeps_the_previous_one(tmp_path, monkeypatch):
    import dr2_lite.checkpoint as ck

    agent, replay = _TinyAgent(), _tiny_replay()
    ck.save_checkpoint(tmp_path, agent, replay, {"agent_step": 1})

    def torn_save(obj, f):  # what torch.save does when the disk fills mid-write
        f.write(b"\0" * 10)
        raise RuntimeError("[enforce fail at inline_container.cc:626] . unexpected pos 64 vs 10")

    monkeypatch.setattr(ck.torch, "save", torn_save)
    monkeypatch.setattr(ck.shutil, "disk_usage", lambda path: shutil._ntuple_diskusage(10**9, 10**9, 0))
    with pytest.raises(OSError, match="disk full") as err:
        ck.save_checkpoint(tmp_path, agent, replay, {"agent_step": 2})
    assert err.value.errno == errno.ENOSPC
    assert not (tmp_path / "checkpoint.tmp").exists()
    assert json.loads((tmp_path / "checkpoint" / "state.json").read_text()) == {"agent_step": 1}
