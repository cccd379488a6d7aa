"""dr2_lite.results on run folders written by hand: loading, final scores, formatting, paper match."""
import json
import math

import pandas as pd
import pytest

from dr2_lite import paper, results, stats, tables

COLS = "agent,variant,task,seed,env_step,episode_return,return_std,eval_episodes,budget"


def write_run(path, agent="sac", variant="base", task="cartpole_swingup", seed=1, budget="small",
              returns=((0, 1.0), (1000, 2.0)), env_steps=1000, finished=True, drop=()):
    """A run folder as loop.py leaves it: config.json, eval.csv, and status.json once finished."""
    path.mkdir(parents=True)
    cfg = dict(agent=agent, task=task, variant=variant, seed=seed, budget=budget, env_steps=env_steps)
    (path / "config.json").write_text(json.dumps({"dr2_lite": "0.1.0", "config": cfg}))
    cols = [c for c in COLS.split(",") if c not in drop]
    lines = [",".join(cols)]
    for step, ret in returns:
        row = dict(agent=agent, variant=variant, task=task, seed=seed, env_step=step, episode_return=ret,
                   return_std=0.0, eval_episodes=2, budget=budget)
        lines.append(",".join(str(row[c]) for c in cols))
    (path / "eval.csv").write_text("\n".join(lines) + "\n")
    if finished:
        (path / "status.json").write_text(json.dumps({"finished": True, "env_steps": env_steps}))
    return path


@pytest.fixture
def tree(tmp_path):
    root = tmp_path / "runs"
    write_run(root / "sac-base/cartpole_swingup/seed1", seed=1, returns=((0, 1.0), (1000, 100.0)))
    write_run(root / "sac-base/cartpole_swingup/seed2", seed=2, returns=((0, 3.0), (1000, 200.0)))
    write_run(root / "sac-dr2/cartpole_swingup/seed1", variant="dr2", returns=((0, 5.0), (1000, 50.0)))
    write_run(root / "sac-dr2/cartpole_swingup/seed2", variant="dr2", seed=2, returns=((0, 7.0),),
              finished=False)
    return root


def test_load_results_tree_folder_and_list(tree):
    df = results.load_results(tree)
    assert list(df.columns[:7]) == ["agent", "variant", "task", "seed", "env_step", "episode_return", "budget"]
    assert len(df) == 7 and {"finished", "target_env_steps", "run_dir"} <= set(df.columns)
    assert df.groupby("run_dir")["finished"].first().sum() == 3
    one = results.load_results(tree / "sac-base/cartpole_swingup/seed2")
    assert one["episode_return"].tolist() == [3.0, 200.0]
    both = results.load_results([tree, tree / "sac-base/cartpole_swingup/seed2"])  # no run counted twice
    assert len(both) == 7


def test_load_results_fills_identity_from_config(tmp_path):
    write_run(tmp_path / "r", agent="curl", variant="dr2", drop=("variant", "budget"))
    df = results.load_results(tmp_path)
    assert df["variant"].tolist() == ["dr2", "dr2"] and df["budget"].tolist() == ["small", "small"]


def test_nothing_found(tmp_path):
    with pytest.raises(FileNotFoundError, match="no run folder"):
        results.load_results(tmp_path)
    write_run(tmp_path / "started", returns=(), finished=False)
    runs = results.list_runs(tmp_path)
    assert runs["evals"].tolist() == [0] and runs["finished"].tolist() == [False]
    with pytest.raises(FileNotFoundError, match="no evaluation yet"):
        results.load_results(tmp_path)


def test_final_score_table_values(tree):
    table = tables.final_score_table(results.load_results(tree))
    assert table[["variant", "env_step", "seeds"]].values.tolist() == [["base", 1000, 2], ["dr2", 0, 1],
                                                                     ["dr2", 1000, 1]]
    base = table.iloc[0]
    assert base["mean"] == 150.0 and base["std"] == pytest.approx(math.sqrt(5000))
    assert base["seed_list"] == "1,2" and base["finished"] == 2 and base["budget"] == "small"
    assert base["runs"] == 2

    dr2_short = table.iloc[1]  # the unfinished seed stays in its own row at its own env step
    assert dr2_short["mean"] == 7.0 and math.isnan(dr2_short["std"]) and dr2_short["finished"] == 0
    at0 = tables.final_score_table(results.load_results(tree), step=0)
    assert at0["mean"].tolist() == [2.0, 6.0] and at0["std"].tolist() == pytest.approx([math.sqrt(2)] * 2)
    with pytest.raises(ValueError, match="no evaluation at env_step 5"):
        tables.final_score_table(results.load_results(tree), step=5)


