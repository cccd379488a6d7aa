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
TRAIN = False  # small: read the committed runs of data/results/ablations_small; True: train them here (hours)
torch.manual_seed(SEED)
np.random.seed(SEED)
print(f'dr2_lite {dr2.__version__}, budget {BUDGET!r}')

# %% [markdown]
# # 06 · Ablations (Fig. 4 in small): base, DR2, DR2 w/o RR, DR2 w/o mask
#
# **You will learn** how to run the paper's ablation on a DMC task and how much a small budget can say.
# The paper ablates on PlayVirtual (finger_spin, reacher_easy, ball_in_cup_catch, 5 seeds, 100k steps);
# the same grid runs here on any agent through `dr2.experiments.run_grid`.
#
# **How long:** at `small` (the default) about a minute (67 s measured with two training runs sharing the
# cores, `data/results/notebooks_small/timing.csv`): it reads the committed runs of
# `data/results/ablations_small/` (playvirtual on cartpole_swingup, 4 variants x 2 seeds at 40k env steps;
# its README has the commands) and trains nothing. `TRAIN = True` trains that grid here instead: about 11
# CPU-hours (73-91 min per run on one core of an Intel Xeon, `data/results/ablations_small/wall_time.csv`;
# 5-6 hours with two runs at a time on 2 cores), best started in the background with the sweep below (same
# folder; the notebook then only reads the finished runs). `ci` about 3 minutes (4 sac runs of 1000 env
# steps: a pipeline check); `full` the paper's grid, a cluster job.
#
# ```
# python -m dr2_lite sweep --out runs/ablations-small --agents playvirtual \
#     --variants base,dr2,dr2_no_rr,dr2_no_mask --tasks cartpole_swingup --seeds 1-2 --budget small
# ```

# %%
from dr2_lite.experiments import final_scores, run_grid

grid = {'ci': dict(agents=['sac'], tasks=['cartpole_swingup'], seeds=[1], env_steps=1000),
        'small': dict(agents=['playvirtual'], tasks=['cartpole_swingup'], seeds=[1, 2], env_steps=None),
        'full': dict(agents=['playvirtual'], tasks=['finger_spin', 'reacher_easy', 'ball_in_cup_catch'],
                     seeds=[1, 2, 3, 4, 5], env_steps=None)}[BUDGET]
variants = ['base', 'dr2', 'dr2_no_rr', 'dr2_no_mask']
from dr2_lite.results import load_results

if BUDGET == 'small' and not TRAIN:  # the committed runs, made by the sweep below
    out = '../data/results/ablations_small/runs'
    evals = load_results(out)
    print(f'read the committed runs in {out} (TRAIN = True trains them here instead)')
else:
    out = '../runs/nb06-ci' if BUDGET == 'ci' else f'../runs/ablations-{BUDGET}'  # small/full: the sweep's folder
    evals = run_grid(grid['agents'], variants, grid['tasks'], grid['seeds'], BUDGET, out, env_steps=grid['env_steps'])
table = final_scores(evals)
table

# %% [markdown]
# ## Each variant against the base, seed by seed
#
# The table's means hide which seeds they come from. A variant and its base trained on the same seeds
# are compared by the per-seed difference of their final returns: its mean, a 95 % t interval over the
# seeds (`mean ± t_{n-1} · sd / sqrt(n)`), how many seeds went each way, and how many seeds that spread
# would need to detect the difference seen at 80 % power (`dr2.compare`, `python -m dr2_lite compare RUNS`).
# With one seed there is a difference and no comparison; with two, `t_{0.975, 1} = 12.7` makes the interval
# about nine times the spread of the two differences.

# %%
paired = dr2.compare.compare(dr2.compare.run_scores(out))
print(dr2.compare.reading(paired))

# %% [markdown]
# **Predict first:** before reading the table, rank the four variants. Then look at what the paper itself
# reports on the task(s) this budget runs (next cell): if Table 2 shows no DR2 gain there, which ranking
# would you expect from two seeds at 40 % of its env steps?

# %%
from dr2_lite.paper import dr2_gap

for r in dr2_gap(grid['tasks']).itertuples():
    print(f"Table 2 (DMC-100k, 5 seeds), {r.task}: PlayVirtual {r.base_mean:.0f} ± {r.base_std:.0f}, "
          f"DR2 {r.dr2_mean:.0f} ± {r.dr2_std:.0f}: " + ('the paper shows no DR2 gain on this task (the gap is '
          'inside one std)' if r.within_std else f'the paper shows a gap of {r.gap:+.0f}'))

# %%
from dr2_lite.evaluate import random_policy_returns
from dr2_lite.plots import learning_curves_by_task

floors = {t: float(random_policy_returns(t, {'ci': 1, 'small': 5, 'full': 10}[BUDGET], seed=SEED).mean())
          for t in grid['tasks']}  # a uniform random policy's mean return: the floor every curve is read against
fig, axes = learning_curves_by_task(evals, title=f"ablations, budget {BUDGET}", floors=floors, show_seeds=True)

