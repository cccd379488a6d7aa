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
# # 01 · Dimensional redundancy in a trained agent's representation
#
# **You will learn** what redundancy in a representation is and how to see and measure it: the paper's
# Fig. 1 picture (samples × dimensions as an RGB image), the correlation matrix, and two statistics
# (mean |off-diagonal correlation| and effective rank), for a pixel SAC agent and the same agent with DR2.
#
# **How long:** at `small` (the default) nothing is trained: the two agents shipped in `data/agents/` (`sac`
# and `sac + DR2` on `cartpole_swingup`, seed 10, 40k env steps; `data/agents/README.md` gives the command
# that trained each) load in seconds, then 1000 observations are collected and encoded: about two minutes (127 s
# measured from a fresh clone with two training runs sharing the cores, `data/results/notebooks_small/timing.csv`). `TRAIN = True` trains
# them here instead (about 1-2 hours each at `small`; shared with notebooks 00, 02, 05 and 09 through
# `runs/trained/<budget>/`: whichever trains first, the others load). `ci` trains both for 2000 env steps
# first, about 3 minutes, unless another notebook already did: far too little to show what a trained
# representation looks like, enough to run every step. `full` trains at that budget.
#
# A representation $h \in \mathbb{R}^{50}$ is *redundant* when several dimensions carry the same
# information: their values move together over observations, so the correlation matrix has large
# off-diagonal entries and the variance concentrates in few directions (low effective rank).

# %%
from dr2_lite import analysis
from dr2_lite.envs import make_env
from dr2_lite.experiments import trained_agents

agents = trained_agents(BUDGET, seed=SEED, runs='../runs/trained', train=TRAIN)  # prints where each agent comes from
env = make_env('cartpole_swingup', seed=SEED)
n_obs = {'ci': 200, 'small': 1000, 'full': 1000}[BUDGET]
frames = analysis.collect_observations(agents['base'], env, n_obs, seed=SEED)
embeddings = {v: analysis.encode(a, frames) for v, a in agents.items()}
print({v: z.shape for v, z in embeddings.items()})

# %% [markdown]
# ## Fig. 1: embeddings as an image
#
# Rows are observations, and each pixel packs three consecutive dimensions into (R, G, B), each scaled
# to [0, 1] over the samples. Columns whose colours change together down the image are dimensions that
# repeat each other.

# %%
from dr2_lite.plots import embedding_images

fig, axes = embedding_images({f'sac/{v}': analysis.embedding_image(z) for v, z in embeddings.items()})

# %% [markdown]
# ## Derive the statistics, then check them against the library
#
# The Pearson correlation between dimensions $i, j$ over $N$ samples is the centred cross-correlation
# of notebook 03 with $z^A = z^B = z$. The effective rank is $\exp(H(p))$ with $p$ the normalised
# singular values of the centred embeddings.

# %%
z = embeddings['base'].astype(np.float64)
centred = z - z.mean(0)
norms = np.sqrt((centred ** 2).sum(0))
corr = (centred / np.where(norms > 0, norms, 1)).T @ (centred / np.where(norms > 0, norms, 1))
np.testing.assert_allclose(corr, analysis.correlation_matrix(z), atol=1e-10)
s = np.linalg.svd(centred, compute_uv=False)
p = s / s.sum()
p = p[p > 0]
np.testing.assert_allclose(np.exp(-(p * np.log(p)).sum()), analysis.effective_rank(z))
torch.testing.assert_close(torch.tensor(corr), dr2.cross_correlation(torch.tensor(z), torch.tensor(z), center=True),
                           atol=1e-6, rtol=1e-6)

# %%
from dr2_lite.plots import correlation_heatmaps

fig, axes = correlation_heatmaps({f'sac/{v}': analysis.correlation_matrix(z) for v, z in embeddings.items()})

# %%
import pandas as pd

stats = pd.DataFrame({f'sac/{v}': analysis.redundancy_stats(z) for v, z in embeddings.items()}).T
stats

# %% [markdown]
# ## `h` is not `z`: what DR2's loss decorrelates
#
# Everything above reads $h$, the 50-d representation the policy reads. DR2's RR loss (Eq. 1, notebook 03)
# acts on $z$, the *projector's* output computed from $h$. Decorrelating $z$ decorrelates $h$ only
# indirectly, through the encoder's gradient, and a projector can absorb most of it.
#
# **Predict first:** if DR2's RR loss drives $z$'s mean |off-diagonal correlation| close to 0, how much
# lower do you expect $h$'s to be than the base agent's?
#
# The shipped DR2 policy holds its online projector (`export_policy` keeps it), so the next cell draws the
# three matrices side by side from the pixel agents themselves: the base's `h`, DR2's `h` and DR2's `z`, on
# the same observations. (A policy file exported without the projector, as the package's first ones were,
# falls back to the confounder lab's committed 5-seed measurement, state vectors rather than pixels, and
# says so.)

# %%
from dr2_lite import lab_diagnostics
from dr2_lite.augment import center_crop

if agents['dr2'].shipped and not agents['dr2'].policy_has_projector:
    lab = pd.read_csv('../data/results/lab_small/correlation.csv')
    summary_hz = lab[lab['method'].isin(['base', 'dr2'])].groupby(['method', 'of'])['mean_abs_offdiag'].agg(
        ['mean', 'min', 'max', 'count'])
    display(summary_hz)
    hz = {f'{m}: {o}': row['mean'] for (m, o), row in summary_hz.iterrows()}
    hz_source = 'the confounder lab (data/results/lab_small/correlation.csv, 5 seeds each)'