def test_format_score_table(tree):
    table = tables.final_score_table(results.load_results(tree))
    wide = tables.format_score_table(table)
    assert list(wide.columns) == ["sac+base", "sac+dr2"] and list(wide.index) == ["cartpole_swingup"]
    assert wide.loc["cartpole_swingup", "sac+base"] == "150±71"
    assert wide.loc["cartpole_swingup", "sac+dr2"] == "50 (1 seed)"  # the furthest of its two rows
    short = table[~((table.variant == "dr2") & (table.env_step == 1000))]
    mixed = tables.format_score_table(short, digits=1)
    assert mixed.loc["cartpole_swingup", "sac+base"] == "150.0±70.7 @ 1,000 env steps"
    assert mixed.loc["cartpole_swingup", "sac+dr2"] == "7.0 (1 seed) @ 0 env steps"


def test_atari_rows_get_hns(tmp_path):
    t = paper.paper_table("atari100k")
    human, random = (t[(t.game == "Alien") & (t.method == m)].score.iloc[0] for m in ("Human", "Random"))
    write_run(tmp_path / "s1", agent="atari", task="Alien", returns=((0, random),))
    write_run(tmp_path / "s2", agent="atari", task="Alien", seed=2, returns=((0, human),))
    table = tables.final_score_table(results.load_results(tmp_path))
    assert table["hns_mean"].iloc[0] == pytest.approx(0.5)
    assert table["hns_std"].iloc[0] == pytest.approx(math.sqrt(0.5))
    assert tables.format_score_table(table, value="hns", digits=2).iloc[0, 0] == "0.50±0.71"


def test_compare_with_paper(tmp_path):
    write_run(tmp_path / "pv", agent="playvirtual", variant="dr2", task="finger_spin",
              returns=((20000, 600.0),), env_steps=20000)
    write_run(tmp_path / "sac", task="finger_spin", returns=((20000, 300.0),), env_steps=20000)
    comp = tables.compare_with_paper(tables.final_score_table(results.load_results(tmp_path)))
    cell = paper.paper_table("dmc").query("benchmark == 'dmc100k' and task == 'finger_spin' and method == 'DR2'")
    assert comp["source"].tolist() == ["here", "paper"] and set(comp["method"]) == {"DR2"}
    here, ref = comp.iloc[0], comp.iloc[1]
    assert (here["mean"], here["env_step"]) == (600.0, 20000)
    assert (ref["mean"], ref["std"], ref["env_step"]) == (cell["mean"].iloc[0], cell["std"].iloc[0], 100000)
    assert tables.paper_counterpart("sac", "dr2") is None
    assert tables.paper_counterpart("playvirtual", "base") == "PlayVirtual"


def test_one_loader_reads_evaluations_or_training_episodes(tree):
    assert len(results.load_results(tree)) == 7
    assert results.load_run(tree / "sac-base/cartpole_swingup/seed1")["episode_return"].tolist() == [1.0, 100.0]
    run = tree / "sac-base/cartpole_swingup/seed1"
    pd.DataFrame({"env_step": [1000, 2000], "episode_return": [3.0, 4.0], "updates": [10, 20]}).to_csv(
        run / "train.csv", index=False)
    train = results.load_results(tree, kind="train")  # the one run with a train.csv; identity from config.json
    assert train[["agent", "variant", "seed", "env_step"]].values.tolist() == [["sac", "base", 1, 1000],
                                                                              ["sac", "base", 1, 2000]]
    assert train["run_dir"].nunique() == 1 and "target_env_steps" in train
    with pytest.raises(ValueError, match="unknown log kind 'evals'; choose one of eval, train"):
        results.load_results(tree, kind="evals")
    with pytest.warns(DeprecationWarning, match="load_results"):  # the old name still answers, the same rows
        pd.testing.assert_frame_equal(results.load_runs(tree), results.load_results(tree))


def test_repeated_seed_counts_as_runs(tmp_path):
    write_run(tmp_path / "a", returns=((10, 4.0),))
    write_run(tmp_path / "b", returns=((10, 6.0),))  # same identity, another folder
    row = tables.final_score_table(results.load_results(tmp_path)).iloc[0]
    assert (row["seeds"], row["runs"], row["mean"]) == (1, 2, 5.0)