# %% [markdown]
# ## What the DR2 terms did to the representation
#
# Each update logs the RR loss's mean |off-diagonal C| (0 is a fully decorrelated projector output) and the
# mask's min/mean/max (`train.csv`). Their last logged values per run show how far each variant moved: the
# variant without RR logs no C, the one without the mask no mask weights, the base neither.

# %%
from dr2_lite.results import load_results

logs = load_results(out, kind='train')
dr2_cols = [c for c in ('rr_mean_abs_offdiag', 'mask_min', 'mask_mean', 'mask_max') if c in logs]
at_end = logs.groupby(['agent', 'variant', 'task', 'seed'])[dr2_cols].last().dropna(how='all')  # last logged
at_end

# %% [markdown]
# ## Summary

# %%
print(f"budget {BUDGET!r}, {len(grid['seeds'])} seed(s), final env step {int(table['env_step'].max())}:")
for row in table.itertuples():
    std = '' if np.isnan(row.std) else f' ± {row.std:.1f}'
    print(f'  {row.agent}/{row.variant} on {row.task}: {row.mean:.1f}{std}')
for r in paired.itertuples():
    if r.n < 2:
        print(f'  {r.other} - base: {r.mean:+.1f} on one seed: no comparison across seeds')
    else:
        need = '' if np.isnan(r.seeds_needed) else f'; {int(r.seeds_needed)} seeds would detect {r.effect:.1f} at 80 % power'
        print(f'  {r.other} - base: {r.mean:+.1f}, 95 % t interval [{r.t_low:+.1f}, {r.t_high:+.1f}] over {r.n} '
              f'paired seeds ({r.verdict}){need}')
for (agent, variant), runs in at_end.groupby(level=['agent', 'variant']):
    parts = []
    logged = [c for c in dr2_cols if runs[c].notna().any()]
    if 'rr_mean_abs_offdiag' in logged:
        parts.append(f"mean |off-diagonal C| {runs['rr_mean_abs_offdiag'].mean():.2f}")
    if 'mask_mean' in logged:
        parts.append(f"mask weights in [{runs['mask_min'].min():.2f}, {runs['mask_max'].max():.2f}], "
                     f"mean {runs['mask_mean'].mean():.2f}")
    print(f'  {agent}/{variant} at the end ({len(runs)} run(s)): ' + '; '.join(parts))

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
#
# 1. **Seeds against variants.** For each variant, list its final return per seed. Is the spread between
#    seeds of one variant larger than the gaps between the variants' means?
# 2. **What each ablation isolates.** `dr2 - dr2_no_rr` is what the RR loss adds on top of the mask, and
#    `dr2 - dr2_no_mask` what the mask adds on top of the RR loss. Compute both, with the number of seeds
#    beside them.
# 3. **A confound in Fig. 4.** `dr2` and `dr2_no_rr` start with every mask weight at 0.5, so their actor and
#    critic read half-size features; `base` and `dr2_no_mask` do not. Check this in the first logged
#    `mask_mean` of each variant, and name the ablation that would remove the confound
#    (`docs/implementation-details.md`, row "Mask parameterisation").

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1
final = evals.sort_values('env_step').groupby(['variant', 'seed'])['episode_return'].last().unstack('seed')
display(final.round(1))
within = (final.max(axis=1) - final.min(axis=1)).max()
between = final.mean(axis=1).max() - final.mean(axis=1).min()
if final.shape[1] < 2:
    print('one seed per variant: no spread between seeds to compare with')
else:
    print(f'largest spread between seeds of one variant {within:.1f}; largest gap between variant means '
          f'{between:.1f}: ' + ('the seeds differ more than the variants' if within >= between else
                                'the variants differ more than the seeds, over only a few seeds'))

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2: the same paired comparison, with the ablation in the base's place
from dr2_lite.stats import PairingError, paired_comparison

per_seed = final.to_dict(orient='index')  # variant -> {seed: final return}
for other, what in (('dr2_no_rr', 'the RR loss'), ('dr2_no_mask', 'the mask')):
    diff = np.mean([per_seed['dr2'][s] - per_seed[other][s] for s in per_seed['dr2']])
    try:
        c = paired_comparison(per_seed[other], per_seed['dr2'])
        print(f'dr2 - {other} = {c.mean:+.1f} [{c.t_low:+.1f}, {c.t_high:+.1f}] over {c.n} seeds: what {what} adds')
        assert abs(c.mean - diff) < 1e-9  # the paired mean is the mean of the per-seed differences
    except PairingError as err:
        print(f'dr2 - {other} = {diff:+.1f}: what {what} adds; {err}')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3: the variants with a mask log mask_mean from their first update on, at 0.5; the others log
# none. `--dr2-set mask_scale=2` starts every weight at 1, so a masked agent starts with the base's features.
first_mask = logs.dropna(subset=['rr_loss', 'mask_mean'], how='all').groupby('variant')['mask_mean'].first()
print(first_mask.round(3).to_string())
for v in ('dr2', 'dr2_no_rr'):
    assert abs(first_mask[v] - 0.5) < 0.05, (v, first_mask[v])
assert first_mask.reindex(['base', 'dr2_no_mask']).isna().all()
