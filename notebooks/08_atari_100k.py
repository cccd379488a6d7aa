# ---
# jupyter:
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% tags=["parameters"]
import numpy as np
import torch

import dr2_lite as dr2

SEED = 1
BUDGET = dr2.budget()  # DR2_BUDGET=ci|small|full; default small
AGENT = 'drq_eps'  # the Atari base that learns at small (issue 21); 'der' collapsed to a held action there
TRAIN = False  # small: False reads the committed runs (data/results/atari_base_choice); True trains them here
torch.manual_seed(SEED)
np.random.seed(SEED)
print(f'dr2_lite {dr2.__version__}, budget {BUDGET!r}')

# %% [markdown]
# # 08 · Atari-100k in small: a data-efficient base vs base + DR2, human-normalised
#
# **You will learn** the Atari-100k protocol (frame skip 4 with max-pooling, 84×84 grayscale, a 4-frame
# stack, no sticky actions, up to 30 no-ops, life loss ends an episode and rewards are clipped *in
# training only*), that "100k" means 100k **agent** steps = 400k frames, and how the human-normalised
# score (HNS) of Table 1 is computed from the paper's own Human and Random rows.
#
# **The base.** `drq_eps` (DrQ(ε): a DQN with random-shift augmentation, n-step 10, ε-greedy, Adam) is the
# base here. The first base, `der` (SPR's Rainbow without SPR's loss), scored exactly 0 on KungFuMaster and
# RoadRunner at `small`, below a random policy, because its greedy policy held one action for the whole game
# (`data/results/atari_small`, kept as the documented example in the last section); `drq_eps` learns on the
# same games (`data/results/atari_base_choice/README.md` makes the case with numbers).
#
# **How long:** `ci` about 3 minutes (two runs of 1000 frames on Breakout: a pipeline check); `small`
# seconds (37 s measured, `data/results/notebooks_small/timing.csv`), since it reads the committed runs (100k frames = 25k agent steps each, the games and seeds run so
# far: 0.6-2.3 hours per run on 2 shared cores, `data/results/atari_base_choice/wall_time.csv`). With
# `TRAIN = True` it trains those games here into `runs/atari-small` (resumable; better started in the
# background with the sweep below, same folder); `full` the protocol (400k frames, 26 games): a cluster job.
#
# ```
# python -m dr2_lite sweep --out runs/atari-small --agents drq_eps --variants base,dr2 \
#     --tasks KungFuMaster,Frostbite,RoadRunner,Alien,MsPacman --seeds 1,2 --budget small
# ```

# %% [markdown]
# ## The human-normalised score, derived
#
# $\mathrm{HNS} = (\text{score} - \text{Random}) / (\text{Human} - \text{Random})$ with Human and Random
# from Table 1 (`data/paper/atari100k.csv`). 0 is a random policy, 1 a human tester.

# %%
# NBVAL_CHECK_OUTPUT
table1 = dr2.paper_table('atari100k')
ref = table1.pivot(index='game', columns='method', values='score')
alien = ref.loc['Alien']
by_hand = (alien['DR2'] - alien['Random']) / (alien['Human'] - alien['Random'])
assert abs(by_hand - dr2.human_normalized_score(alien['DR2'], 'Alien')) < 1e-12
print(f"Alien: DR2 {alien['DR2']}, Human {alien['Human']}, Random {alien['Random']} -> HNS {by_hand:.3f}")

# %%
from pathlib import Path

import pandas as pd

from dr2_lite import results, stats
from dr2_lite.experiments import run_grid

COMMITTED = Path('../data/results/atari_base_choice')
committed = results.load_results(COMMITTED / 'runs')
committed = committed[committed['agent'] == AGENT]
games = {'ci': ['Breakout'], 'small': sorted(committed['task'].unique()), 'full': list(ref.index)}[BUDGET]
seeds = {'ci': [1], 'small': [1, 2], 'full': [1, 2, 3, 4, 5]}[BUDGET]
if BUDGET == 'small' and not TRAIN:  # the committed runs: nothing is trained
    out, evals = COMMITTED / 'runs', committed
    print(f'{AGENT} at small: the committed runs of {COMMITTED}/ (' + '; '.join(
        f'{g}: ' + ', '.join(f'{variant} seed {"+".join(map(str, sorted(r["seed"].unique())))}'
                             for variant, r in v.groupby('variant'))
        for g, v in evals.groupby('task')) + ')')