def test_run_wall_time_adds_episodes_and_the_first_evaluation(tmp_path):
    run = write_run(tmp_path / "run", returns=((0, 1.0), (1000, 2.0), (2000, 3.0)))
    evals = pd.read_csv(run / "eval.csv").assign(eval_s=[4.0, 6.0, 10.0])
    evals.to_csv(run / "eval.csv", index=False)
    pd.DataFrame({"env_step": [1000, 2000], "updates": [100, 125], "wall_s": [30.0, 66.0]}).to_csv(
        run / "train.csv", index=False)
    t = results.run_wall_time(run)
    # episodes 30 + 66 s already hold the evaluations at 1000 and 2000; the one at step 0 comes before them
    assert (t["total_s"], t["eval_s"], t["updates"], t["env_steps"]) == (100.0, 20.0, 225, 2000)
    assert t["eval_fraction"] == pytest.approx(0.2)
    first = results.run_wall_time(run, upto_env_step=1500)  # the first episode and the evaluations it holds
    assert (first["total_s"], first["eval_s"], first["env_steps"]) == (34.0, 10.0, 1000)
    with pytest.raises(ValueError, match="no training episode up to env step 500"):
        results.run_wall_time(run, upto_env_step=500)
    evals.drop(columns="eval_s").to_csv(run / "eval.csv", index=False)  # a run from before eval_s
    old = results.run_wall_time(run)
    assert old["total_s"] == 96.0 and math.isnan(old["eval_fraction"])


