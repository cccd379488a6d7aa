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
from dr2_lite.catalogue import SHIPPED_SEED

SEED = SHIPPED_SEED  # the shipped agents' seed (data/agents: a pair of the pre-registered comparison)
BUDGET = dr2.budget()  # DR2_BUDGET=ci|small|full; default small
TRAIN = False  # small: load the agents shipped in data/agents; True: train them here (1-2 h). ci/full always train
torch.manual_seed(SEED)
np.random.seed(SEED)
print(f'dr2_lite {dr2.__version__}, budget {BUDGET!r}')

# %% [markdown]
# # 02 · Dimensional confounders: when removing dimensions helps
#
# **You will learn** what a *dimensional confounder* is (a dimension whose presence makes the decision
# worse), how to plant one in a toy problem and detect it by zeroing dimensions, and then the paper's
# Fig. 2 experiment: a trained agent evaluated with random subsets of its representation zeroed at test
# time. Some masked agents beating the unmasked one is the paper's evidence for confounders.
#
# **How long:** at `small` (the default) the agents shipped in `data/agents/` (`sac` and `sac + DR2` on
# `cartpole_swingup`, seed 10, 40k env steps; `data/agents/README.md` gives the command that trained each)
# load in seconds, and their Fig. 2 sweep (10 masks, 2 episodes per mask, and the noise band) is read from
# `data/results/notebook_tables_small/` (made by `scripts/notebook_tables_small.py`, 3 minutes of pixel
# episodes): about half a minute in all (24 s measured from a fresh clone with two training runs sharing the cores,
# `data/results/notebooks_small/timing.csv`). `TRAIN = True` trains the agents here first (1-2 hours each,
# shared with notebooks 00, 01, 05 and 09) and evaluates them under the masks here.
# `ci` about 2 minutes (the agents trained for 2000 env steps, 1 episode per mask); `full` trains and
# evaluates more.

# %% [markdown]
# ## A toy with a planted confounder
#
# A linear model reads 4 informative dimensions and 4 dimensions that are pure noise but, in the small
# training set, happen to correlate with the target. Fitted on that set, the model leans on the noise
# dimensions; on fresh data they only add error. Zeroing them at test time *lowers* the error.

# %%
rng = np.random.default_rng(SEED)
def make(n, spurious):
    signal, noise = rng.normal(size=(n, 4)), rng.normal(size=(n, 4))
    y = signal.sum(1) + rng.normal(scale=0.5, size=n)
    if spurious:  # in the training set the noise dims echo the target
        noise += 0.8 * y[:, None]
    return np.hstack([signal, noise]), y

x_train, y_train = make(40, spurious=True)
x_test, y_test = make(2000, spurious=False)
w, *_ = np.linalg.lstsq(x_train, y_train, rcond=None)

def test_error(keep):
    return float(np.mean((x_test @ (w * keep) - y_test) ** 2))

full = test_error(np.ones(8))
no_noise = test_error(np.r_[np.ones(4), np.zeros(4)])
print(f'test MSE unmasked {full:.2f}; with the 4 confounding dims zeroed {no_noise:.2f}')
assert no_noise < full

# %% [markdown]
# Random masks make the same point without knowing which dimensions are bad: zero 25 % of the dimensions
# at random, many times, and look at how the error spreads around the unmasked model's.

# %%
from dr2_lite import analysis

masks = analysis.random_masks(8, 0.25, 30, seed=SEED)
errors = np.array([test_error(m) for m in masks])
better = masks[errors < full]
print(f'{(errors < full).sum()} of {len(masks)} random masks beat the unmasked model;')
print(f'those masks zeroed noise dims {better[:, 4:].size - better[:, 4:].sum():.0f} times and informative dims '
      f'{better[:, :4].size - better[:, :4].sum():.0f} times')

# %% [markdown]
# ## Fig. 2 on trained agents
#
# `dr2.analysis.masked_evaluation` evaluates an agent with a fixed random subset of its 50 representation
# dimensions zeroed (on top of DR2's own mask), for several mask ratios, on the same seeded episodes. It also
# evaluates the *unmasked* agent on a few other episode seeds (`unmasked_repeats`): how much its return moves
# between evaluations is the noise band. A mask that "beats" the unmasked agent by less than that band
# beats it by luck of the episodes, not by removing a confounder.
#
# **Predict first:** how many of the random masks will beat the unmasked agent on the same episodes, and
# how many will still beat it once they must clear the whole band? Do you expect DR2's agent (whose mask
# already weighs its dimensions) to gain more or less from random masking than the base?

# %%
import pandas as pd

from dr2_lite.experiments import notebook_table, trained_agents

agents = trained_agents(BUDGET, seed=SEED, runs='../runs/trained', train=TRAIN)  # prints where each agent comes from
settings = analysis.MASKED_EVALUATION_SETTINGS[BUDGET]
masked = notebook_table('masked_evaluation', BUDGET, TRAIN, SEED)  # at small: the shipped agents' sweep, committed
if masked is None:
    masked = analysis.masked_evaluations(agents, BUDGET, seed=SEED)
masked.groupby(['agent', 'ratio'])['episode_return'].agg(['mean', 'min', 'max', 'count'])

# %%
from dr2_lite.plots import masked_evaluation_scatter

