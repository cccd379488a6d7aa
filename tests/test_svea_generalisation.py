"""Several runs' distraction evaluations side by side (generalization.generalisation_cells, dr2_gaps,
generalisation_reading) and scripts/svea_generalisation.py's commands, on hand-made rows."""
import importlib.util
import json
from pathlib import Path

import pandas as pd
import pytest

from dr2_lite import generalization as gen
from dr2_lite import paper

ROOT = Path(__file__).resolve().parents[1]

# (variant, seed) -> (clean, video_hard_proxy) returns at the final env step
FINAL = {("base", 1): (400.0, 100.0), ("base", 2): (300.0, 150.0),
         ("dr2", 1): (420.0, 210.0), ("dr2", 2): (500.0, 160.0)}


def _rows(episodes=10, eval_seed=0):
    rows = []
    for (variant, seed), returns in FINAL.items():
        run = f"runs/svea-{variant}/cartpole_swingup/seed{seed}"
        rows.append({"agent": "svea", "variant": variant, "task": "cartpole_swingup", "seed": seed, "env_step": 20000,
                     "distraction": "clean", "episode_return": -999.0, "eval_episodes": episodes,
                     "eval_seed": eval_seed, "run_dir": run})  # an earlier evaluation: must be ignored
        for name, ret in zip(("clean", "video_hard_proxy"), returns):
            rows.append({"agent": "svea", "variant": variant, "task": "cartpole_swingup", "seed": seed,
                         "env_step": 40000, "distraction": name, "episode_return": ret, "eval_episodes": episodes,
                         "eval_seed": eval_seed, "run_dir": run})
    return pd.DataFrame(rows)


def test_cells_gaps_and_reading_by_hand():
    rows = _rows()
    cells = gen.generalisation_cells(rows).set_index(["variant", "distraction"])
    assert list(cells.index.get_level_values("distraction")[:2]) == ["clean", "video_hard_proxy"]  # ALL's order
    assert cells.loc[("base", "clean"), "mean_return"] == pytest.approx(350.0)
    assert cells.loc[("base", "video_hard_proxy"), ["min_return", "max_return"]].tolist() == [100.0, 150.0]
    assert cells.loc[("base", "video_hard_proxy"), "kept_of_clean"] == pytest.approx((100 / 400 + 150 / 300) / 2)
    assert cells.loc[("dr2", "video_hard_proxy"), "kept_of_clean"] == pytest.approx((210 / 420 + 160 / 500) / 2)
    assert (cells["seeds"] == 2).all() and (cells["env_step"] == 40000).all()
    gaps = gen.dr2_gaps(rows).set_index("distraction")
    assert gaps.loc["clean", "mean_gap"] == pytest.approx((20 + 200) / 2) and gaps.loc["clean", "dr2_ahead"] == 2
    assert gaps.loc["video_hard_proxy", ["min_gap", "max_gap"]].tolist() == [10.0, 110.0]
    text = gen.generalisation_reading(gen.generalisation_cells(rows), gen.dr2_gaps(rows), paper.paper_table("dmcgb"),
                                      "cartpole_swingup")
    table3 = paper.paper_table("dmcgb").query("task == 'cartpole_swingup' and setting == 'video_hard'")
    svea, dr2 = (table3.set_index("method").loc[m, "mean"] for m in ("SVEA", "DR2"))
    assert f"SVEA {svea:.0f}, DR2 {dr2:.0f}" in text.splitlines()[1]  # beside the hard proxy, not beside clean
    assert "Table 3" not in text.splitlines()[0]
    assert "base 125.0 (seeds 100.0-150.0, keeps 38% of clean)" in text
    assert "2 paired seeds at 40,000 env steps" in text
    # clean gaps +20, +200: mean 110, t interval 110 +- 12.706 * 127.28 / sqrt(2) covers 0 (two seeds fit anything)
    assert "DR2 - base +110.0 (t [-1033.6, +1253.6]), ahead on 2 of 2 seeds" in text
    assert "excludes 0 under 0 of 2 conditions" in text and "probability 0.5 by chance alone" in text
    assert "same side of its base" not in text