def test_eval_share_script_cuts_runs_where_all_have_reached(tmp_path, capsys):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("eval_share", Path(results.__file__).parents[1] / "benchmarks"
                                                  / "eval_share.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    runs = []
    for name, steps in (("done", (1000, 2000)), ("half", (1000,))):
        run = write_run(tmp_path / name, returns=tuple((s, float(s)) for s in (0, *steps)))
        pd.read_csv(run / "eval.csv").assign(eval_s=4.0).to_csv(run / "eval.csv", index=False)
        pd.DataFrame({"env_step": list(steps), "updates": 100, "wall_s": 36.0}).to_csv(run / "train.csv", index=False)
        runs.append(str(run))
    rows = script.eval_shares(runs)  # the unfinished run has reached env step 1000 only
    assert [(r["upto_env_step"], r["evaluations"], r["total_s"], r["eval_fraction"], r["eval_return"])
            for r in rows] == [(1000, 2, 40.0, 0.2, 1000.0)] * 2
    assert script.main([runs[0], "--upto", "2000", "--json", str(tmp_path / "s.json")]) == 0
    assert "evaluation 12 s = 15.8 %" in capsys.readouterr().out
    assert json.loads((tmp_path / "s.json").read_text())[0]["evaluations"] == 3


def test_an_empty_eval_csv_is_no_evaluation_yet_and_a_corrupt_one_is_named(tree):
    # A run stopped before its first row leaves a 0-byte eval.csv: every reader lists it as unfinished
    # with no evaluation, and the others' results load as before.
    empty = write_run(tree / "sac-base/cartpole_swingup/seed3", seed=3, finished=False)
    (empty / "eval.csv").write_text("")
    runs = results.list_runs(tree).set_index("seed")
    assert len(runs) == 5 and runs.loc[3, "evals"] == 0 and not runs.loc[3, "finished"]
    assert len(results.load_results(tree)) == 7
    assert results.load_run(empty).empty
    (empty / "eval.csv").write_text('agent,env_step\nsac,0\n"sac,1,2\n')  # an unclosed quote: corrupt
    for reader in (results.list_runs, results.load_results):
        with pytest.raises(ValueError, match="seed3/eval.csv is not a readable CSV") as err:
            reader(tree)
        assert "\n" not in str(err.value)


def test_collect_runs_leaves_out_a_run_whose_status_json_is_empty(tree, tmp_path, capsys):
    from dr2_lite.experiments import collect_runs

    (tree / "sac-base/cartpole_swingup/seed2/status.json").write_text("")  # torn by a crash: unfinished
    copied = collect_runs(tree, tmp_path / "copy")
    assert sorted(p.relative_to(tmp_path / "copy").as_posix() for p in copied) == [
        "sac-base/cartpole_swingup/seed1", "sac-dr2/cartpole_swingup/seed1"]
    assert "seed2: not finished; not collected" in capsys.readouterr().err


def test_collect_runs_onto_its_own_folder_copies_nothing(tree):
    from dr2_lite.experiments import collect_runs

    before = {p: p.stat().st_mtime_ns for p in tree.rglob("*") if p.is_file()}
    copied = collect_runs(tree, tree)  # committed copies read again in place (shutil would refuse to copy)
    assert sorted(p.relative_to(tree).as_posix() for p in copied) == [
        "sac-base/cartpole_swingup/seed1", "sac-base/cartpole_swingup/seed2", "sac-dr2/cartpole_swingup/seed1"]
    assert {p: p.stat().st_mtime_ns for p in tree.rglob("*") if p.is_file()} == before


def test_final_scores_never_averages_runs_that_stopped_at_different_steps(tmp_path, capsys):
    from dr2_lite.experiments import final_scores

    write_run(tmp_path / "sac-base/cartpole_swingup/seed1", seed=1, returns=((0, 1.0), (16000, 100.0)))
    write_run(tmp_path / "sac-base/cartpole_swingup/seed2", seed=2, returns=((0, 1.0), (40000, 300.0)))
    write_run(tmp_path / "sac-dr2/cartpole_swingup/seed1", variant="dr2", returns=((0, 1.0), (40000, 50.0)))
    table = final_scores(results.load_results(tmp_path))
    assert table[["variant", "env_step", "seeds", "mean"]].values.tolist() == [
        ["base", 16000, 1, 100.0], ["base", 40000, 1, 300.0], ["dr2", 40000, 1, 50.0]]
    assert capsys.readouterr().err.splitlines() == [
        "note: sac+base on cartpole_swingup: runs end at 16000 and 40000 env steps; shown as separate rows, "
        "not averaged"]


def test_write_atomic_replaces_whole_or_keeps_the_old_file(tmp_path):
    path = tmp_path / "x.json"
    results.write_json_atomic(path, {"a": 1})
    assert json.loads(path.read_text()) == {"a": 1}

    def half_then_fail(tmp):
        tmp.write_text('{"a": ')
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        results.write_atomic(path, half_then_fail)
    assert json.loads(path.read_text()) == {"a": 1}  # the old file, untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]  # no temporary file left
    assert results.write_atomic(path, lambda tmp: tmp.write_text("{}") and "returned") == "returned"
    assert path.read_text() == "{}"


def test_csv_log_rewrite_goes_through_write_atomic(tmp_path, monkeypatch):
    log = results.CsvLog(tmp_path / "eval.csv")
    log.append({"a": 1})
    seen = []
    real = results.write_atomic
    monkeypatch.setattr(results, "write_atomic", lambda path, write: seen.append(path) or real(path, write))
    log.append({"a": 2, "b": 3})  # a new column rewrites the file
    assert seen == [tmp_path / "eval.csv"]
    assert [r["b"] for r in log.rows()] == ["", "3"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval.csv"]


def test_score_gap_is_the_difference_with_two_standard_errors_of_independent_means():
    base = dict(score=100.0, score_std=30.0, eval_episodes=9)    # SE 10
    other = pd.Series(dict(score=150.0, score_std=40.0, eval_episodes=16))  # SE 10
    gap, two_se = stats.score_gap(base, other)
    assert gap == 50.0
    assert two_se == pytest.approx(2 * math.sqrt(10.0 ** 2 + 10.0 ** 2))
    assert stats.score_gap(other, base)[0] == -50.0  # the order says which run is subtracted


def test_rr_share_by_block_is_beta_times_the_ratio_of_block_mean_losses(tmp_path):
    run = write_run(tmp_path / "drq_eps-dr2/Alien/seed1", agent="drq_eps", variant="dr2", task="Alien")
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "dr2_config": {"beta_rr": 0.5}}))
    pd.DataFrame({"env_step": [100, 900, 1100, 1500], "rr_loss": [2.0, 4.0, 10.0, 30.0],
                  "rl_loss": [1.0, 1.0, 5.0, 5.0]}).to_csv(run / "train.csv", index=False)
    beta, share = results.rr_share_by_block(run, block=1000)
    assert beta == 0.5
    assert list(share.index) == [0, 1]
    assert share.tolist() == pytest.approx([0.5 * 3.0 / 1.0, 0.5 * 20.0 / 5.0])
    read = pd.read_csv(run / "train.csv")  # a log the caller read already is used as given, not re-read
    assert results.rr_share_by_block(run, 1000, train=read.assign(rr_loss=1.0))[1].tolist() == pytest.approx([0.5, 0.1])