else:
    out = '../runs/nb08-ci' if BUDGET == 'ci' else f'../runs/atari-{BUDGET}'  # small/full: the sweep's folder
    evals = run_grid([AGENT], ['base', 'dr2'], games, seeds, BUDGET, out,
                     env_steps={'ci': 1000}.get(BUDGET))
evals = evals.copy()
evals['hns'] = [dr2.human_normalized_score(r, g) for r, g in zip(evals['episode_return'], evals['task'])]
evals.groupby(['task', 'variant', 'env_step'])[['episode_return', 'hns']].mean()

# %%
from dr2_lite.plots import learning_curves_by_task

fig, axes = learning_curves_by_task(evals, title=f"{AGENT} vs {AGENT}+DR2, budget {BUDGET} (env steps = frames)")

# %% [markdown]
# ## What the greedy policy did
#
# A return says how well a policy scored, not what it did. `eval.csv` also logs, per evaluation, the mean
# episode length in agent steps and how the greedy actions were spread: `top_action` (the most frequent
# one), `top_action_share` (its share of all evaluation steps; 1.0 is one action held for the whole game)
# and `action_entropy` (in nats; the log of the number of actions is a uniform spread). **Predict first:**
# an agent whose Q-values do not depend on the state picks the same action everywhere. What would its
# `top_action_share` be, and in a game such as RoadRunner where standing still scores nothing, its score?

# %%
from dr2_lite.envs import make_env


def uniform_entropy(game):
    env = make_env(game, mode='eval')
    try:
        return np.log(env.num_actions)
    finally:
        env.close()


policy_cols = ['episode_length', 'top_action', 'top_action_share', 'action_entropy']
if not set(policy_cols) <= set(evals):
    raise RuntimeError(f'{out} holds runs from before eval.csv logged what the policy did: train them again')
policy = evals.groupby(['task', 'variant', 'env_step'])[policy_cols].mean()
policy['uniform_entropy'] = [uniform_entropy(t) for t in policy.index.get_level_values('task')]
policy

# %% [markdown]
# ## What training saw
#
# Evaluation is the greedy policy (ε 0.001); training explores (`drq_eps`: ε-greedy, ε decayed from 1 to
# 0.01 over the first 5000 agent steps; `der`: noisy nets) and counts clipped rewards per life. The training
# logs (`train.csv`) show whether an agent met rewards at all, and where DR2's mask ended.

# %%
logs = results.load_results(out, kind='train')
logs = logs[logs['agent'] == AGENT]
late = logs[logs['agent_step'] >= 0.9 * logs.groupby(['task', 'variant'])['agent_step'].transform('max')]
training = late.groupby(['task', 'variant'])['episode_return'].mean()  # clipped reward per life
mask_cols = [c for c in ('mask_min', 'mask_mean', 'mask_max') if c in logs]
final_mask = logs[logs['variant'] == 'dr2'].groupby(['task', 'seed'])[mask_cols].last()
display(training.to_frame('late training return'), final_mask)

# %% [markdown]
# ## The held-action collapse, kept as the example
#
# The first base, `der`, at the same budget and seed: its greedy policy held one action (the share of the
# most frequent action near 1), and in these games a held action scores 0, below a random policy. Beside it,
# `drq_eps` on the same games. These are the committed runs, whatever the budget of this notebook
# (`comparison.csv`: every evaluation of both bases, with the uniform-random policy measured here).