def test_one_seed_behind_and_mixed_settings():
    rows = _rows()
    rows.loc[(rows["variant"] == "dr2") & (rows["seed"] == 2) & (rows["distraction"] == "video_hard_proxy"),
             "episode_return"] = 50.0  # DR2 now behind on seed 2 under the hard proxy
    gaps = gen.dr2_gaps(rows).set_index("distraction")
    assert gaps.loc["video_hard_proxy", "dr2_ahead"] == 1
    assert "excludes 0 under 0 of 2 conditions" in gen.generalisation_reading(gen.generalisation_cells(rows),
                                                                              gen.dr2_gaps(rows))
    three = pd.concat([rows, rows.query("seed == 1").assign(seed=3, run_dir=lambda d: d["run_dir"] + "-3"),
                       rows.query("seed == 2").assign(seed=4, run_dir=lambda d: d["run_dir"] + "-4")], ignore_index=True)
    three.loc[(three["distraction"] == "clean") & (three["variant"] == "dr2"), "episode_return"] += 300.0
    text = gen.generalisation_reading(gen.generalisation_cells(three), gen.dr2_gaps(three))
    assert "excludes 0 under 1 of 2 conditions: clean (above)" in text  # gaps +320, +500, +320, +500
    mixed = pd.concat([_rows(), _rows(episodes=3).assign(run_dir=lambda d: d["run_dir"] + "-other")])
    with pytest.raises(ValueError, match="more than one setting"):
        gen.generalisation_cells(mixed)
    with pytest.raises(ValueError, match="need both variants"):
        gen.dr2_gaps(_rows().query("variant == 'base'"))


def _script():
    spec = importlib.util.spec_from_file_location("svea_generalisation", ROOT / "scripts" / "svea_generalisation.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_script_commands_grow_the_folder(tmp_path):
    script = _script()
    cmd = script.sweep_command(tmp_path, [1, 2], "small")
    assert cmd[cmd.index("--seeds") + 1] == "1,2" and cmd[cmd.index("--agents") + 1] == "svea"
    (tmp_path / "sweep.json").write_text(json.dumps({"seeds": [1, 2]}))
    cmd = script.sweep_command(tmp_path, [3], "small")  # a folder holding seeds 1-2 grows to 1-3
    assert cmd[cmd.index("--seeds") + 1] == "1,2,3"
    # one run that fits a sitting: the variant and the threads pass through to the sweep
    one = script.sweep_command(tmp_path / "one", [1], "small", "dr2", jobs=1, threads_per_job=2)
    assert [one[one.index(f"--{k}") + 1] for k in ("variants", "jobs", "threads-per-job")] == ["dr2", "1", "2"]
    ev = script.evaluate_command(tmp_path, 10)
    assert ev[ev.index("--distraction") + 1] == "clean,color_hard,video_easy_proxy,video_hard_proxy"
    assert set(script.CONDITIONS) <= set(gen.ALL)


def test_rows_in_memory_without_env_step_or_run_dir():
    rows = _rows().query("env_step == 40000").drop(columns=["env_step", "run_dir"])  # distracted_evaluation's rows
    cells = gen.generalisation_cells(rows)
    assert "env_step" not in cells and cells["seeds"].eq(2).all()
    assert gen.dr2_gaps(rows).set_index("distraction").loc["clean", "mean_gap"] == pytest.approx(110.0)
    assert "2 paired seeds, 10 episodes per cell" in gen.generalisation_reading(cells, gen.dr2_gaps(rows))


def test_one_seed_counts_no_agreement():
    rows = _rows().query("seed == 1")
    text = gen.generalisation_reading(gen.generalisation_cells(rows), gen.dr2_gaps(rows))
    assert "1 paired seed at 40,000 env steps" in text and "one seed: no comparison across seeds" in text
    assert "same side of its base" not in text and "(t [" not in text
    assert "cover different seeds" not in text
    unpaired = _rows().query("not (variant == 'dr2' and seed == 2)")  # seed 2's DR2 run still training
    text = gen.generalisation_reading(gen.generalisation_cells(unpaired), gen.dr2_gaps(unpaired))
    assert "1 paired seed" in text and "means cover different seeds (base 2, dr2 1)" in text
