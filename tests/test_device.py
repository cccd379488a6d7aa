"""``--device``: names checked in one line, ``auto`` the CPU where torch sees no GPU, the device outside a
run's identity (a run resumes and loads on another one), and batches crossing to the agent's device.

The CUDA tests at the end run only where torch sees a GPU (they skip here, on CPU-only machines): a ci run
of every DMC agent on the GPU, its checkpoint resumed on the CPU, and ``bench --quick --device cuda``.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dr2_lite import catalogue, cli, device, pretrained
from dr2_lite.agents import AGENTS
from dr2_lite.config import ConfigError, TrainConfig
from dr2_lite.experiments import run_label
from dr2_lite.run_reader import load_run_agent
from dr2_lite.replay import PrioritizedReplayBuffer
from dr2_lite.loop import train_loop
from dr2_lite.resolve import check_config

CUDA = torch.cuda.is_available()
TINY = dict(budget="ci", env_steps=80, eval_every=80, eval_episodes=1, init_agent_steps=4, batch_size=4)


def test_device_names_are_checked_in_one_line(monkeypatch):
    for good in ("auto", "cpu", "cuda", "cuda:1"):
        assert TrainConfig(device=good).resolved().device == good
    for bad in ("gpu", "cuda:", "cuda:x", "CPU", None):
        with pytest.raises(ConfigError, match="device must be one of auto, cpu, cuda or cuda:N"):
            TrainConfig(device=bad).resolved()
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["train", "--device", "gpu"])
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert device.resolve_device("auto") == torch.device("cpu") and device.describe(torch.device("cpu")) == "cpu"
    with pytest.raises(ConfigError) as err:
        device.resolve_device("cuda")
    assert "\n" not in str(err.value) and str(err.value).startswith("device 'cuda': torch sees no CUDA GPU here")


def test_the_cli_refuses_a_missing_gpu_before_touching_the_folder(tmp_path):
    if CUDA:
        pytest.skip("this machine has a GPU")
    out = tmp_path / "run"
    result = subprocess.run([sys.executable, "-m", "dr2_lite", "train", "--budget", "ci", "--device", "cuda",
                             "--no-progress", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 1 and not out.exists()
    assert result.stderr.strip().splitlines() == [
        f"dr2_lite: error: device 'cuda': torch sees no CUDA GPU here (torch {torch.__version__}, built for "
        f"{'CUDA ' + torch.version.cuda if torch.version.cuda else 'CPU only'}); use --device cpu or auto"]


def test_the_device_is_how_a_run_is_computed_not_which_run_it_is(tmp_path):
    """A run trained with ``device=cpu`` is the same run for ``device=auto``: finished, it is not trained
    again (no RunConflict); the notebooks' folder names leave the device out; the recorded command keeps it;
    config.json and status.json say where it ran."""
    out = tmp_path / "run"
    train_loop(TrainConfig(device="cpu", **TINY), out)
    rows = (out / "eval.csv").read_text()
    assert train_loop(TrainConfig(device="auto", **TINY), out) == out and (out / "eval.csv").read_text() == rows
    assert json.loads((out / "config.json").read_text())["provenance"]["device"] == "cpu"
    assert json.loads((out / "status.json").read_text())["provenance"]["device"] == "cpu"
    assert run_label("dr2", None, {"device": "cuda", "threads": 2, "env_steps": 80}) == "sac-dr2@env_steps=80"
    cfg = TrainConfig(device="cuda:1", **TINY)
    words = catalogue.train_command(cfg, "runs/x").split()
    assert words[words.index("--device") + 1] == "cuda:1"
    assert check_config(cli._train_config(cli.build_parser().parse_args(words[3:]))).device == "cuda:1"
    assert "--device" not in catalogue.train_command(TrainConfig(**TINY), "runs/x")


def test_native_bf16_on_the_cpu_is_what_its_flags_say():
    try:
        flags = set(Path("/proc/cpuinfo").read_text().split("flags", 1)[1].split("\n", 1)[0].split())
    except (OSError, IndexError):
        pytest.skip("no /proc/cpuinfo flags to compare with")
    assert device.native_bf16(torch.device("cpu")) == bool(flags & {"avx512_bf16", "amx_tile"})


@pytest.mark.parametrize("native", [True, False])
def test_bf16_auto_is_on_exactly_where_bf16_is_native_and_the_run_says_what_it_chose(tmp_path, monkeypatch, native):
    """``bf16_convs=auto`` is the run's identity (``agent_config``); what it meant on the machine is in the
    provenance of config.json and status.json, as the device is; the default stays fp32 everywhere."""
    monkeypatch.setattr(device, "native_bf16", lambda dev: native)
    out = tmp_path / "auto"
    train_loop(TrainConfig(agent_args={"bf16_convs": "auto"}, **TINY), out)
    config, status = (json.loads((out / name).read_text()) for name in ("config.json", "status.json"))
    assert config["agent_config"]["bf16_convs"] == "auto"
    assert config["provenance"]["bf16_convs"] is native and status["provenance"]["bf16_convs"] is native
    monkeypatch.setattr(device, "native_bf16", lambda dev: not native)  # loaded on the other machine kind
    agent = load_run_agent(out)
    assert agent.encoder.bf16 is native and agent.target_encoder.bf16 is native  # the run's own precision
    policy = pretrained.load_policy(pretrained.export_policy(out, tmp_path / "policy.pt"))
    assert policy.encoder.bf16 is native
    train_loop(TrainConfig(**TINY), tmp_path / "default")
    assert json.loads((tmp_path / "default" / "config.json").read_text())["provenance"]["bf16_convs"] is False


class Crash(Exception):
    pass


def test_a_run_keeps_the_precision_auto_chose_when_it_resumes_on_another_machine_kind(tmp_path, monkeypatch):
    def crash_at(step):
        if step >= 1500:  # after the checkpoint at the first episode end (1000 env steps)
            raise Crash

    cfg = TrainConfig(agent_args={"bf16_convs": "auto"}, **{**TINY, "env_steps": 2000, "eval_every": 1000})
    out = tmp_path / "run"
    monkeypatch.setattr(device, "native_bf16", lambda dev: True)
    with pytest.raises(Crash):
        train_loop(cfg, out, progress=False, on_step=crash_at)
    monkeypatch.setattr(device, "native_bf16", lambda dev: False)
    train_loop(cfg, out, progress=False)
    assert json.loads((out / "status.json").read_text())["provenance"]["bf16_convs"] is True
    steps = [int(float(row.split(",")[4])) for row in (out / "eval.csv").read_text().splitlines()[1:]]
    assert steps == [0, 1000, 2000]


def test_batches_reach_the_agents_device_and_priorities_come_back_to_the_host():
    buf = PrioritizedReplayBuffer(40, (3, 8, 8), (), 4, np.int64, seed=0, alpha=0.5, beta0=0.4, beta_steps=10)
    buf.start_episode(np.zeros((3, 8, 8), np.uint8))
    for t in range(30):
        buf.add(np.int64(t % 3), 1.0, np.full((3, 8, 8), t, np.uint8), episode_end=t == 29)
    cpu = torch.device("cpu")
    assert device.on_device(buf, cpu) is buf  # on the CPU nothing is wrapped
    view = device.DeviceReplay(buf, cpu)  # the wrapper a GPU run gets, exercised on the host
    assert len(view) == len(buf) and view.capacity == buf.capacity
    batch = view.sample(8)
    assert {k: v.device for k, v in batch.items()} == {k: cpu for k in batch}
    view.update_priorities(batch["index"], torch.full((8,), 5.0))  # tensors in, the buffer's numpy update out
    drawn = np.asarray(batch["index"])
    np.testing.assert_allclose(buf.priority[drawn], 5.0 + buf.eps)


# ---------------------------------------------------------------- on a GPU only
cuda_only = pytest.mark.skipif(not CUDA, reason="torch sees no CUDA GPU here: the CUDA path is untested on this machine")
CRASHING_CLI = Path(__file__).with_name("crashing_cli.py")
GPU_RUN = ["train", "--budget", "ci", "--task", "cartpole_swingup", "--env-steps", "2000", "--eval-every", "1000",
           "--eval-episodes", "1", "--init-agent-steps", "100", "--batch-size", "16", "--no-progress"]


@cuda_only
@pytest.mark.parametrize("name", [a for a, spec in AGENTS.items() if spec.kind == "continuous"])
def test_every_dmc_agent_trains_with_dr2_on_the_gpu_and_resumes_on_the_cpu(tmp_path, name):
    """2000 env steps with a checkpoint at 1000: on the GPU until a crash at 1500, then resumed on the CPU."""
    out = tmp_path / name
    args = [*GPU_RUN, "--agent", name, "--dr2", "--out", str(out)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    crashed = subprocess.run([sys.executable, str(CRASHING_CLI), "1500", *args, "--device", "cuda"],
                             capture_output=True, text=True, timeout=900, env=env)
    assert crashed.returncode == 3, crashed.stderr
    assert json.loads((out / "config.json").read_text())["provenance"]["device"].startswith("cuda:0 (")
    resumed = subprocess.run([sys.executable, "-m", "dr2_lite", *args, "--device", "cpu"], capture_output=True,
                             text=True, timeout=900, env=env)
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads((out / "status.json").read_text())["provenance"]["device"] == "cpu"
    steps = [int(row.split(",")[4]) for row in (out / "eval.csv").read_text().splitlines()[1:]]
    assert steps == [0, 1000, 2000]


@cuda_only
def test_bench_quick_on_the_gpu(tmp_path):
    """The GPU's report recomputes from its own timings as the CPU's does (tests/test_bench.py)."""
    from dr2_lite.bench import bench
    from tests.test_bench import check_report

    report = bench(quick=True, log=lambda *a: None, device="cuda")
    assert report["device"].startswith("cuda:0 (")
    check_report(report)