# %%
comparison = pd.read_csv(COMMITTED / 'comparison.csv')
final = comparison.sort_values('env_step').groupby(['recipe', 'variant', 'game']).tail(1)
final = final[final['variant'] == 'base'].set_index(['game', 'recipe'])[
    ['env_step', 'score', 'random_here', 'top_action_share']].sort_index()
for (game, recipe), row in final.iterrows():
    held = '' if np.isnan(row.top_action_share) else f', top action {row.top_action_share:.2f}'
    verdict = 'above' if row.score > row.random_here else 'NOT above'
    print(f'{game:>12} {recipe:<32} {row.score:7.1f} at {int(row.env_step):6d} frames{held}: {verdict} random '
          f'({row.random_here:.1f})')

# %% [markdown]
# ## One seed's games cannot judge a method: Frostbite
#
# Each evaluation above is the mean of 10 games, with a spread. It is tempting to call DR2 "below its base"
# when the two means of one seed differ by more than two standard errors of their difference,
# `2 * sqrt(s_b^2 / n_b + s_d^2 / n_d)`. That spread is how much *this seed's* games vary: it says nothing
# about how much another seed (another initialisation, another stream of experience) would move the run.
# **Predict first:** on Frostbite both seeds of `drq_eps` and `drq_eps + DR2` are committed. If seed 1's gap
# is larger than that seed's own evaluation noise (its two standard errors), what do you expect seed 2 to show?

# %%
frost = comparison[(comparison['game'] == 'Frostbite') & comparison['recipe'].isin(['drq_eps', 'drq_eps+dr2'])]
frost = frost.sort_values('env_step').groupby(['recipe', 'seed']).tail(1).set_index(['seed', 'recipe'])
gaps, outside_noise = {}, {}
for seed in sorted(frost.index.get_level_values('seed').unique()):
    b, d = frost.loc[(seed, 'drq_eps')], frost.loc[(seed, 'drq_eps+dr2')]
    gap, two_se = stats.score_gap(b, d)
    by_hand = 2 * np.sqrt(b.score_std ** 2 / b.eval_episodes + d.score_std ** 2 / d.eval_episodes)
    assert abs(two_se - by_hand) < 1e-9  # the formula above
    gaps[seed], outside_noise[seed] = gap, abs(gap) > two_se
    print(f'Frostbite seed {seed}: DR2 {d.score:.1f} +- {d.score_std:.1f}, base {b.score:.1f} +- {b.score_std:.1f}: '
          f'{gap:+.1f}, {"larger than" if outside_noise[seed] else "within"} this seed\'s evaluation noise '
          f'(2 SE of its games: {two_se:.1f})')
c = stats.paired_comparison({s: frost.loc[(s, 'drq_eps'), 'score'] for s in gaps},
                            {s: frost.loc[(s, 'drq_eps+dr2'), 'score'] for s in gaps})
print(f'across the seeds: {c.line()}; {c.verdict("DR2")}')
if len(gaps) > 1 and min(gaps.values()) < 0 < max(gaps.values()):
    noise = 'each larger than its own games\' noise' if all(outside_noise.values()) else 'not both outside their noise'
    print(f'the two seeds point opposite ways ({noise}): the within-seed spread measures evaluation noise, and '
          'only the spread across seeds, paired, judges the method')

# %% [markdown]
# Two seeds give a t interval with `t_{0.975, 1} = 12.7` times the standard error: wide enough to hold almost
# anything. That is the honest answer from two seeds, and `python -m dr2_lite power` says how many would
# answer (`data/results/power/`: even the paper's own gaps often need tens of seeds).

# %% [markdown]
# ## One weight, two bases: the scale of the RR term
#
# Eq. 4 trains the encoder on `L_RL + beta * L_RR`, and the paper gives no beta. Ours, `beta_rr = 0.1`, was
# set so that the RR term starts near SAC's critic loss. A Huber TD loss on clipped Atari rewards is much
# smaller than that, so the same beta hands the RR term a larger share of what the encoder learns from.
# **Predict first:** if `beta * L_RR` is a hundred times `L_RL`, what is the encoder mostly trained to do,
# and what should a ten times smaller beta change? The committed runs (whatever the budget; the smaller
# weight is in `data/results/atari_beta_rr/`) give the final scores and the ratio by 20k-frame block.

