"""`bench --quick` runs, and every rate and ratio in its JSON is recomputed here from the raw timings the
report keeps beside it (never a speed assertion: timings are not tests; a ratio of the wrong two is)."""
import json
import subprocess
import sys

import numpy as np

from dr2_lite.bench import Timing, update_row
from dr2_lite.bench_inputs import filled_replay


def per_s(timing: dict) -> float:
    return timing["calls"] / timing["seconds"]


def near(reported: float, expected: float, places: int) -> None:
    """``reported`` is ``expected`` rounded to ``places`` decimals."""
    assert abs(reported - expected) <= 0.51 * 10 ** -places + 1e-12 * abs(expected), (reported, expected)


def check_update_rows(rows: dict, peak_gflops: float) -> None:
    """Each row's rate, FLOP figures and ratios from its own timing, the reference's from its two brackets; a
    DR2 row's cost against its base agent's row, a bf16 row's speedup against the same setting in fp32."""
    ref = rows["reference"]
    assert len(ref["timings"]) == 2  # measured before and after the agents
    ref_rate = sum(per_s(t) for t in ref["timings"]) / 2
    near(ref["updates_per_s"], ref_rate, 3)
    near(ref["gflop_per_update"], ref["flop_per_update"] / 1e9, 2)
    near(ref["achieved_gflops"], ref_rate * ref["flop_per_update"] / 1e9, 1)
    near(ref["fraction_of_matmul_peak"], ref_rate * ref["flop_per_update"] / 1e9 / peak_gflops, 3)
    assert "update_ratio" not in ref  # 1 by definition: nothing to report
    for name, row in rows.items():
        if name == "reference":
            continue
        agent, setting = name.split(" ", 1)
        fp32 = setting.removesuffix(" bf16_convs")
        base = f"{agent} base" + setting[len(fp32):]
        rate = per_s(row["timing"])
        near(row["updates_per_s"], rate, 3)
        near(row["gflop_per_update"], row["flop_per_update"] / 1e9, 2)
        near(row["achieved_gflops"], rate * row["flop_per_update"] / 1e9, 1)
        near(row["update_ratio"], rate / ref_rate, 3)
        if name == base:
            assert "dr2_cost_ratio" not in row  # 1 by definition
        else:
            near(row["dr2_cost_ratio"], per_s(rows[base]["timing"]) / rate, 3)
            assert row["flop_per_update"] > rows[base]["flop_per_update"]  # the RR term and the meta step cost FLOPs
        if fp32 != setting:
            near(row["bf16_speedup"], rate / per_s(rows[f"{agent} {fp32}"]["timing"]), 3)
            assert row["flop_per_update"] == rows[f"{agent} {fp32}"]["flop_per_update"]  # same ops, other dtype
        else:
            assert "bf16_speedup" not in row


def check_report(report: dict, calls: int = 3) -> None:
    """Every figure of a ``bench --quick`` report recomputed from the raw measurements it records."""
    peak = report["matmul_peak_timing"]
    peak_gflops = 2 * peak["n"] ** 3 * per_s(peak) / 1e9  # 2 n^3 FLOPs a product
    near(report["matmul_peak_gflops"], peak_gflops, 1)
    rows = report["updates"]["32"]
    assert set(rows) == {"reference", "sac base", "sac dr2", "sac base bf16_convs", "sac dr2 bf16_convs"}
    assert all(row["timing"]["calls"] == calls for name, row in rows.items() if name != "reference")
    check_update_rows(rows, peak_gflops)

    part = report["iteration_breakdown"]
    t = part["timings"]
    seconds = {"env_step": 1 / per_s(t["env_agent_step"]), "replay_sample": 1 / per_s(t["replay_sample"]),
               "augmentation": 2 / per_s(t["augmentation"])}  # obs and next_obs: two calls an iteration
    seconds["update_rest"] = max(1 / per_s(t["update"]) - seconds["replay_sample"] - seconds["augmentation"], 0.0)
    total = sum(seconds.values())
    assert set(part["seconds"]) == set(part["fraction"]) == set(seconds)
    for key, value in seconds.items():
        near(part["seconds"][key], value, 5)
        near(part["fraction"][key], value / total, 3)
    near(part["env_replay_aug_fraction"], (total - seconds["update_rest"]) / total, 3)

    env = report["env_timings"]["cartpole_swingup"]
    assert env["action_repeat"] == 8  # PlaNet's repeat for cartpole: env steps are 8 agent steps
    near(report["env_steps_per_s"]["cartpole_swingup"], env["agent_steps"] / env["seconds"] * env["action_repeat"], 1)
    for game, timing in report["atari_timings"].items():
        near(report["atari_agent_steps_per_s"][game], per_s(timing), 1)

    # the frame arrays measured in a fresh process are the ones a buffer of that size holds here
    for key, shape, action_shape, dtype in (("dmc_100k_env_steps", (3, 84, 84), (1,), np.float32),
                                            ("atari_100k_agent_steps", (1, 84, 84), (), np.int64)):
        memory = report["memory"][key]
        frames = filled_replay(memory["transitions"], shape, action_shape=action_shape, action_dtype=dtype).frames
        assert memory["frames_bytes"] == frames.nbytes
        near(memory["frames_MB"], frames.nbytes / 2 ** 20, 1)


def test_update_row_on_hand_made_timings():
    """4 updates in 2 s: 2 updates/s; against a base of 6 in 2 s one DR2 update costs 1.5 base updates."""
    row = update_row(Timing(4, 2.0), flops=3 * 10 ** 9, base=Timing(6, 2.0))
    assert row == {"updates_per_s": 2.0, "gflop_per_update": 3.0, "achieved_gflops": 6.0,
                   "timing": {"calls": 4, "seconds": 2.0}, "flop_per_update": 3 * 10 ** 9, "dr2_cost_ratio": 1.5}
    assert "dr2_cost_ratio" not in update_row(Timing(6, 2.0), flops=10 ** 9)


def test_bench_quick_writes_json_whose_ratios_recompute_from_its_timings(tmp_path):
    out = tmp_path / "bench.json"
    result = subprocess.run([sys.executable, "-m", "dr2_lite", "bench", "--quick", "--json", str(out)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    report = json.loads(out.read_text())
    assert report["device"] and report["quick"] is True
    check_report(report)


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


def test_relative_beta_cost_ratios_are_the_rounds_absolute_rate_over_relative_rate():
    """benchmarks/relative_beta_cost.py: each round's ratio is recomputed from the raw timings it keeps, and the
    median is theirs."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "benchmarks" / "relative_beta_cost.py"
    spec = importlib.util.spec_from_file_location("relative_beta_cost", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    script.AGENTS = (("sac", 8),)
    row = script.relative_beta_cost(rounds=2, n=1, log=lambda *a: None)["agents"]["sac"]
    rate = lambda t: t["calls"] / t["seconds"]  # noqa: E731
    ratios = [rate(a) / rate(r) for a, r in zip(row["timings"]["absolute"], row["timings"]["relative"])]
    assert row["batch"] == 8 and len(ratios) == 2
    assert row["cost_ratios"] == [round(x, 3) for x in ratios]
    assert row["cost_ratio_median"] == round(float(np.median(ratios)), 3)
