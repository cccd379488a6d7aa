"""dr2_lite.report on a hand-written runs tree with a missing seed and an unfinished run."""
import argparse
import json

import pandas as pd
import pytest

from dr2_lite import report

COLS = "agent,variant,task,seed,env_step,episode_return,return_std,eval_episodes,budget"


def write_run(path, agent, variant, task, seed, returns, env_steps=20000, finished=True):
    path.mkdir(parents=True)
    cfg = dict(agent=agent, task=task, variant=variant, seed=seed, budget="small", env_steps=env_steps)
    (path / "config.json").write_text(json.dumps({"config": cfg}))
    rows = [f"{agent},{variant},{task},{seed},{step},{ret},0.0,2,small" for step, ret in returns]
    (path / "eval.csv").write_text("\n".join([COLS, *rows]) + "\n")
    if finished:
        (path / "status.json").write_text(json.dumps({"finished": True, "env_steps": env_steps}))


@pytest.fixture
def runs(tmp_path):
    root = tmp_path / "runs"
    for variant in ("base", "dr2"):
        for task in ("finger_spin", "cartpole_swingup"):
            for seed in (1, 2, 3):
                if (variant, task, seed) == ("dr2", "cartpole_swingup", 3):
                    continue  # the missing seed
                final = 100.0 * seed + (50 if variant == "dr2" else 0)
                write_run(root / f"playvirtual-{variant}/{task}/seed{seed}", "playvirtual", variant, task, seed,
                          [(0, 1.0), (10000, final / 2), (20000, final)])
    write_run(root / "sac-base/finger_spin/seed1", "sac", "base", "finger_spin", 1, [(0, 2.0), (10000, 40.0)],
              finished=False)
    return root


def test_report_on_partial_tree(runs, tmp_path):
    out = tmp_path / "report"
    path = report.write_report(runs, out, reps=50, seed=0)
    assert path == out / "report.md"
    text = path.read_text()
    for png in ("paper_vs_here.png", "aggregates_small.png", "profiles_small.png", "learning_curves_finger_spin.png",
                "learning_curves_cartpole_swingup.png"):
        assert (out / png).stat().st_size > 0, png
        assert f"({png})" in text
    assert "playvirtual+dr2 on cartpole_swingup (budget small): 2 of 3 seeds; missing seed(s) 3." in text
    assert "sac+base never ran cartpole_swingup (budget small)." in text
    assert ("sac-base/finger_spin/seed1: unfinished (no status.json); last evaluation at 10,000 of 20,000 "
            "planned env steps.") in text
    assert "ours at 20,000 env steps vs paper at 100,000" in text
    assert "sac+base: no counterpart in the paper" in text
    assert "playvirtual+dr2 is the paper's DR2" in text
    # seeds 1 2 3 on finger_spin -> 250 ± 100 for dr2 (final returns 150, 250, 350)
    assert "250.0 ± 100.0 at 20,000 env steps (small, 3 seeds)" in text

    agg = pd.read_csv(out / "aggregates.csv")
    assert set(agg["method"]) == {"playvirtual+base", "playvirtual+dr2"}  # sac: 1 unfinished seed, left out
    dr2 = agg[(agg.method == "playvirtual+dr2")].set_index("metric")
    assert dr2.loc["Mean", "runs"] == 2  # the seeds present on both tasks
    # finished dr2 seeds 1, 2 on both tasks: returns 150, 250 -> normalised .15, .25; mean .2
    assert dr2.loc["Mean", "value"] == pytest.approx(0.2)
    assert dr2.loc["Optimality Gap", "value"] == pytest.approx(0.8)
    final = pd.read_csv(out / "final_scores.csv")
    assert len(final) == 5  # 4 playvirtual rows + the unfinished sac run


def test_report_empty_tree(tmp_path):
    with pytest.raises(FileNotFoundError, match="no run folder"):
        report.write_report(tmp_path, tmp_path / "out")


def test_cli_hooks(runs, tmp_path, capsys):
    parser = argparse.ArgumentParser()
    report.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["report", str(runs), "--out", str(tmp_path / "r"), "--reps", "20"])
    assert args.command == "report" and args.runs == str(runs)
    assert report.main(args) == 0
    assert (tmp_path / "r" / "report.md").exists() and "report.md" in capsys.readouterr().out


def test_aggregates_never_average_runs_at_different_env_steps(runs, tmp_path):
    # A finished run of 10,000 env steps (run with --env-steps 10000) beside the 20,000 ones.
    write_run(runs / "playvirtual-base/finger_spin/seed4", "playvirtual", "base", "finger_spin", 4,
              [(0, 1.0), (10000, 900.0)], env_steps=10000)
    text = report.write_report(runs, tmp_path / "r", reps=20, seed=0).read_text()
    agg = pd.read_csv(tmp_path / "r" / "aggregates.csv")
    assert set(agg["env_steps"].astype(str)) == {"20000"}  # the 10k run is in no aggregate
    base = agg[(agg.method == "playvirtual+base")].set_index("metric")
    assert base.loc["Mean", "runs"] == 3 and base.loc["Mean", "value"] == pytest.approx(0.2)
    assert "Runs of budget small end at 10,000 and 20,000 env steps; aggregated separately." in text
    assert "Budget small at 10,000 env steps: no method has >= 2 finished seeds on every task" in text


@pytest.mark.parametrize("reps", [0, -5])
def test_report_needs_at_least_one_bootstrap_replicate(runs, tmp_path, reps):
    with pytest.raises(ValueError, match=f"--reps must be at least 1, got {reps}") as err:
        report.write_report(runs, tmp_path / "r", reps=reps)
    assert "\n" not in str(err.value) and not (tmp_path / "r").exists()