# %%
BLOCK = 20_000  # frames per block of the training log

finals = comparison[comparison['agent'] == AGENT].sort_values('env_step').groupby(['recipe', 'game', 'seed']).tail(1)
tried = finals[finals['recipe'].str.contains('beta_rr=')][['game', 'seed']].drop_duplicates()
for game, seed in tried.itertuples(index=False):
    runs = finals[(finals['game'] == game) & (finals['seed'] == seed)].set_index('recipe')
    base = runs.loc[AGENT]
    print(f'{game} seed {seed}: {AGENT} base {base.score:.1f} +- {base.score_std:.1f}')
    for _, run in runs[runs['variant'] == 'dr2'].sort_index().iterrows():  # the default beta first
        # comparison.csv's folders are relative to the repo root; the ratio is of each block's mean losses
        beta, ratio = results.rr_share_by_block(Path('..') / run.run_dir, BLOCK)
        gap, two_se = stats.score_gap(base, run)  # two SE: this seed's evaluation noise, not a verdict
        print(f'  beta {beta}: {run.score:.1f} +- {run.score_std:.1f}, {gap:+.1f} against the base (this seed\'s '
              f'evaluation noise: 2 SE {two_se:.1f}); beta * L_RR / L_RL by block: '
              + ', '.join(f'{r:.1f}' for r in ratio))
print(f'{len(tried)} game-seed pair(s) with a second beta: one seed of a game says what this seed did, '
      'not which beta is right')

# %% [markdown]
# ## Where the two terms meet: the gradient at `h`
#
# The loss ratio above says how large the two terms are, not how hard each pulls on the representation. Every
# DR2 update now logs, at the representation `h` both terms reach, the norm of `beta * grad L_RR` over the
# norm of every other term's gradient (`grad_rr_share`) and their cosine (`grad_cos`), with no extra
# backward pass. Issue 55's calibration measured it at `beta_rr` 0.1 on both bases
# (`data/results/relative_beta_small/calibration/`: `sac + DR2` on cartpole_swingup from pixels, 12k env
# steps; `drq_eps + DR2` on RoadRunner, 20k frames; one seed each).
#
# **Predict first:** on `sac` the RR term's gradient at `h` is a few per cent of the critic's. With the same
# beta on `drq_eps`, is it about the same, ten times larger, or larger still? And what would you expect the
# greedy policy of an encoder trained mostly by RR to do?

# %%
from dr2_lite.plots import grad_shares

CALIBRATION = Path('../data/results/relative_beta_small/calibration')
calibration_logs = {base: results.read_csv(CALIBRATION / base / 'train.csv') for base in ('sac', 'drq_eps')}
fig, axes = grad_shares(calibration_logs)
shares = {base: results.grad_share(CALIBRATION / base) for base in calibration_logs}
for base, g in shares.items():
    print(f"{base}: RR gradient share at h, median {g['median']:.3g} over {g['rows']} logged rows "
          f"(quartiles {g['q25']:.3g}-{g['q75']:.3g}), cosine with the rest {g['cos_median']:+.2f}")
# by hand: the median over the rows that had updates (each row a life's mean of the per-update ratio)
rows = calibration_logs['drq_eps'].dropna(subset=['grad_rr_share'])
assert np.median(rows['grad_rr_share'].to_numpy()) == shares['drq_eps']['median'] and len(rows) == shares['drq_eps']['rows']
held = results.read_csv(CALIBRATION / 'drq_eps' / 'eval.csv').iloc[-1]
print(f"the same beta weighs RR {shares['drq_eps']['median'] / shares['sac']['median']:.0f}x more heavily at drq_eps's h; "
      f"that run's greedy policy at {int(held.env_step)} frames took action {held.top_action:.0f} on "
      f"{held.top_action_share:.1%} of its evaluation steps. One run, one seed, early in training: the committed "
      "base runs are evaluated at 0, 50k and 100k frames only, so nothing here says whether the base holds an "
      "action at 20k; issue 55's relative-beta runs (relative_beta_small/README.md) are the comparison.")

