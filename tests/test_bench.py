"""`bench --quick` runs and writes valid JSON with ratios (never a speed assertion: timings are not tests)."""
import json
import subprocess
import sys


def test_bench_quick_writes_json_with_ratios(tmp_path):
    out = tmp_path / "bench.json"
    result = subprocess.run([sys.executable, "-m", "dr2_lite", "bench", "--quick", "--json", str(out)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    report = json.loads(out.read_text())
    rows = report["updates"]["32"]
    assert rows["reference"]["update_ratio"] == 1.0
    for name in ("sac base", "sac dr2"):
        assert rows[name]["update_ratio"] > 0 and rows[name]["dr2_cost_ratio"] > 0
    assert rows["sac base"]["dr2_cost_ratio"] == 1.0
    for name in ("sac base", "sac dr2"):  # issue 27: bf16 against fp32 of the same setting, DR2 included
        assert rows[f"{name} bf16_convs"]["bf16_speedup"] > 0
    assert report["device"]
    assert set(report["iteration_breakdown"]["fraction"]) == {"env_step", "replay_sample", "augmentation",
                                                              "update_rest"}
    assert report["env_steps_per_s"]["cartpole_swingup"] > 0
    assert report["memory"]["dmc_100k_env_steps"]["frames_MB"] > 0


def test_update_profile_charges_backward_to_the_module_that_ran_forward():
    """benchmarks/update_profile.py: a big and a tiny layer; the big one's backward is charged to it, not `other`."""
    import importlib.util
    from pathlib import Path

    import torch
    from torch.profiler import ProfilerActivity, profile

    path = Path(__file__).parents[1] / "benchmarks" / "update_profile.py"
    spec = importlib.util.spec_from_file_location("update_profile", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)

    class Two(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.big = torch.nn.Conv2d(32, 32, 5, padding=2)  # ~1.7 GFLOP per backward: far above the
            self.tiny = torch.nn.Linear(4, 1)  # tiny layer's per-op profiler cost even on busy cores

    model, x = Two(), torch.randn(16, 32, 32, 32)
    handles = script._scope_hooks(model)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(3):
            (model.big(x).mean() + model.tiny(torch.ones(4)).sum()).backward()
    for handle in handles:
        handle.remove()
    parts = script.split_by_module(prof.events())
    assert parts["big"]["forward"] > 0 and parts["big"]["backward"] > 0
    assert parts["big"]["backward"] > 5 * parts["tiny"]["backward"], parts
    assert parts["big"]["backward"] > parts.get("other", {}).get("backward", 0.0)
    assert not model.big._forward_pre_hooks  # the hooks came off


def test_eval_cost_splits_an_evaluation_into_its_three_parts():
    """benchmarks/eval_cost.py: physics, render and policy are each timed, and together they are the whole."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "benchmarks" / "eval_cost.py"
    spec = importlib.util.spec_from_file_location("eval_cost", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    report = script.eval_cost("cartpole_swingup", episodes=1, log=lambda *a: None)
    assert report["agent_steps"] == 125  # 1000 env steps at action repeat 8
    assert set(report["share"]) == {"physics", "render", "policy"}
    assert all(v > 0 for v in report["ms_per_agent_step"].values())
    assert abs(sum(report["share"].values()) - 1) < 0.01
