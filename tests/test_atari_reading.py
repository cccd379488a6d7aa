"""scripts/atari_base_choice.py: the reading of issue 21's Atari runs, computed from run folders."""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GAMES = ("Alien", "Frostbite", "KungFuMaster", "MsPacman", "RoadRunner")
RANDOM = {"Alien": 200.0, "Frostbite": 76.0, "KungFuMaster": 350.0, "MsPacman": 250.0, "RoadRunner": 30.0}


def fake_run(root: Path, variant: str, game: str, seed: int, score: float, finished: bool = True,
             beta_rr: float | None = None) -> None:
    d = root / (f"drq_eps-{variant}" + ("" if beta_rr is None else f"-beta{beta_rr}")) / game / f"seed{seed}"
    d.mkdir(parents=True)
    dr2_args = {} if beta_rr is None else {"beta_rr": beta_rr}
    cfg = {"agent": "drq_eps", "task": game, "variant": variant, "seed": seed, "agent_args": {}, "dr2_args": dr2_args}
    (d / "config.json").write_text(json.dumps({"config": cfg, "dr2_config": {"beta_rr": beta_rr or 0.1}}))
    (d / "train.csv").write_text("env_step,episode_return,rl_loss,rr_loss,grad_norm\n"  # two lives per 20k frames
                                 + "".join(f"{step},{step // 20000},0.5,{10.0 + step // 20000},{step / 10000}\n"
                                           for step in range(5000, 100001, 10000)))
    (d / "status.json").write_text(json.dumps({"finished": finished}))
    (d / "eval.csv").write_text("env_step,episode_return,return_std,eval_episodes,episode_length,top_action_share\n"
                                f"0,0.0,0.0,10,100,1.0\n100000,{score},10.0,10,500,0.3\n")


def reading(tmp_path: Path) -> list[str]:
    random = tmp_path / "random.csv"
    random.write_text("task,mean_return\n" + "".join(f"{g},{v}\n" for g, v in RANDOM.items()))
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "atari_base_choice.py"), str(tmp_path / "runs"),
                          "--random", str(random), "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, check=True, cwd=ROOT).stdout
    assert (tmp_path / "out" / "comparison.csv").exists()
    return out.splitlines()


def test_counts_games_above_random_and_aggregates_over_seeds(tmp_path):
    runs = tmp_path / "runs"
    for seed in (1, 2):
        for i, game in enumerate(GAMES):
            fake_run(runs, "base", game, seed, 1000.0 + 100 * i + seed if game != "MsPacman" else 10.0)
    fake_run(runs, "dr2", "Alien", 1, 900.0)
    fake_run(runs, "dr2", "Frostbite", 1, 50.0, finished=False)  # a stopped run counts nowhere
    lines = reading(tmp_path)
    for seed in (1, 2):
        assert (f"drq_eps seed {seed}: above the random policy on 4 of the 5 games it finished "
                "(Alien, Frostbite, KungFuMaster, RoadRunner)") in lines
    assert "drq_eps+dr2 seed 1: above the random policy on 1 of the 1 games it finished (Alien)" in lines
    assert "drq_eps+dr2: no IQM over the five games yet (games finished: Alien)" in lines
    [agg] = [line for line in lines if line.startswith("drq_eps: HNS over the five games")]
    assert "2 seeds" in agg and "95 % stratified bootstrap" in agg
    iqm, lo, hi = (float(x.strip("[],")) for x in agg.split("IQM ")[1].split()[:3])
    assert lo <= iqm <= hi and lo < hi


def test_one_seed_gives_a_point_and_says_there_is_no_interval(tmp_path):
    for game in GAMES:
        fake_run(tmp_path / "runs", "base", game, 1, 2000.0)
    [agg] = [line for line in reading(tmp_path) if line.startswith("drq_eps: HNS")]
    assert "1 seed" in agg and "no interval" in agg


def test_a_seed_missing_a_game_is_left_out_of_the_aggregate(tmp_path):
    for seed in (1, 2):
        for game in GAMES:
            if not (seed == 2 and game == "MsPacman"):
                fake_run(tmp_path / "runs", "base", game, seed, 2000.0 + seed)
    [agg] = [line for line in reading(tmp_path) if line.startswith("drq_eps: HNS")]
    assert "1 seed" in agg  # seed 2 has not finished the five games


