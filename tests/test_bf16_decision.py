"""scripts/bf16_decision.py (issue 27): the verdict follows the numbers, and one CPU kind only is pooled."""
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parents[1] / "scripts" / "bf16_decision.py"
spec = importlib.util.spec_from_file_location("bf16_decision", SCRIPT)
bf16 = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bf16)

CPU = "Test CPU (avx2, avx512f, avx512_bf16)"
STEPS = [0, 4000, 8000, 12000]


def write_run(out, precision, variant, seed, returns, rr_loss=1.0, cpu=CPU):
    run = out / precision / f"sac-{variant}" / "cartpole_swingup" / f"seed{seed}"
    run.mkdir(parents=True)
    cfg = dict(agent="sac", task="cartpole_swingup", variant=variant, seed=seed, budget="small", env_steps=STEPS[-1])
    prov = {"cpu": cpu}
    (run / "config.json").write_text(json.dumps({"config": cfg, "provenance": prov}))
    (run / "status.json").write_text(json.dumps({"finished": True, "env_steps": STEPS[-1], "provenance": prov}))
    head = "agent,variant,task,seed,env_step,episode_return,return_std,eval_episodes,budget"
    rows = [f"sac,{variant},cartpole_swingup,{seed},{s},{r},0.0,5,small" for s, r in zip(STEPS, returns)]
    (run / "eval.csv").write_text("\n".join([head, *rows]) + "\n")
    head = "agent,variant,task,seed,env_step,episode_return,budget,rr_loss,meta_grad_norm,mask_min,mask_mean,mask_max"
    rows = [f"sac,{variant},cartpole_swingup,{seed},{s},1.0,small,{rr_loss},0.1,0.4,0.5,0.6" for s in STEPS[1:]]
    (run / "train.csv").write_text("\n".join([head, *rows]) + "\n")


def grid(out, seeds, bf16_shift=0.0, rr_shift=0.0, cpu=CPU):
    rng = np.random.default_rng(0)
    for seed in seeds:
        for variant in ("base", "dr2"):
            curve = np.array([10.0, 100.0, 200.0, 300.0]) + 30 * seed  # seeds differ; pairs share the level
            write_run(out, "fp32", variant, seed, curve + rng.normal(0, 5, 4), cpu=cpu)
            write_run(out, "bf16", variant, seed, curve + bf16_shift + rng.normal(0, 5, 4), 1.0 + rr_shift, cpu=cpu)


def test_equal_precisions_give_no_difference(tmp_path):
    grid(tmp_path / "runs", [1, 2, 3])
    text = bf16.collect(tmp_path / "runs", tmp_path / "dest")
    assert "no difference seen" in text and CPU in text
    assert {"final.csv", "paired.csv", "curves.png", "reading.txt"} <= {p.name for p in (tmp_path / "dest").iterdir()}


def test_a_lower_bf16_curve_keeps_it_opt_in(tmp_path):
    grid(tmp_path / "runs", [1, 2, 3], bf16_shift=-80.0)
    text = bf16.collect(tmp_path / "runs", tmp_path / "dest")
    assert "departs" in text


def test_a_disturbed_dr2_signal_keeps_it_opt_in(tmp_path):
    grid(tmp_path / "runs", [1, 2, 3], rr_shift=0.5)  # returns equal, rr_loss 1.5 against 1.0 on every seed
    table = bf16.paired(*bf16.load(tmp_path / "runs")[:2])
    rr = table[table["quantity"] == "rr_loss"].iloc[0]
    assert rr["mean_diff"] == pytest.approx(0.5) and bf16.excludes_zero(rr)
    assert "departs" in bf16.reading(table, CPU)
    import matplotlib.pyplot as plt
    plt.close("all")
    bf16.collect(tmp_path / "runs", tmp_path / "dest")  # the departing signal gets its own panel
    assert len(plt.gcf().axes) == 3 and "rr_loss" in plt.gcf().axes[2].get_title()


def test_two_seeds_are_not_enough(tmp_path):
    grid(tmp_path / "runs", [1, 2])
    assert "fewer than 3 paired seeds" in bf16.collect(tmp_path / "runs", tmp_path / "dest")


def test_one_cpu_kind_only(tmp_path):
    grid(tmp_path / "runs", [1], cpu="Other CPU (avx2)")
    write_run(tmp_path / "runs", "fp32", "base", 2, [1, 2, 3, 4])
    with pytest.raises(SystemExit, match="mixes CPU kinds"):
        bf16.load(tmp_path / "runs")
    with pytest.raises(SystemExit, match="another CPU kind"):
        bf16.train(tmp_path / "runs", [1], "ci")


def _claim_in_turn(cmds):
    """Each command's grid claimed on its folder in order, as the sweeps would (a refused one raises)."""
    from dr2_lite import sweep as sw
    from dr2_lite import sweep_grid as sg

    for c in cmds:
        arg = {k: c[c.index(f"--{k}") + 1] for k in ("out", "agents", "variants", "tasks", "seeds", "budget")}
        overrides = {"agent_args": {"bf16_convs": True}} if "bf16_convs=true" in c else None
        sw._claim(Path(arg["out"]), sg.make_grid(arg["agents"], arg["variants"], arg["tasks"], arg["seeds"],
                                                 arg["budget"], overrides), {})


def test_sweeps_run_seed_by_seed_fp32_then_bf16_and_each_folder_only_grows(tmp_path):
    cmds = bf16.sweep_commands(tmp_path, [1, 2])
    assert [(c[c.index("--seeds") + 1], Path(c[c.index("--out") + 1]).name) for c in cmds] == [
        ("1", "fp32"), ("1", "bf16"), ("1,2", "fp32"), ("1,2", "bf16")]
    assert all(("bf16_convs=true" in c) == (Path(c[c.index("--out") + 1]).name == "bf16") for c in cmds)
    _claim_in_turn(cmds)
    # a later call for seed 3 lists the seeds the folders already hold
    later = bf16.sweep_commands(tmp_path, [3], "small")
    assert [c[c.index("--seeds") + 1] for c in later] == ["1,2,3", "1,2,3"]
    _claim_in_turn(later)
    assert bf16.cpu_slug(CPU) == "test-cpu-avx2-avx512f-avx512-bf16"


def test_collect_copies_under_the_cpu_slug_and_reads_committed_copies_in_place(tmp_path):
    grid(tmp_path / "runs", [1, 2, 3])
    dest = tmp_path / "dest"
    bf16.collect(tmp_path / "runs", dest)
    copies = dest / "runs" / bf16.cpu_slug(CPU)
    assert sorted(p.name for p in (dest / "runs").iterdir()) == [copies.name]
    assert len(list(copies.glob("*/sac-*/cartpole_swingup/seed*/eval.csv"))) == 12
    before = (dest / "paired.csv").read_text()
    # a later session pools the committed copies: read in place, nothing copied a second time
    text = bf16.collect(copies, dest)
    assert "no difference seen" in text and (dest / "paired.csv").read_text() == before
    assert sorted(p.name for p in (dest / "runs").iterdir()) == [copies.name]
    assert sorted(p.name for p in copies.iterdir()) == ["bf16", "fp32"]
