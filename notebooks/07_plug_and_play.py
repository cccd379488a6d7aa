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
TRAIN = False  # small: read the committed runs (data/results/curl_small, ablations_small); True: train here (hours)
torch.manual_seed(SEED)
np.random.seed(SEED)
print(f'dr2_lite {dr2.__version__}, budget {BUDGET!r}')

# %% [markdown]
# # 07 · Plug and play (Fig. 5 in small): CURL, PlayVirtual, PLASTIC and DrM, each with and without DR2
#
# **You will learn** that DR2 is one plug-in (`dr2_lite/plugin.py`) that any agent hands its
# representation to, and how to compare each base with and without it.
#
# **How long:** at `small` (the default) about a minute (69 s measured with two training runs sharing the
# cores, `data/results/notebooks_small/timing.csv`): it reads the committed runs, 2 bases × 2 variants on
# cartpole_swingup at 40k env steps (`data/results/curl_small/` and `data/results/ablations_small/`, whose
# READMEs have the commands), and trains nothing. `TRAIN = True` trains them here instead: 4.6 CPU-hours
# measured (`wall_time.csv` of `data/results/curl_small`, CURL 53-59 min a run, and of
# `data/results/ablations_small`, PlayVirtual 73-89 min); the playvirtual runs are those of notebook 06's
# sweep (`runs/ablations-small`), so only CURL's two (1.9 h) are trained here. The last section reads PLASTIC's
# and DrM's committed runs in the same way (`data/results/plugin_bases_small/`, as many as are in). `ci` trains
# 8 runs of 1000 env steps (a pipeline check): 6 minutes under nbval with two training runs sharing the two
# cores. `full` is a cluster job.

# %% [markdown]
# What each base hands to DR2 (see `docs/implementation-details.md`): the 50-d encoder output `h` that
# its actor and critic read. `z^A` is the online projector of `h`, `z^B` the target projector of the
# target encoder's second view; CURL's positive key and PlayVirtual's prediction targets keep reading
# the unmasked features.

# %%
from dr2_lite.agents import AGENTS

for name in ('curl', 'playvirtual'):
    print(f'{name:>12}: {AGENTS[name].description}')

# %%
from dr2_lite.experiments import final_scores, run_grid

steps = {'ci': 1000, 'small': None, 'full': None}[BUDGET]
seeds = {'ci': [1], 'small': [1], 'full': [1, 2, 3, 4, 5]}[BUDGET]
import pandas as pd

from dr2_lite.results import load_results

if BUDGET == 'small' and not TRAIN:  # the committed runs
    curl_out, pv_out = '../data/results/curl_small/runs', '../data/results/ablations_small/runs'
    evals = pd.concat([load_results(curl_out), load_results(pv_out)], ignore_index=True)
    print(f'read the committed runs in {curl_out} and {pv_out} (TRAIN = True trains them here instead)')
else:
    curl_out = f'../runs/nb07-{BUDGET}'
    pv_out = '../runs/nb07-ci-playvirtual' if BUDGET == 'ci' else f'../runs/ablations-{BUDGET}'  # shared with 06
    evals = pd.concat([run_grid(['curl'], ['base', 'dr2'], ['cartpole_swingup'], seeds, BUDGET, curl_out,
                                env_steps=steps),
                       run_grid(['playvirtual'], ['base', 'dr2'], ['cartpole_swingup'], seeds, BUDGET,
                                pv_out, env_steps=steps)], ignore_index=True)
evals = evals[evals['seed'].isin(seeds) & evals['variant'].isin(['base', 'dr2'])]
table = final_scores(evals)
table

# %%
from dr2_lite.plots import learning_curves

evals['method'] = evals['agent'] + '/' + evals['variant']
fig, ax = learning_curves(evals, hue='method', title=f'plug and play, cartpole_swingup, budget {BUDGET}')

# %% [markdown]
# ## Summary

