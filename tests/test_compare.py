"""Issue 49: paired seed-level comparison, power, plans (dr2_lite.stats, dr2_lite.compare, dr2_lite.power,
dr2_lite.plans, dr2_lite.committed, `compare`, `power`)."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dr2_lite import committed, compare, plans, power, stats

CPU = "Test CPU (avx2)"
STEPS = [0, 4000, 8000, 12000]


def write_run(root, variant, seed, final, agent="sac", task="cartpole_swingup", cpu=CPU, threads=1, agent_args=None,
              finished=True, dr2_args=None, dr2_config=None):
    run = root / f"{agent}-{variant}" / task / f"seed{seed}"
    run.mkdir(parents=True)
    cfg = dict(agent=agent, task=task, variant=variant, seed=seed, budget="small", env_steps=STEPS[-1],
               eval_every=4000, eval_episodes=5, batch_size=128, agent_args=agent_args or {}, dr2_args=dr2_args or {},
               threads=threads)
    prov = {"cpu": cpu, "device": "cpu"}
    (run / "config.json").write_text(json.dumps({"config": cfg, "agent_config": {"bf16_convs": False},
                                                 "dr2_config": dr2_config, "provenance": prov}))
    (run / "status.json").write_text(json.dumps({"finished": finished, "provenance": prov}))
    returns = [1.0, final - 20, final - 10, final]  # last three: final - 20, final - 10, final
    head = "agent,variant,task,seed,env_step,episode_return,return_std,eval_episodes,budget"
    rows = [f"{agent},{variant},{task},{seed},{s},{r},0.0,5,small" for s, r in zip(STEPS, returns)]
    (run / "eval.csv").write_text("\n".join([head, *rows]) + "\n")
    return run


def grid(root, diffs, base_level=200.0, **kw):
    for seed, d in enumerate(diffs, start=1):
        write_run(root, "base", seed, base_level + 10 * seed, **kw)
        write_run(root, "dr2", seed, base_level + 10 * seed + d, **kw)


# --- the statistics, against hand computations ---------------------------------------------------------

def test_paired_interval_is_the_hand_computed_t_interval():
    # diffs -1.9, 74.2, 54.7: mean 42.3333, sd 39.52851 (by hand), t_{0.975, 2} = 4.302653
    c = stats.paired_comparison({1: 284.4, 2: 239.9, 3: 298.3}, {1: 282.5, 2: 314.1, 3: 353.0})
    assert c.seeds == (1, 2, 3) and c.n == 3
    assert c.mean == pytest.approx(42.33333, abs=1e-4) and c.sd == pytest.approx(39.52851, abs=1e-4)
    half = 4.302653 * 39.52851 / 3 ** 0.5
    assert (c.t_low, c.t_high) == (pytest.approx(42.33333 - half, abs=1e-3), pytest.approx(42.33333 + half, abs=1e-3))
    assert (c.ahead, c.behind, c.ties) == (2, 1, 0)
    assert min(c.diffs) <= c.boot_low <= c.boot_high <= max(c.diffs)  # a bootstrap cannot leave the seeds seen
    assert "no difference detected over 3 seeds" in c.verdict("DR2")
    assert "too narrow under 10 seeds" in c.line()


def test_a_clear_shift_is_above_zero_and_the_order_says_which_is_subtracted():
    base = {s: 100.0 + s for s in range(1, 11)}
    other = {s: 150.0 + s + (-1) ** s for s in range(1, 11)}
    c = stats.paired_comparison(base, other)
    assert c.mean == pytest.approx(50.0) and c.t_low > 0 and "above its base" in c.verdict()
    assert "too narrow" not in c.line()
    assert stats.paired_comparison(other, base).t_high < 0


def test_only_shared_seeds_are_paired_and_one_seed_is_refused():
    c = stats.paired_comparison({1: 1.0, 2: 2.0, 3: 3.0, 9: 0.0}, {1: 2.0, 2: 4.0, 3: 3.0, 7: 0.0})
    assert c.seeds == (1, 2, 3) and c.diffs == (1.0, 2.0, 0.0)
    assert stats.pair_by_seed({1: 0, 9: 0}, {1: 0, 7: 0}) == ([1], [7, 9])
    with pytest.raises(stats.PairingError, match="one seed"):
        stats.paired_comparison({1: 1.0, 2: 2.0}, {1: 3.0})
    with pytest.raises(stats.PairingError, match="share no seed"):
        stats.paired_comparison({1: 1.0}, {2: 3.0})
    with pytest.raises(ValueError, match="not finite"):
        stats.paired_comparison({1: 1.0, 2: float("nan")}, {1: 3.0, 2: 1.0})


@pytest.mark.parametrize("d, paired, n", [(1.0, True, 10), (0.5, True, 34), (0.8, True, 15),
                                          (1.0, False, 17), (0.5, False, 64), (0.8, False, 26)])
def test_seeds_needed_matches_the_published_tables(d, paired, n):
    # Cohen (1988) / G*Power, two-sided alpha 0.05, power 0.8; the scale of effect and sd does not matter
    assert stats.seeds_needed(40.0 * d, 40.0, paired=paired) == n


def test_power_is_the_noncentral_t_tail():
    assert stats.paired_power(1.0, 1.0, 10) == pytest.approx(0.8031, abs=1e-3)  # G*Power's "actual power"
    assert stats.paired_power(1.0, 1.0, 9) < 0.8 <= stats.paired_power(1.0, 1.0, 10)
    assert stats.two_sample_power(455.0, 51.0, 5) == 1.0  # far in the tail, where scipy's nct says NaN
    with pytest.raises(ValueError, match="sd must be"):
        stats.seeds_needed(1.0, 0.0)


def test_paper_power_table_from_table_2_and_3():
    table = power.paper_power_table()
    cart = table[(table["setting"] == "dmc100k") & (table["task"] == "cartpole_swingup")].iloc[0]
    # PlayVirtual 816 +- 36, DR2 804 +- 54: gap -12, pooled sd sqrt((36^2 + 54^2) / 2) = 45.891
    assert cart["gap"] == -12 and cart["pooled_sd"] == pytest.approx(45.891, abs=1e-3)
    assert cart["seeds_per_arm"] == stats.seeds_needed(12, 45.891, paired=False) > 100
    assert len(table) == 24 and set(table["base"]) == {"PlayVirtual", "SVEA"}
    assert (table["power_at_5"].between(0.05, 1.0)).all()


# --- run folders ---------------------------------------------------------------------------------------

def test_readings_fit_their_seeds(tmp_path):
    write_run(tmp_path / "one", "base", 1, 200.0)
    write_run(tmp_path / "one", "dr2", 1, 230.0)
    one = compare.reading(compare.compare(compare.run_scores(tmp_path / "one")))
    assert "+30.0 on seed 1" in one and "one seed: no comparison across seeds" in one
    assert "[" not in one.splitlines()[1]  # no interval on that line

    grid(tmp_path / "two", [10.0, 30.0])
    two = compare.compare(compare.run_scores(tmp_path / "two")).iloc[0]
    assert two["n"] == 2 and two["mean"] == pytest.approx(20.0)
    assert two["t_low"] < 0 < two["t_high"]  # t_{0.975, 1} = 12.7: two seeds fit almost anything

    rng = np.random.default_rng(0)
    grid(tmp_path / "ten", list(40.0 + rng.normal(0, 10, 10)))
    table = compare.compare(compare.run_scores(tmp_path / "ten"), effect=10.0)
    ten = compare.reading(table)
    assert "over 10 paired seeds" in ten and "above its base" in ten
    assert table.iloc[0]["seeds_needed"] == stats.seeds_needed(10.0, table.iloc[0]["sd"])


def test_last3_metric_and_unfinished_runs(tmp_path):
    grid(tmp_path, [10.0, 30.0])
    write_run(tmp_path, "base", 3, 500.0, finished=False)
    last3 = compare.run_scores(tmp_path, "last3")
    assert 3 not in set(last3["seed"])
    row = last3[(last3["variant"] == "base") & (last3["seed"] == 1)].iloc[0]
    assert row["score"] == pytest.approx(210.0 - 10.0)  # mean of final - 20, final - 10, final


def test_unpaired_seeds_are_named_and_left_out(tmp_path):
    grid(tmp_path, [10.0, 30.0])
    write_run(tmp_path, "dr2", 5, 999.0)
    table = compare.compare(compare.run_scores(tmp_path))
    assert table.iloc[0]["seeds"] == "1 2" and table.iloc[0]["unpaired"] == "5"
    assert "seed(s) 5" in compare.reading(table)


def test_a_family_with_overrides_is_compared_with_its_own_base(tmp_path):
    grid(tmp_path / "a", [10.0, 30.0])
    grid(tmp_path / "b", [100.0, 120.0], base_level=0.0, agent_args={"bf16_convs": True})
    table = compare.compare(compare.run_scores(tmp_path))
    pairs = dict(zip(table["other"], table["base"]))
    assert pairs == {"sac+dr2": "sac+base", "sac+dr2[bf16_convs=True]": "sac+base[bf16_convs=True]"}


def test_a_relative_beta_run_is_named_so_whether_asked_for_or_the_default(tmp_path):
    """The relative beta became the default after absolute-beta runs were committed (issue 55): a run at
    today's default must not share a method name with one from before, nor differ from one that asked."""
    relative = {"beta_mode": "relative", "rr_share": 0.03}
    for seed in (1, 2, 3):
        write_run(tmp_path / "old", "base", seed, 200.0)
    write_run(tmp_path / "old", "dr2", 1, 210.0, dr2_config={"beta_rr": 0.1})  # before beta_mode existed
    write_run(tmp_path / "new", "dr2", 2, 220.0, dr2_config={"beta_rr": 0.1, **relative})  # the default
    write_run(tmp_path / "asked", "dr2", 3, 230.0, dr2_args=relative, dr2_config={"beta_rr": 0.1, **relative})
    write_run(tmp_path / "abs", "dr2", 2, 240.0, dr2_config={"beta_mode": "absolute", "rr_share": 0.03})
    scores = compare.run_scores(tmp_path)
    method = {Path(d).relative_to(tmp_path).parts[0] + f"/{v}/{s}": m
              for d, v, s, m in scores[["run_dir", "variant", "seed", "method"]].itertuples(index=False)}
    named = "sac+dr2[beta_mode=relative,rr_share=0.03]"
    assert method == {"old/base/1": "sac+base", "old/base/2": "sac+base", "old/base/3": "sac+base",
                      "old/dr2/1": "sac+dr2", "new/dr2/2": named, "asked/dr2/3": named, "abs/dr2/2": "sac+dr2"}


