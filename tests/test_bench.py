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
    assert set(report["iteration_breakdown"]["fraction"]) == {"env_step", "replay_sample", "augmentation",
                                                              "update_rest"}
    assert report["env_steps_per_s"]["cartpole_swingup"] > 0
    assert report["memory"]["dmc_100k_env_steps"]["frames_MB"] > 0