# %%
for agent, group in table.groupby('agent'):
    scores = group.set_index('variant')['mean']
    print(f"{agent}: base {scores['base']:.1f}, +DR2 {scores['dr2']:.1f} "
          f"(budget {BUDGET!r}, {len(seeds)} seed(s), {int(group['env_step'].max())} env steps)")
scores = dr2.compare.run_scores([curl_out, pv_out])
print(dr2.compare.reading(dr2.compare.compare(scores[scores['seed'].isin(seeds) & scores['variant'].isin(['base', 'dr2'])])))
print(f'{len(seeds)} seed(s) at budget {BUDGET!r} show the plug-in runs on every base; an improvement needs the '
      'interval over seeds above (`python -m dr2_lite power` says how many seeds).')
from dr2_lite.paper import dr2_gap

for r in dr2_gap(['cartpole_swingup']).itertuples():
    print(f"Context: on {r.task} Table 2 itself reports PlayVirtual {r.base_mean:.0f} ± {r.base_std:.0f} and DR2 "
          f"{r.dr2_mean:.0f} ± {r.dr2_std:.0f}" + (', no DR2 gain: a +DR2 gap here is not what the paper predicts '
          'for this task.' if r.within_std else f', a gap of {r.gap:+.0f}.'))

# %% [markdown]
# ## PLASTIC and DrM: the other half of Fig. 5
#
# The paper also adds DR2 to two methods against plasticity loss: PLASTIC on Atari and DrM on DMC (§5.4: "DR2
# ... consistently enhances the performance and sample efficiency of these leading methods"). Here `plastic`
# sits on `drq_eps` and `drm` on `sac`; `docs/implementation-details.md` lists what differs from each paper.
#
# At `small` this section reads the committed runs of `data/results/plugin_bases_small/`. Its README holds the
# plan (fixed before the runs), the commands and how many runs are in. The grid is about 19 CPU-hours, so runs
# are committed as each finishes, and this section shows what is there. First it asks whether each base
# learns at all (its final return against a uniform random policy's). Then it reads DR2 against its base,
# paired by seed, once both have run a seed. `ci` trains base and DR2 of each for 1000 env steps instead: a
# pipeline check.

# %%
from pathlib import Path

for name in ('plastic', 'drm'):
    print(f'{name:>12}: {AGENTS[name].description}')
# plastic's second game was KungFuMaster until its base collapsed there on both seeds (SAM kills the encoder:
# data/results/plugin_bases_small/plastic_diagnosis/); those runs stay committed and are read below too
PLUGIN_TASKS = {'drm': ['cartpole_swingup'], 'plastic': ['RoadRunner', 'Frostbite']}
if BUDGET == 'ci':  # one task each
    PLUGIN_TASKS = {agent: tasks[:1] for agent, tasks in PLUGIN_TASKS.items()}
PLUGIN_SEEDS = [1, 2] if BUDGET == 'small' else seeds  # the plan's seeds at small
if BUDGET == 'small' and not TRAIN:  # the committed runs, as many as are in
    plugin_out = Path('../data/results/plugin_bases_small/runs')
    plugin = load_results(plugin_out) if any(plugin_out.rglob('eval.csv')) else pd.DataFrame(columns=evals.columns)
    print(f'read the committed runs in {plugin_out} (TRAIN = True trains the whole grid here: about 19 CPU-hours)')
else:
    plugin_out = Path(f'../runs/nb07-{BUDGET}-plugin')
    plugin = pd.concat([run_grid([agent], ['base', 'dr2'], tasks, PLUGIN_SEEDS, BUDGET,
                                 plugin_out, env_steps=steps) for agent, tasks in PLUGIN_TASKS.items()],
                       ignore_index=True)