def test_nothing_to_pair_is_one_message(tmp_path):
    write_run(tmp_path, "dr2", 1, 230.0)
    with pytest.raises(ValueError, match="no base run"):
        compare.compare(compare.run_scores(tmp_path))
    write_run(tmp_path, "base", 2, 230.0)
    with pytest.raises(ValueError, match="share no seed"):
        compare.compare(compare.run_scores(tmp_path))


def _plan(tmp_path, seeds):
    folder = tmp_path / "repo" / "data" / "results" / "demo_plan"
    folder.mkdir(parents=True)
    plan = {"name": "demo", "grid": {"agent": "sac", "variants": ["base", "dr2"], "task": "cartpole_swingup",
                                     "budget": "small", "seeds": seeds},
            "config": {"env_steps": STEPS[-1], "batch_size": 128, "bf16_convs": False, "device": "cpu", "threads": 1},
            "runs": ["data/results/demo_plan/runs"], "power": {"effect": 10.0, "power": 0.8}}
    (folder / "plan.json").write_text(json.dumps(plan))
    return folder


def test_a_plan_refuses_runs_that_differ_and_analyses_those_that_match(tmp_path):
    folder = _plan(tmp_path, [1, 2, 3])
    with pytest.raises(plans.PlanMismatch, match="no run to analyse"):
        plans.analyse_plan(folder / "plan.json")
    grid(folder / "runs", [10.0, 30.0])
    with pytest.raises(plans.PlanMismatch, match=r"sac\+base lacks seed\(s\) 3; sac\+dr2 lacks seed\(s\) 3"):
        plans.analyse_plan(folder / "plan.json")
    write_run(folder / "runs", "base", 3, 240.0)
    write_run(folder / "runs", "dr2", 3, 260.0, threads=2)
    with pytest.raises(plans.PlanMismatch, match=r"sac\+dr2 seed 3: threads is 2, the plan fixed 1"):
        plans.analyse_plan(folder / "plan.json")
    (folder / "runs" / "sac-dr2").rename(tmp_path / "aside")
    write_run(folder / "runs", "dr2", 1, 220.0, cpu="Another CPU")
    write_run(folder / "runs", "dr2", 2, 250.0)
    write_run(folder / "runs", "dr2", 3, 260.0)
    with pytest.raises(plans.PlanMismatch, match="seed 1's runs were on different CPU kinds"):
        plans.analyse_plan(folder / "plan.json")
    write_run(folder / "runs", "dr2", 4, 260.0)  # an extra seed, beside the CPU problem
    with pytest.raises(plans.PlanMismatch, match=r"runs outside the plan: sac\+dr2 seed 4"):
        plans.analyse_plan(folder / "plan.json")