fig, ax = masked_evaluation_scatter(masked)

# %% [markdown]
# ## Summary

# %%
trained = agents['base'].train_config
source = 'shipped in data/agents' if agents['base'].shipped else 'trained here'
print(f"agents trained at budget {trained.budget!r} ({trained.env_steps} env steps; {source}); masks evaluated "
      f"over {settings['episodes']} episode(s) each")
from scipy.stats import binom

for name, group in masked.groupby('agent'):
    unmasked = group.loc[group['ratio'] == 0, 'episode_return']
    masked_rows = group[group['ratio'] > 0]
    paired, beyond = int(masked_rows['beats_unmasked'].sum()), int(masked_rows['beats_band'].sum())
    print(f"  {name}: unmasked return {unmasked.iloc[0]:.1f} on the masks' episodes, {unmasked.min():.1f} to "
          f"{unmasked.max():.1f} over {len(unmasked)} evaluations; of {len(masked_rows)} random masks {paired} "
          f"beat the first, {beyond} clear the whole band")
    # Many masks, one band: if masking did nothing, a masked return and the k unmasked ones would be
    # exchangeable draws, so each mask would clear the band with probability 1/(k + 1) by luck alone; the
    # count of masks that do is then about binomial (treating the masks as independent, which they are not
    # quite: they share their episodes).
    k, n = len(unmasked), len(masked_rows)
    p_luck = 1 / (k + 1)
    p_value = float(binom.sf(beyond - 1, n, p_luck)) if beyond else 1.0
    print(f'    by luck alone: with {n} masks against a band of {k} unmasked evaluations, a mask that does '
          f'nothing clears it with probability {p_luck:.2f}, so about {n * p_luck:.1f} of {n} would, and '
          f'{beyond} or more with probability {p_value:.2f}')
    if beyond == 0:
        print(f'    reading: no random mask beats {name} by more than its evaluation noise; this run shows no '
              'confounder that zeroing removes.')
    elif p_value > 0.05:
        print(f'    reading: {beyond} of {n} masks clear the band, no more than luck alone plausibly gives '
              f'(p {p_value:.2f}): no evidence of a confounder that zeroing removes (one agent, '
              f'{settings["episodes"]} episode(s) per mask).')
    else:
        print(f'    reading: {beyond} of {n} masks clear the band, more than luck alone would give (p {p_value:.2f}): '
              f'a hint for this one agent ({settings["episodes"]} episode(s) per mask), not evidence about a method.')

# %% [markdown]
# The "by luck alone" line is the catch in picking the best of many masks: the more masks one evaluates,
# the more of them clear any band by luck. The paper's Fig. 2 reads a distribution over many
# masks for this reason; a handful of wins out of many masks is what chance alone gives.

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
#
# 1. **Does more data fix it?** Refit the toy's linear model on 40, 200, 1000 and 10000 training samples
#    (still with the spurious echo) and compare the test error with and without the confounding dims zeroed.
#    *Predict first:* does the benefit of zeroing vanish as the training set grows?
# 2. **Which ratio?** In the toy, draw 30 random masks at each ratio 1/8, 1/4 and 1/2 and count how many beat
#    the unmasked model. Why does the share fall as the ratio grows?
# 3. **Wins per ratio.** From the agents' `masked` table, count per agent and ratio the masks that beat the
#    unmasked return on the same episodes and those that clear the whole noise band.

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1: the echo is a property of the training distribution, not of its size: every training set
# carries it, so least squares keeps weight on the noise dims and zeroing them keeps helping. More data
# cures overfitting, not a confounder.
gains = {}
for n in (40, 200, 1000, 10000):
    xs, ys = make(n, spurious=True)
    wn, *_ = np.linalg.lstsq(xs, ys, rcond=None)
    err = lambda keep: float(np.mean((x_test @ (wn * keep) - y_test) ** 2))  # noqa: E731
    gains[n] = err(np.ones(8)) - err(np.r_[np.ones(4), np.zeros(4)])
    print(f'n = {n:5d}: weight on the noise dims {np.abs(wn[4:]).mean():.2f}; zeroing them lowers the test MSE by '
          f'{gains[n]:.3f}')
assert all(g > 0 for g in gains.values())

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2: a larger mask is more likely to also zero informative dims, and each informative dim carries
# a quarter of the signal.
for ratio in (1 / 8, 1 / 4, 1 / 2):
    ms = analysis.random_masks(8, ratio, 30, seed=SEED)
    wins = int(sum(test_error(m) < full for m in ms))
    print(f'ratio {ratio:.3f}: {wins} of 30 random masks beat the unmasked model')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3, counted by hand from the returns and checked against the table's flags
per_ratio = masked[masked['ratio'] > 0].groupby(['agent', 'ratio'])[['beats_unmasked', 'beats_band']].sum()
display(per_ratio.astype(int))
for (name, ratio), row in per_ratio.iterrows():
    group = masked[masked['agent'] == name]
    unmasked = group.loc[group['ratio'] == 0, 'episode_return']
    returns = group.loc[group['ratio'] == ratio, 'episode_return']
    assert row['beats_unmasked'] == (returns > unmasked.iloc[0]).sum()  # the same episodes as the masks
    assert row['beats_band'] == (returns > unmasked.max()).sum()  # above every unmasked evaluation