# %% [markdown]
# ## The paper's own base: PlayVirtual on SPR
#
# Table 1's base is PlayVirtual (SPR's self-predictive loss plus predicted "virtual" trajectories), not
# DrQ(ε). `playvirtual_atari_cpu` is it at CPU sizes (K 5 steps predicted, M = |A|/2 virtual trajectories,
# an auxiliary batch of 16, one update per agent step; `docs/implementation-details.md`). It was run once,
# base and +DR2, on KungFuMaster at `small`; these are those committed runs, whatever the budget of this
# notebook (`data/results/atari_pv/`). **Predict first:** it does more work per update than `drq_eps` (a
# transition model and a projector as well as the Q-network). Should it learn more from the same 25k agent
# steps, or less? Then look inside the two final networks, shown the same 1000 states of a random policy:
# if a greedy policy barely depends on the state, what should its features and its advantages do across
# states?

# %%
PV = Path('../data/results/atari_pv')
pv = pd.read_csv(PV / 'comparison.csv')
pv = pv[pv['agent'] == 'playvirtual_atari_cpu'].sort_values('env_step').groupby(['variant', 'game', 'seed']).tail(1)
pv_cost = pd.read_csv(PV / 'wall_time.csv').set_index(['variant', 'task', 'seed'])
for row in pv.itertuples():
    cost = pv_cost.loc[(row.variant, row.game, row.seed)]
    verdict = 'above' if row.score > row.random_here else 'NOT above'
    print(f'{row.game} seed {row.seed} {row.recipe}: {row.score:.1f} +- {row.score_std:.1f} at '
          f'{row.env_step} frames (HNS {row.hns:.3f}, top action {row.top_action_share:.2f}): {verdict} random '
          f'({row.random_here:.1f}); {cost.updates} updates in {cost.total_s / 3600:.1f} h '
          f'({cost.updates / cost.total_s:.2f} per second)')
    paper_method = 'PlayVirtual' if row.variant == 'base' else 'DR2'  # Table 1's row for this variant
    print(f'  Table 1, {paper_method} on {row.game} at 100k agent steps (4x these frames): '
          f'{ref.loc[row.game, paper_method]}')
for (game, seed), pair in pv.groupby(['game', 'seed']):  # DR2 against its base, where both ran
    pair = pair.set_index('variant')
    if {'base', 'dr2'} <= set(pair.index):
        gap, two_se = stats.score_gap(pair.loc['base'], pair.loc['dr2'])
        print(f'{game} seed {seed}: PlayVirtual+DR2 - PlayVirtual {gap:+.1f} (this seed\'s evaluation noise: '
              f'2 SE {two_se:.1f}); one seed: no comparison across seeds')
# what the final networks compute on one set of 1000 random-policy states (scripts/atari_representation.py)
for row in pd.read_csv(PV / 'representation.csv').itertuples():
    print(f'  {row.task} {row.variant} seed {row.seed}: {row.live_dims} of {row.dims} features vary, mean |corr| '
          f'between them {row.live_mean_abs_offdiag_corr:.3f}, two states\' mean cosine {row.mean_pair_cosine:.3f}, '
          f'advantage std over states {row.advantage_std_over_states:.4f}')
drq_final = comparison[comparison['recipe'].isin([AGENT, f'{AGENT}+dr2']) & comparison['game'].isin(pv['game'])]
for recipe, runs in drq_final.sort_values('env_step').groupby('recipe'):
    print(f'{recipe} on the same game and budget: ' + ', '.join(
        f'seed {r.seed} {r.score:.1f}' for r in runs.groupby('seed').tail(1).sort_values('seed').itertuples()))

# %% [markdown]
# ## Summary