plugin = plugin[plugin['finished'].astype(bool)] if len(plugin) else plugin
planned = [task in PLUGIN_TASKS.get(agent, []) for agent, task in zip(plugin['agent'], plugin['task'])]
print(f'{plugin.loc[planned, "run_dir"].nunique()} finished run(s) of the planned '
      f'{sum(len(t) for t in PLUGIN_TASKS.values()) * 2 * len(PLUGIN_SEEDS)} (2 variants, {len(PLUGIN_SEEDS)} seed(s)) '
      f'at budget {BUDGET!r}, and {plugin.loc[[not p for p in planned], "run_dir"].nunique()} outside the plan')

# %%
from dr2_lite.evaluate import random_policy_returns

COMMITTED_FLOOR = pd.concat([pd.read_csv(f'../data/results/{folder}/random_policy.csv')
                             for folder in ('atari_small', 'cartpole_small')]).set_index('task')['mean_return']


def random_floor(task):
    """The uniform random policy's mean return: the committed one (10 episodes; ``python -m dr2_lite report``
    writes it), else measured here."""
    if task in COMMITTED_FLOOR:
        return float(COMMITTED_FLOOR[task])
    return float(random_policy_returns(task, {'ci': 1, 'small': 5, 'full': 10}[BUDGET], seed=SEED).mean())


final_plugin = final_scores(plugin) if len(plugin) else pd.DataFrame()
for r in final_plugin.itertuples(index=False):
    floor = random_floor(r.task)
    print(f'{r.agent}/{r.variant} on {r.task}: final return {r.mean:.1f} over {r.seeds} seed(s) at '
          f'{int(r.env_step)} env steps; the random policy {floor:.1f}'
          + (' (ci: a pipeline check, too short to learn)' if BUDGET == 'ci' else
             ': above it' if r.mean > floor else ': NOT above it, so this base does not learn here (yet)'))
in_grid = set(map(tuple, final_plugin[['agent', 'task']].values)) if len(final_plugin) else set()
for agent, tasks in PLUGIN_TASKS.items():
    for task in tasks:
        if (agent, task) not in in_grid:
            print(f'{agent} on {task}: no finished run yet')

# %%
pairs = None
if len(plugin):
    plugin_scores = dr2.compare.run_scores([plugin_out])
    plugin_scores = plugin_scores[plugin_scores['seed'].isin(PLUGIN_SEEDS)]
    seeds_of = plugin_scores.groupby(['agent', 'task', 'variant'])['seed'].agg(set)
    shared = {key for key in {k[:2] for k in seeds_of.index}  # (agent, task) whose base and DR2 share a seed
              if seeds_of.get((*key, 'base'), set()) & seeds_of.get((*key, 'dr2'), set())}
    paired = plugin_scores[[(a, t) in shared for a, t in zip(plugin_scores['agent'], plugin_scores['task'])]]
    if len(paired):
        pairs = dr2.compare.compare(paired)
        print(dr2.compare.reading(pairs))
if pairs is None:
    print('No base and its DR2 have both finished a seed yet: nothing to pair, so no reading of DR2 here.')
print(f'{len(PLUGIN_SEEDS)} seed(s) per arm at {BUDGET!r}: with two, the interval is too wide to call a gain. '
      'The paper reports a gain on every base (Fig. 5).')

# %% [markdown]
# Is DR2's RR term doing anything on each base? Eq. (2) divides each dimension by its norm over the batch
# without subtracting its mean, so when the representation's batch mean swamps its spread every `|C_ij|`
# goes to 1. There the RR gradient vanishes (a cosine is flat at 1) and the term does nothing. The cell reads
# each DR2 run's logged mean `|C_ij|` over the last fifth of its agent steps
# (`data/results/plugin_bases_small/rr_saturation/` shows how SAM does this to `plastic`).

# %%
from dr2_lite.results import SATURATED_OFFDIAG, read_csv, rr_saturation