def test_rr_share_by_block_weights_each_row_by_its_logged_beta_under_the_relative_beta(tmp_path):
    run = write_run(tmp_path / "drq_eps-dr2/Alien/seed1", agent="drq_eps", variant="dr2", task="Alien")
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "dr2_config": {"beta_rr": 0.1, "beta_mode": "relative"}}))
    pd.DataFrame({"env_step": [100, 900, 1100, 1500], "rr_loss": [2.0, 4.0, 10.0, 30.0],
                  "rl_loss": [1.0, 1.0, 5.0, 5.0], "beta_rr": [0.1, 0.01, 0.02, 0.04]}).to_csv(run / "train.csv", index=False)
    beta, share = results.rr_share_by_block(run, block=1000)
    assert beta == pytest.approx(0.03)  # the median logged weight, not the config's first-update 0.1
    assert share.tolist() == pytest.approx([(0.2 + 0.04) / 2 / 1.0, (0.2 + 1.2) / 2 / 5.0])
    with pytest.raises(ValueError, match="beta_mode='relative'.*no beta_rr column"):
        results.rr_share_by_block(run, 1000, train=pd.read_csv(run / "train.csv").drop(columns="beta_rr"))


def test_rr_share_by_block_is_none_for_a_base_run(tmp_path):
    run = write_run(tmp_path / "drq_eps-base/Alien/seed1", agent="drq_eps", task="Alien")
    pd.DataFrame({"env_step": [100], "rl_loss": [1.0]}).to_csv(run / "train.csv", index=False)
    assert results.rr_share_by_block(run, block=1000) is None


def test_grad_share_reads_the_rows_with_updates_and_rounds_to_one_figure(tmp_path):
    run = write_run(tmp_path / "sac-dr2/cartpole_swingup/seed1", variant="dr2")
    pd.DataFrame({"env_step": [1000, 2000, 3000, 4000, 5000],
                  "grad_rr_share": [float("nan"), 0.02, 0.05, 0.04, 0.5],  # the first episode had no update
                  "grad_cos": [float("nan"), -0.1, 0.1, 0.2, 0.3],
                  "beta_rr": [float("nan"), 0.1, 0.1, 0.1, 0.1]}).to_csv(run / "train.csv", index=False)
    s = results.grad_share(run)
    assert s["rows"] == 4 and s["median"] == pytest.approx(0.045) and s["cos_median"] == pytest.approx(0.15)
    assert s["q25"] == pytest.approx(0.035) and s["beta_median"] == 0.1
    assert results.one_significant_figure(s["median"]) == 0.04
    assert results.one_significant_figure(1.6) == 2.0 and results.one_significant_figure(0.000149) == 0.0001
    with pytest.raises(ValueError, match="finite and positive"):
        results.one_significant_figure(0.0)
    pd.DataFrame({"env_step": [1000], "rl_loss": [1.0]}).to_csv(run / "train.csv", index=False)
    assert results.grad_share(run) is None  # a base run logs no share


def test_rr_saturation_reads_the_updated_rows_in_parts_of_the_agent_steps(tmp_path):
    run = write_run(tmp_path / "plastic-dr2/Frostbite/seed1", variant="dr2")
    # agent steps 0..9 in 5 parts of 2 steps; the first row had no update, so its 0.5 is not read
    pd.DataFrame({"agent_step": list(range(10)), "updates": [0] + [1] * 9,
                  "rr_mean_abs_offdiag": [0.5, 0.6, 0.7, 0.8, 0.995, 0.999, 1.0, 0.2, 0.3, 0.4]}).to_csv(
        run / "train.csv", index=False)
    parts = results.rr_saturation(run)
    assert parts["first"].tolist() == [1, 2, 4, 6, 8]
    assert parts["median"].tolist() == pytest.approx([0.6, 0.75, 0.997, 0.6, 0.35])
    assert parts["saturated"].tolist() == [False, False, True, False, False]
    assert results.rr_saturation(run, parts=2)["median"].tolist() == pytest.approx([0.75, 0.4])
    pd.DataFrame({"agent_step": [5], "updates": [1], "rl_loss": [1.0]}).to_csv(run / "train.csv", index=False)
    assert results.rr_saturation(run) is None  # a base run logs no RR loss