else:
    obs = center_crop(torch.from_numpy(np.ascontiguousarray(frames)), 84).float()
    mats = {'base: h': lab_diagnostics.correlations(agents['base'], obs)['h'],
            **{f'dr2: {k}': c for k, c in lab_diagnostics.correlations(agents['dr2'], obs).items()}}
    fig, axes = correlation_heatmaps(mats)
    hz = {k: lab_diagnostics.mean_abs_offdiagonal(c) for k, c in mats.items()}
    hz_source = f"the pixel agents {'shipped' if agents['dr2'].shipped else 'trained here'} ({n_obs} observations)"
print(f'mean |off-diagonal correlation| from {hz_source}: ' + ', '.join(f'{k} {v:.3f}' for k, v in hz.items()))
print(f"DR2's z is {hz['dr2: h'] / hz['dr2: z']:.1f}x less correlated than its h; its h is "
      f"{hz['dr2: h'] / hz['base: h']:.2f}x the base's h.")

# %% [markdown]
# ## Summary

# %%
trained = agents['base'].train_config
source = 'shipped in data/agents' if agents['base'].shipped else 'trained here'
print(f'{n_obs} observations of cartpole_swingup; agents trained at budget {trained.budget!r} '
      f'({trained.env_steps} env steps, seed {trained.seed}; {source})')
for name, row in stats.iterrows():
    print(f"  {name}: mean |off-diagonal corr| {row['mean_abs_offdiag_corr']:.3f}, "
          f"effective rank {row['effective_rank']:.1f} of {int(row['dims'])}, dead dims {int(row['dead_dims'])}")
values = stats['mean_abs_offdiag_corr']
if values.max() - values.min() < 0.1 * values.max():
    print(f'The two are within 10 % of each other ({values.min():.3f} to {values.max():.3f}): no difference in '
          'redundancy to read here. One seed and one task.')
else:
    print(f'Lower redundancy here: {values.idxmin()}. One seed and one task: a description of these two agents, '
          'not a general claim.')

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
#
# 1. **Perfect redundancy.** Build a 50-d "representation" whose dimensions are 5 signals each repeated 10
#    times (plus a little noise). *Predict first:* its effective rank and mean |off-diagonal correlation|.
#    Check with `analysis.redundancy_stats`.
# 2. **Scale does not hide redundancy.** Multiply each dimension of the base agent's embeddings by its own
#    random positive factor. Which of the two statistics changes, and why (look at how each is defined)?
# 3. **How many observations?** Recompute the base agent's mean |off-diagonal correlation| from the first
#    50, 100 and all observations. Independent noise dimensions would give about $\sqrt{2/(\pi N)}$ at $N$
#    samples: how far above that floor is the agent at each size?

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1: 5 independent signals span 5 directions, so the effective rank is a little above 5 (the 45
# small noise directions add to the entropy); each dimension has 9 near-copies among its 49 partners, and
# the 40 others are correlated only by sampling noise, about sqrt(2 / (pi N)) each (exercise 3).
rng = np.random.default_rng(SEED)
n_copies = 1000
copies = np.repeat(rng.normal(size=(n_copies, 5)), 10, axis=1) + 0.01 * rng.normal(size=(n_copies, 50))
copy_stats = analysis.redundancy_stats(copies)
expected = (9 + 40 * np.sqrt(2 / (np.pi * n_copies))) / 49
print(f"effective rank {copy_stats['effective_rank']:.2f}; mean |off-diag corr| {copy_stats['mean_abs_offdiag_corr']:.3f} "
      f"(expected {expected:.3f})")
assert 5.0 < copy_stats['effective_rank'] < 7.0
assert abs(copy_stats['mean_abs_offdiag_corr'] - expected) < 0.01

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2: the correlation divides each dimension by its own spread, so it does not move; the effective
# rank uses the singular values of the raw embeddings, so loud dimensions dominate them and it moves.
z_base = embeddings['base'].astype(np.float64)
scaled = z_base * np.random.default_rng(SEED).uniform(0.1, 10.0, size=z_base.shape[1])
before_s, after_s = analysis.redundancy_stats(z_base), analysis.redundancy_stats(scaled)
print(f"mean |off-diag corr| {before_s['mean_abs_offdiag_corr']:.3f} -> {after_s['mean_abs_offdiag_corr']:.3f}; "
      f"effective rank {before_s['effective_rank']:.2f} -> {after_s['effective_rank']:.2f}")
assert abs(before_s['mean_abs_offdiag_corr'] - after_s['mean_abs_offdiag_corr']) < 1e-9
assert abs(before_s['effective_rank'] - after_s['effective_rank']) > 1e-3

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3: the noise floor falls as 1 / sqrt(N); an agent's correlations are a property of what it
# encodes, so they settle near their value as N grows and stay well above the floor.
for n in (50, 100, len(z_base)):
    measured = analysis.redundancy_stats(z_base[:n])['mean_abs_offdiag_corr']
    floor = np.sqrt(2 / (np.pi * n))
    print(f'N = {n:4d}: mean |off-diag corr| {measured:.3f}, independent-noise floor {floor:.3f}')
noise_only = analysis.redundancy_stats(np.random.default_rng(SEED).normal(size=(len(z_base), 50)))
assert abs(noise_only['mean_abs_offdiag_corr'] - np.sqrt(2 / (np.pi * len(z_base)))) < 0.01