for run_dir in sorted(plugin.loc[plugin['variant'] == 'dr2', 'run_dir'].unique()) if len(plugin) else []:
    train_log = read_csv(Path(run_dir) / 'train.csv')
    parts = rr_saturation(run_dir, train=train_log)
    if parts is None:
        print(f'{run_dir}: no update logged the RR loss (too short a run)')
        continue
    last = parts.iloc[-1]
    # by hand: the median over the updated rows from the last part's first agent step on
    updated = train_log[train_log['updates'] > 0]
    assert last['median'] == updated.loc[updated['agent_step'] >= last['first'], 'rr_mean_abs_offdiag'].median()
    name = f"{updated['agent'].iloc[0]} + DR2 on {updated['task'].iloc[0]} seed {updated['seed'].iloc[0]}"
    print(f"{name}: mean |C_ij| {last['median']:.5f} over the last fifth of its agent steps: "
          + (f'saturated (over {SATURATED_OFFDIAG}), so the RR term does nothing here' if last['saturated']
             else 'not saturated'))

# %%
if len(plugin):
    plugin['method'] = plugin['agent'] + '/' + plugin['variant']
    for task, group in plugin.groupby('task'):
        fig, ax = learning_curves(group, hue='method', title=f'{task}, budget {BUDGET}')
        ax.axhline(random_floor(task), color='grey', ls='--', label='random policy')
        ax.legend()

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
#
# 1. **Same sign?** Compute DR2's final-return difference from its base for each base. *Predict first:* if
#    DR2 helps "any" base, both differences share a sign; with one seed, what would a shared sign prove?
# 2. **What the plug-in costs.** From each run folder's logs (`dr2_lite.results.run_wall_time`), compute the
#    wall time of each `+DR2` run over its base's. Which base pays more for DR2, and why might it (look at
#    what each base's own auxiliary loss already computes)?
# 3. **Above the floor, when?** For each run, find the first evaluation whose return is at least twice a
#    uniform-random policy's mean return on the task.

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1: a shared sign over two bases and one seed is two coin flips: it proves nothing either way.
diffs = {agent: g.set_index('variant')['mean'] for agent, g in table.groupby('agent')}
diffs = {agent: m['dr2'] - m['base'] for agent, m in diffs.items()}
print(', '.join(f'{a}: DR2 - base {d:+.1f}' for a, d in diffs.items()))
print('same sign' if len({np.sign(d) for d in diffs.values()}) == 1 else 'opposite signs')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2: the ratio is measured in this run folder on this machine; compare ratios, not seconds.
from pathlib import Path

from dr2_lite.results import run_wall_time

walls = {}
for (agent, variant), g in evals.groupby(['agent', 'variant']):
    walls[agent, variant] = np.mean([run_wall_time(d)['total_s'] for d in g['run_dir'].unique()])
    for d in g['run_dir'].unique():  # by hand: every training episode's wall_s plus the evaluation at step 0
        train_rows, eval_rows = pd.read_csv(Path(d) / 'train.csv'), pd.read_csv(Path(d) / 'eval.csv')
        timed = 'eval_s' in eval_rows and eval_rows['eval_s'].notna().all()  # runs older than eval_s: 0
        by_hand = train_rows['wall_s'].sum() + (eval_rows.loc[eval_rows['env_step'] == 0, 'eval_s'].sum() if timed else 0)
        assert abs(run_wall_time(d)['total_s'] - by_hand) < 0.06
for agent in sorted({a for a, _ in walls}):
    ratio = walls[agent, 'dr2'] / walls[agent, 'base']
    print(f'{agent}: +DR2 run took {ratio:.2f}x its base here')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3
from dr2_lite.evaluate import random_policy_returns

floor = float(random_policy_returns('cartpole_swingup', {'ci': 1, 'small': 5, 'full': 10}[BUDGET], seed=SEED).mean())
for method, g in evals.sort_values('env_step').groupby('method'):
    above = g[g['episode_return'] >= 2 * floor]
    print(f'{method}: ' + (f"first at least 2x the random floor ({floor:.1f}) at env step {int(above['env_step'].iloc[0])}"
                           if len(above) else f'never at 2x the random floor ({floor:.1f}) in this run'))
