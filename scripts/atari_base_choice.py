"""Issue 21's base comparison: which Atari base learns at ``small``? Reads finished or stopped Atari run
folders and tabulates, per run, every evaluation's raw score, human-normalised score (Table 1's Human and
Random), episode length and the greedy policy's most frequent action's share (1.0 = a held action),
beside the uniform-random policy measured here and Table 1's DrQ at 100k agent steps (four times the
``small`` budget). Writes ``comparison.csv`` into ``--out`` and prints a reading computed from it: one
line per run, then, for every agent whose base and ``+dr2`` runs both finished on a game and seed, DR2's
difference from its base on each seed beside two standard errors of the difference of their evaluation
means (named as that seed's evaluation noise: it says nothing about seeds), the paired comparison across
seeds per game (raw score) and over every game x seed pair (HNS), with intervals over seeds where there are
two or more, and a line where two seeds' differences flip sign beyond their evaluation noise. Last, per plain recipe (an agent, or an agent
``+dr2``) and seed, on how many of the games run it beat the random policy, and rliable's IQM and mean
human-normalised score over issue 21's five games, on the seeds that finished all five, with 95 %
stratified-bootstrap intervals once there are two such seeds (one seed per game leaves nothing to resample).
From the runs' ``train.csv``: per finished run, the clipped training reward per life and the median norm of
the update's gradient (before clipping; a base run's is its RL gradient's, a DR2 run's RL and RR's together)
by 20k-frame block, and for DR2 runs the weighted RR term against the RL loss, ``beta * L_RR / L_RL``, by
the same blocks (how much of the encoder's objective is redundancy reduction).

    .venv/bin/python scripts/atari_base_choice.py RUN_TREE [RUN_TREE ...] --random data/results/atari_small/random_policy.csv \
        --out data/results/atari_base_choice
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

from dr2_lite.compare import override_label
from dr2_lite.paper import human_normalized_score, paper_table
from dr2_lite.results import rr_share_by_block, run_dirs, run_finished
from dr2_lite.stats import aggregate_metrics, interval_estimates, paired_comparison, score_gap, score_matrix

#: Issue 21's five games, over which the aggregate scores are taken.
GAMES = ("Alien", "Frostbite", "KungFuMaster", "MsPacman", "RoadRunner")


def recipe(record: dict) -> str:
    """The agent, its variant, and the agent and DR2 settings the run overrode (e.g. ``drq_eps+dr2
    (beta_rr=0.01)``): runs with overrides are read beside the plain ones but never pooled with them."""
    cfg, extra = record["config"], override_label(record)  # a relative-beta run names it, default or not
    return cfg["agent"] + ("" if cfg["variant"] == "base" else f"+{cfg['variant']}") + \
        (f" ({extra.replace(',', ', ')})" if extra else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="+")
    parser.add_argument("--random", required=True, help="random_policy.csv (task, mean_return)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    random = pd.read_csv(args.random).set_index("task")["mean_return"]
    table1 = paper_table("atari100k")
    drq = table1[table1["method"] == "DrQ"].set_index("game")["score"]
    rows = []
    for d in run_dirs([Path(t) for t in args.trees]):
        record = json.loads((d / "config.json").read_text())
        game = record["config"]["task"]
        evals = pd.read_csv(d / "eval.csv")
        for _, e in evals.iterrows():
            rows.append({"recipe": recipe(record), "agent": record["config"]["agent"],
                         "variant": record["config"]["variant"], "game": game, "seed": record["config"]["seed"],
                         "run_dir": shown(d), "finished": run_finished(d), "env_step": int(e["env_step"]),
                         "score": float(e["episode_return"]), "score_std": float(e["return_std"]),
                         "hns": float(human_normalized_score(float(e["episode_return"]), game)),
                         "eval_episodes": int(e["eval_episodes"]),
                         "episode_length": float(e["episode_length"]) if "episode_length" in e else float("nan"),
                         "top_action_share": float(e["top_action_share"]) if "top_action_share" in e else float("nan"),
                         "random_here": float(random.get(game, float("nan"))),
                         "drq_table1_100k_agent_steps": float(drq.get(game, float("nan")))})
    table = pd.DataFrame(rows).sort_values(["game", "recipe", "seed", "env_step"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "comparison.csv", index=False)
    last = table.groupby(["game", "recipe", "seed"], as_index=False).tail(1)
    for _, r in last.iterrows():
        share = "" if pd.isna(r["top_action_share"]) else f", top action {r['top_action_share']:.2f} of greedy steps"
        verdict = "above" if r["score"] > r["random_here"] else "not above"
        print(f"{r['game']} {r['recipe']} seed {r['seed']}: {r['score']:.1f} +- {r['score_std']:.1f} at {r['env_step']} "
              f"env steps{'' if r['finished'] else ' (stopped there)'} (HNS {r['hns']:.3f}{share}); {verdict} the random "
              f"policy's {r['random_here']:.1f}; Table 1's DrQ at 100k agent steps: {r['drq_table1_100k_agent_steps']:.1f}")
    print_dr2_against_base(last)
    print_aggregates(last)
    print_training(last)


def shown(path: Path) -> str:
    """``path`` relative to the working directory where it lies below it (so a committed CSV names no
    machine's folders), else absolute."""
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def plain_finished(last: pd.DataFrame) -> pd.DataFrame:
    """The final rows of finished runs of an agent or an agent + DR2 with its recorded settings."""
    plain = last["recipe"].eq(last["agent"]) | last["recipe"].eq(last["agent"] + "+dr2")
    return last[plain & last["finished"]]


BLOCK = 20_000  #: env steps (frames) per block of the training reading


def print_training(last: pd.DataFrame) -> None:
    """Per finished run: clipped reward per life and median gradient norm by block; for DR2, beta * L_RR / L_RL."""
    for _, r in last[last["finished"]].iterrows():
        d = Path(r["run_dir"])
        train = pd.read_csv(d / "train.csv")
        blocks = train.groupby(train["env_step"] // BLOCK)
        per_life = ", ".join(f"{v:.2f}" for v in blocks["episode_return"].mean())
        print(f"{r['game']} {r['recipe']} seed {r['seed']}: clipped training reward per life by {BLOCK // 1000}k-frame "
              f"block: {per_life}")
        if "grad_norm" in train.columns:  # RL (+ beta * RR) through Adam: the size of what the weights learn from
            norms = ", ".join(f"{v:.2f}" for v in blocks["grad_norm"].median())
            print(f"{r['game']} {r['recipe']} seed {r['seed']}: median gradient norm of the update (before "
                  f"clipping) by block: {norms}")
        share = rr_share_by_block(d, BLOCK, train) if r["variant"] == "dr2" else None
        if share is not None:
            beta, ratio = share[0], ", ".join(f"{v:.1f}" for v in share[1])
            print(f"{r['game']} {r['recipe']} seed {r['seed']}: beta * L_RR / L_RL (beta {beta}) by block: {ratio}")


def print_aggregates(last: pd.DataFrame) -> None:
    """Per recipe and seed: games above the random policy; over the five games: IQM and mean HNS."""
    done = plain_finished(last)
    for (recipe_, seed), g in done.groupby(["recipe", "seed"]):
        above = g.loc[g["score"] > g["random_here"], "game"]
        print(f"{recipe_} seed {seed}: above the random policy on {len(above)} of the {len(g)} games it finished "
              f"({', '.join(sorted(above)) or 'none'})")
    five = done[done["game"].isin(GAMES)]
    for recipe_, g in five.groupby("recipe"):
        try:
            scores = score_matrix(g, method_cols="recipe", score_col="hns", task_col="game",
                                  drop_incomplete=True, tasks=GAMES)[recipe_]
        except ValueError:
            print(f"{recipe_}: no IQM over the five games yet (games finished: {', '.join(sorted(set(g['game'])))})")
            continue
        if scores.shape[0] < 2:
            iqm, mean = aggregate_metrics(scores)[:2]
            print(f"{recipe_}: HNS over the five games, 1 seed: IQM {iqm:.3f}, mean {mean:.3f} (no interval "
                  "from one seed per game)")
            continue
        points, intervals = interval_estimates({recipe_: scores}, reps=2000, seed=0)
        iqm, mean = points[recipe_][:2]
        (iqm_lo, mean_lo), (iqm_hi, mean_hi) = intervals[recipe_][0, :2], intervals[recipe_][1, :2]
        print(f"{recipe_}: HNS over the five games, {scores.shape[0]} seeds: IQM {iqm:.3f} [{iqm_lo:.3f}, "
              f"{iqm_hi:.3f}], mean {mean:.3f} [{mean_lo:.3f}, {mean_hi:.3f}] (95 % stratified bootstrap)")


def print_dr2_against_base(last: pd.DataFrame) -> None:
    """Each finished DR2 recipe (plain or with overrides) minus the plain base at the final evaluation, per
    agent and game: every seed's difference beside its own evaluation noise (two standard errors of the two
    evaluation means: what one seed's games vary by, not what seeds vary by), then the comparison across
    seeds (:func:`dr2_lite.stats.paired_comparison`) in raw score per game and in HNS over every game x seed
    pair. One seed gives a difference and no verdict."""
    done = last[last["finished"]]
    diffs = {}  # (agent, label) -> {(game, seed): (base row, dr2 row)}
    for (agent, game, seed), g in done.groupby(["agent", "game", "seed"]):
        runs = g.set_index("recipe")
        if agent not in runs.index:
            continue
        for name, d in runs[runs["variant"].eq("dr2")].iterrows():
            diffs.setdefault((agent, name[len(agent):]), {})[(game, seed)] = (runs.loc[agent], d)
    for (agent, label), pairs in diffs.items():
        for game in sorted({game for game, _ in pairs}):
            seeds = {seed: pairs[(game, seed)] for g_, seed in sorted(pairs) if g_ == game}
            for seed, (b, d) in seeds.items():
                diff, two_se = score_gap(b, d)
                print(f"{game} {agent}: {label} {d['score']:.1f} vs base {b['score']:.1f} on seed {seed}, difference "
                      f"{diff:+.1f} (this seed's evaluation noise: 2 SE {two_se:.1f} over {int(b['eval_episodes'])} and "
                      f"{int(d['eval_episodes'])} games)")
            print_across_seeds(f"{game} {agent}: {label} - base", {s: b["score"] for s, (b, _) in seeds.items()},
                               {s: d["score"] for s, (_, d) in seeds.items()}, "raw score")
            print_sign_flip(game, agent, label, seeds)
        print_across_seeds(f"{agent}: {label} - base over every game x seed pair", {k: b["hns"] for k, (b, _) in pairs.items()},
                           {k: d["hns"] for k, (_, d) in pairs.items()}, "HNS", fmt="+.3f", pairs="game x seed pairs")


def print_across_seeds(head: str, base: dict, other: dict, unit: str, fmt: str = "+.1f",
                       pairs: str = "paired seeds") -> None:
    """One line: the paired comparison over the keys both hold, or why there is none."""
    if len(base) < 2:
        (key, b), = base.items()
        print(f"{head}: {other[key] - b:{fmt}} {unit} on {len(base)} pair: one seed, no comparison across seeds")
        return
    c = paired_comparison(base, other)
    print(f"{head}: {c.line(fmt, pairs)} ({unit}); {c.verdict('DR2', pairs.split()[-1] if pairs != 'paired seeds' else 'seeds')}")


def print_sign_flip(game: str, agent: str, label: str, seeds: dict) -> None:
    """Where two seeds' differences have opposite signs and each lies beyond its own evaluation noise: the
    worked example of why one seed's evaluation spread cannot judge a method (issue 49)."""
    gaps = {seed: score_gap(b, d) for seed, (b, d) in seeds.items()}
    beyond = {seed: gap for seed, (gap, two_se) in gaps.items() if abs(gap) > two_se}
    if any(g > 0 for g in beyond.values()) and any(g < 0 for g in beyond.values()):
        listed = ", ".join(f"seed {s} {g:+.1f}" for s, g in sorted(beyond.items()))
        print(f"{game} {agent}: {label} - base flips sign between seeds ({listed}), each beyond its own evaluation "
              "noise: one seed's games measure that seed's evaluation, not the method")


if __name__ == "__main__":
    main()