def test_training_reading_by_block(tmp_path):
    fake_run(tmp_path / "runs", "base", "Alien", 1, 900.0)
    fake_run(tmp_path / "runs", "dr2", "Alien", 1, 800.0)
    lines = reading(tmp_path)
    for recipe in ("drq_eps", "drq_eps+dr2"):
        assert (f"Alien {recipe} seed 1: clipped training reward per life by 20k-frame block: "
                "0.00, 1.00, 2.00, 3.00, 4.00") in lines
        # the median of the block's two rows: (step_1 + step_2) / 2 / 10000 = block * 2 + 1
        assert (f"Alien {recipe} seed 1: median gradient norm of the update (before clipping) by block: "
                "1.00, 3.00, 5.00, 7.00, 9.00") in lines
    # beta * rr / rl = 0.1 * (10 + block) / 0.5
    assert "Alien drq_eps+dr2 seed 1: beta * L_RR / L_RL (beta 0.1) by block: 2.0, 2.2, 2.4, 2.6, 2.8" in lines
    assert not any(line.startswith("Alien drq_eps seed 1: beta") for line in lines)  # no RR term in the base


def test_a_dr2_override_is_compared_with_the_base_but_not_pooled(tmp_path):
    for game in GAMES:
        fake_run(tmp_path / "runs", "base", game, 1, 2000.0)
        fake_run(tmp_path / "runs", "dr2", game, 1, 1000.0)
    fake_run(tmp_path / "runs", "dr2", "Alien", 1, 2100.0, beta_rr=0.01)
    lines = reading(tmp_path)
    recipe = "drq_eps+dr2 (beta_rr=0.01)"
    [line] = [line for line in lines if line.startswith("Alien drq_eps: +dr2 (beta_rr=0.01) 2100.0 vs base 2000.0")]
    assert "difference +100.0 (this seed's evaluation noise: 2 SE 8.9" in line  # 2 * sqrt(10 + 10)
    assert "above its base" not in line and "beyond" not in line  # no verdict from one seed's games
    assert "Alien drq_eps: +dr2 (beta_rr=0.01) - base: +100.0 raw score on 1 pair: one seed, no comparison across seeds" in lines
    assert any(line.startswith("Alien drq_eps: +dr2 1000.0 vs base 2000.0") for line in lines)
    # 0.01 * (10 + block) / 0.5
    assert f"Alien {recipe} seed 1: beta * L_RR / L_RL (beta 0.01) by block: 0.2, 0.2, 0.2, 0.3, 0.3" in lines
    assert not any(line.startswith(recipe + ":") or line.startswith(recipe + " seed") for line in lines)
    [agg] = [line for line in lines if line.startswith("drq_eps+dr2: HNS")]
    assert "1 seed" in agg  # the five plain DR2 runs; the override is not a sixth
    table = (tmp_path / "out" / "comparison.csv").read_text()
    assert str(tmp_path) in table  # outside the working directory: absolute


def test_dr2_against_base_across_seeds_and_the_sign_flip(tmp_path):
    for seed, (base, dr2) in {1: (244.0, 181.0), 2: (220.0, 249.0)}.items():  # Frostbite's committed pair
        fake_run(tmp_path / "runs", "base", "Frostbite", seed, base)
        fake_run(tmp_path / "runs", "dr2", "Frostbite", seed, dr2)
    lines = reading(tmp_path)
    [across] = [line for line in lines if line.startswith("Frostbite drq_eps: +dr2 - base:")]
    # differences -63, +29: mean -17, t interval over the 2 seeds -17 +- 12.706 * 65.05 / sqrt(2)
    assert across.startswith("Frostbite drq_eps: +dr2 - base: -17.0 (t [-601.5, +567.5]") and "over 2 paired seeds" in across
    assert "no difference detected over 2 seeds" in across
    assert any("flips sign between seeds (seed 1 -63.0, seed 2 +29.0)" in line for line in lines)
    [hns] = [line for line in lines if line.startswith("drq_eps: +dr2 - base over every game x seed pair")]
    assert "over 2 game x seed pairs" in hns and "(HNS)" in hns