# %%
last = evals[evals['env_step'] == evals['env_step'].max()]
frames = int(last['env_step'].max())
print(f'budget {BUDGET!r}: {frames} frames = {frames // 4} agent steps per run (Atari-100k is 100k agent steps)')
for row in last.groupby(['task', 'variant'])[['episode_return', 'hns']].mean().itertuples():
    print(f'  {row.Index[0]} {AGENT}/{row.Index[1]}: raw score {row.episode_return:.1f}, HNS {row.hns:.3f}')
for game in games:
    print(f"  paper, {game}: PlayVirtual {ref.loc[game, 'PlayVirtual']}, DR2 {ref.loc[game, 'DR2']} at 100k agent steps")
# Table 1's headline numbers: mean and median HNS over games (here: the games this notebook ran, each game's
# HNS the mean over the seeds it ran).
per_run = last.groupby(['task', 'seed', 'variant'])['hns'].mean().unstack('variant')  # a row per game and seed
ours = per_run.groupby(level='task').mean()
paper_hns = pd.DataFrame({m: [dr2.human_normalized_score(ref.loc[g, m], g) for g in ours.index]
                          for m in ('PlayVirtual', 'DR2')}, index=ours.index)
everything = dr2.paper.hns_aggregates(table1[table1['method'].isin(['PlayVirtual', 'DR2'])]).query(
    "statistic == 'mean_hns'").set_index('method')['value']  # the library's Table 1 aggregate, all games
for name, col in [*((f'{AGENT}/{v} (ours)', ours[v]) for v in ours.columns),
                  *((f'{m} (Table 1)', paper_hns[m]) for m in paper_hns.columns)]:
    col = col.dropna()  # a variant not run on every game is averaged over its own games, named
    print(f'  {name}: mean HNS {col.mean():.3f}, median {col.median():.3f} over {len(col)} game(s) '
          f'({", ".join(col.index)})')
print(f"  Table 1 over all {len(ref.index)} games: mean HNS PlayVirtual {everything['PlayVirtual']:.3f}, "
      f"DR2 {everything['DR2']:.3f}")
if {'base', 'dr2'} <= set(per_run.columns):
    both = per_run.dropna()  # the paired reading: only the (game, seed) pairs where both variants ran
    pairs = ', '.join(f'{g} seed {s}' for g, s in both.index)
    print(f'  on the {len(both)} game-seed pair(s) both variants ran ({pairs}): mean HNS base '
          f'{both["base"].mean():.3f}, DR2 {both["dr2"].mean():.3f}')
    for game, pair in both.groupby(level='task'):  # paired by seed, one game at a time
        pair = pair.droplevel('task')
        if len(pair) < 2:
            print(f'  {game}: DR2 - base {(pair["dr2"] - pair["base"]).mean():+.3f} HNS on one seed: no comparison '
                  'across seeds')
            continue
        c = stats.paired_comparison(pair['base'].to_dict(), pair['dr2'].to_dict())
        print(f'  {game}: DR2 - base {c.line("+.3f")} (HNS); {c.verdict("DR2")}')
    if len(both) >= 2:  # every game x seed pair as one unit
        c = stats.paired_comparison(both['base'].to_dict(), both['dr2'].to_dict())
        print(f'  over the {c.n} game x seed pairs: DR2 - base {c.line("+.3f", "game x seed pairs")} (HNS); '
              f'{c.verdict("DR2", "pairs")}')
for (task, variant), r in training.items():
    print(f'  {task} {AGENT}/{variant}: clipped training reward per life, last 10% of agent steps: {r:.2f}')
for (task, seed), m in final_mask.iterrows():
    print(f'  {task} seed {seed} {AGENT}/dr2 mask at the end: ' + ', '.join(f'{c[5:]} {m[c]:.2f}' for c in mask_cols))