def test_a_plan_that_misses_runs_named_with_their_settings_says_so(tmp_path):
    """Runs at today's default (the relative beta) are named ``sac+dr2[beta_mode=relative,rr_share=0.03]``: a
    plan listing ``dr2`` finds none of them, and the refusal names them and how to list them."""
    folder = _plan(tmp_path, [1])
    relative = {"beta_mode": "relative", "rr_share": 0.03}
    write_run(folder / "runs", "base", 1, 200.0)
    write_run(folder / "runs", "dr2", 1, 210.0, dr2_config={"beta_rr": 0.1, **relative})
    with pytest.raises(plans.PlanMismatch, match=r"sac\+dr2 lacks seed\(s\) 1 \(runs named "
                       r"sac\+dr2\[beta_mode=relative,rr_share=0.03\] are there: .*variants, e.g. "
                       r"'dr2\[beta_mode=relative,rr_share=0.03\]'\)"):
        plans.analyse_plan(folder / "plan.json")
    plan = json.loads((folder / "plan.json").read_text())
    plan["grid"]["variants"] = ["base", "dr2[beta_mode=relative,rr_share=0.03]"]
    (folder / "plan.json").write_text(json.dumps(plan))
    text = plans.analyse_plan(folder / "plan.json")  # named in full, the plan matches
    assert "sac+dr2[beta_mode=relative,rr_share=0.03] - sac+base: +10.0 on seed 1" in text