for (task, variant), row in policy.groupby(level=['task', 'variant']).tail(1).droplevel('env_step').iterrows():
    held = 'a held action' if row.top_action_share > 0.95 else 'more than one action'
    print(f'  {task} {AGENT}/{variant}, last evaluation: {row.episode_length:.0f} agent steps per game, action '
          f'{row.top_action:.0f} on {row.top_action_share:.0%} of steps ({held}), entropy '
          f'{row.action_entropy:.2f} of {row.uniform_entropy:.2f} nats')
floor = pd.read_csv(COMMITTED / 'random_policy.csv').set_index('task')['mean_return']
base_runs = last[last['variant'] == 'base'].groupby(['seed', 'task'])['episode_return'].mean()
for seed, base in base_runs.groupby(level='seed'):
    base = base.droplevel('seed')
    known = [g for g in base.index if g in floor.index]
    if known:
        above = [g for g in known if base[g] > floor[g]]
        print(f'  {AGENT} base, seed {seed}: above the random policy measured here on {len(above)} of '
              f'{len(known)} game(s)' + (f' (not on {", ".join(sorted(set(known) - set(above)))})'
                                          if len(above) < len(known) else '')
              + '; the goal of issue 21 is 4 of 5 games on every seed')
print(f'Our runs are a quarter of Atari-100k (or less) and use the simpler {AGENT} base, not PlayVirtual: '
      'compare trends, not numbers.')

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
#
# 1. **Table 1's last rows.** Recompute the mean and median HNS of PlayVirtual and DR2 over the 26 games from
#    the per-game scores (`dr2.paper.hns_aggregates`) and check them against the printed aggregates
#    (`dr2.paper_table('atari100k_aggregates')`, three decimals).
# 2. **Why report the median too?** Drop, for each method, the one game with its highest HNS and recompute
#    both statistics. *Predict first:* which moves more, the mean or the median, and does DR2 still lead?
# 3. **Whose random?** Table 1's Random row scores 0 HNS by definition. Compute the HNS of the uniform-random
#    policy measured here under this package's protocol (`data/results/atari_base_choice/random_policy.csv`, 10
#    games each). Why is it not exactly 0, and what does that mean for reading an HNS near 0?

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1
two = table1[table1['method'].isin(['PlayVirtual', 'DR2'])]
recomputed = dr2.paper.hns_aggregates(two).set_index(['method', 'statistic'])['value']
printed = dr2.paper_table('atari100k_aggregates').set_index(['method', 'statistic'])['value']
for key, value in recomputed.items():
    print(f'{key[0]:>11} {key[1]}: recomputed {value:.4f}, printed {printed[key]:.3f}')
    assert abs(value - printed[key]) <= 5e-4 + 1e-9

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2: one very high HNS pulls the mean far more than the median (the median only moves to a
# neighbouring game); so the mean can be led by one game, and Table 1 prints both.
per_game = dr2.paper.hns_table(two).pivot(index='game', columns='method', values='hns')
for method in per_game.columns:
    col = per_game[method]
    rest = col.drop(col.idxmax())
    print(f'{method:>11}: mean {col.mean():.3f} -> {rest.mean():.3f} without {col.idxmax()} (HNS {col.max():.2f}); '
          f'median {col.median():.3f} -> {rest.median():.3f}')
    assert abs(col.mean() - rest.mean()) > abs(col.median() - rest.median())

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3: Table 1's Random comes from other papers' protocol and seeds; ours is 10 games under ours, so
# it sits a little off 0 either way. An HNS within that distance of 0 is "as good as random", not "learned".
measured = pd.read_csv('../data/results/atari_base_choice/random_policy.csv')
for row in measured.itertuples():
    print(f'{row.task}: our random policy {row.mean_return:.1f} ({row.episodes} games), Table 1 Random '
          f"{ref.loc[row.task, 'Random']}: HNS {dr2.human_normalized_score(row.mean_return, row.task):+.4f}")
    human, random_ = ref.loc[row.task, 'Human'], ref.loc[row.task, 'Random']  # by hand, from Table 1's rows
    assert abs(dr2.human_normalized_score(row.mean_return, row.task) - (row.mean_return - random_) / (human - random_)) < 1e-12