def test_a_matching_plan_writes_what_it_said(tmp_path):
    folder = _plan(tmp_path, [1, 2, 3])
    grid(folder / "runs", [10.0, 30.0, 20.0])
    text = plans.analyse_plan(folder / "plan.json", out=folder)
    assert "primary metric" in text and "secondary metric" in text and "sensitivity" in text
    assert "+20.0" in text and "over 3 paired seeds" in text
    assert {"analysis.csv", "paired.csv", "analysis.txt"} <= {p.name for p in folder.iterdir()}


# --- the commands --------------------------------------------------------------------------------------

def _cli(*args):
    return subprocess.run([sys.executable, "-m", "dr2_lite", *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def test_compare_and_power_commands(tmp_path):
    grid(tmp_path / "runs", [10.0, 30.0, 20.0])
    done = _cli("compare", tmp_path / "runs", "--effect", 10, "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    assert "over 3 paired seeds" in done.stdout and (tmp_path / "out" / "reading.txt").is_file()
    given = _cli("power", "--effect", 40, "--sd", 39.5)
    assert given.returncode == 0 and f"takes {stats.seeds_needed(40, 39.5)} paired seeds" in given.stdout
    spread = _cli("power", "--effect", 10, "--spread-from", tmp_path / "runs")
    assert spread.returncode == 0 and "measured over 3 paired seeds" in spread.stdout


@pytest.mark.parametrize("args, message", [
    (("compare",), "give run folders to compare"),
    (("power", "--effect", "-1", "--sd", "3"), "expected a finite number > 0"),
    (("power", "--effect", "1"), "power needs --effect and one of --sd or --spread-from"),
])
def test_bad_input_is_one_line(args, message, tmp_path):
    done = _cli(*args)
    assert done.returncode != 0 and message in done.stderr and "Traceback" not in done.stderr


def test_a_plan_mismatch_on_the_cli_is_one_line(tmp_path):
    folder = _plan(tmp_path, [1, 2, 3])
    grid(folder / "runs", [10.0, 30.0])
    done = _cli("compare", "--plan", folder / "plan.json")
    assert done.returncode == 1 and "lacks seed(s) 3" in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_the_readme_results_table_is_what_the_committed_runs_give():
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("results_table", root / "scripts" / "results_table.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.main(["--check"]) == 0, "README.md's results table is stale: python scripts/results_table.py"


def test_committed_folders_expand_globs_and_a_pattern_matching_nothing_is_an_error(tmp_path):
    write_run(tmp_path / "runs" / "cpu-a", "base", 1, 100.0, agent="drm")
    write_run(tmp_path / "runs" / "cpu-b", "dr2", 1, 130.0, agent="drm")
    write_run(tmp_path / "runs" / "cpu-b", "base", 1, 50.0, agent="plastic", task="RoadRunner")
    found = committed.committed_folders(tmp_path, ("runs/*/drm-*",))
    assert [p.relative_to(tmp_path).as_posix() for p in found] == ["runs/cpu-a/drm-base", "runs/cpu-b/drm-dr2"]
    (row,) = compare.compare(compare.run_scores(found)).itertuples(index=False)
    assert (row.agent, row.n, row.mean) == ("drm", 1, pytest.approx(30.0))  # paired across the two folders
    with pytest.raises(FileNotFoundError, match="runs/\\*/svea-\\*"):
        committed.committed_folders(tmp_path, ("runs/*/drm-*", "runs/*/svea-*"))


def test_with_results_table_replaces_only_the_block():
    text = f"head\n{committed.TABLE_BEGIN}\nold\n{committed.TABLE_END}\ntail\n"
    assert committed.with_results_table(text, "| new |") == f"head\n{committed.TABLE_BEGIN}\n| new |\n{committed.TABLE_END}\ntail\n"
    with pytest.raises(ValueError, match="markers"):
        committed.with_results_table("no markers", "| new |")


def test_report_and_summarize_state_the_paired_comparison(tmp_path):
    from dr2_lite.experiments import paired_reading
    from dr2_lite.report import write_report

    grid(tmp_path / "runs", [10.0, 30.0])
    text = write_report(tmp_path / "runs", tmp_path / "report", reps=50).read_text()
    assert "## DR2 against its base, seed by seed" in text and "over 2 paired seeds" in text
    assert (tmp_path / "report" / "paired.csv").is_file()
    assert "+20.0" in paired_reading(tmp_path / "runs")
    write_run(tmp_path / "solo", "base", 1, 100.0)
    assert paired_reading(tmp_path / "solo").startswith("No DR2-vs-base comparison")


def test_the_preregistered_row_shows_no_number_until_the_runs_match_the_plan(tmp_path):
    folder = _plan(tmp_path, [1, 2, 3])
    row = committed.preregistered_row(folder / "plan.json")
    assert "0 of 3 pairs in" in row and "[" not in row
    grid(folder / "runs", [10.0, 30.0])
    row = committed.preregistered_row(folder / "plan.json")
    assert "2 of 3 pairs in" in row and "+20" not in row and "analysed once all are in" in row
    write_run(folder / "runs", "base", 3, 240.0)
    write_run(folder / "runs", "dr2", 3, 260.0)
    row = committed.preregistered_row(folder / "plan.json")
    # differences 10, 30, 20: mean 20, sd 10, t(0.975, 2) = 4.303 -> 20 +- 24.8
    assert "| 3 (all, as planned) | +20 [-4.84, +44.8]: no difference detected" in row
    write_run(folder / "runs", "dr2", 4, 260.0)  # a run outside the plan: back to no number
    assert "3 of 3 pairs in" in committed.preregistered_row(folder / "plan.json")


def test_pooled_hns_counts_only_the_games_that_add_a_pair(tmp_path, monkeypatch):
    write_run(tmp_path / "runs", "base", 1, 500.0, agent="plastic", task="Frostbite")
    write_run(tmp_path / "runs", "dr2", 1, 100.0, agent="plastic", task="Frostbite")
    write_run(tmp_path / "runs", "base", 2, 400.0, agent="plastic", task="Frostbite")  # no DR2 arm on seed 2
    write_run(tmp_path / "runs", "base", 1, 0.0, agent="plastic", task="KungFuMaster")  # base only: no pair
    pooled = committed.pooled_hns(compare.run_scores([tmp_path / "runs"]))
    assert set(pooled["task"]) == {committed.POOLED_TASK}
    assert sorted(pooled["seed"]) == ["Frostbite:1", "Frostbite:1", "Frostbite:2", "KungFuMaster:1"]
    monkeypatch.setattr(committed, "COMMITTED", (("toy", ("runs",), "hns"),))
    row = committed.committed_comparisons(tmp_path).iloc[0]
    assert (row["n"], row["seeds"], row["task"]) == (1, "Frostbite:1", "1 game (HNS)")


def test_each_pooled_comparison_names_the_games_of_its_own_pairs(tmp_path, monkeypatch):
    for game in ("Frostbite", "RoadRunner"):
        write_run(tmp_path / "runs", "base", 1, 500.0, agent="drq_eps", task=game)
        write_run(tmp_path / "runs", "dr2", 1, 600.0, agent="drq_eps", task=game)
    write_run(tmp_path / "other", "dr2", 1, 550.0, agent="drq_eps", task="Frostbite", dr2_args={"beta_rr": 0.01})
    monkeypatch.setattr(committed, "COMMITTED", (("toy", ("runs", "other"), "hns"),))
    rows = committed.committed_comparisons(tmp_path).set_index("other")["task"]
    assert rows.to_dict() == {"drq_eps+dr2": "2 games (HNS)", "drq_eps+dr2[beta_rr=0.01]": "1 game (HNS)"}
