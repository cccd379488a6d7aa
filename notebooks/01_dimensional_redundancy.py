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
# and `sac + DR2` on `cartpole_swingup`, seed 1, 40k env steps; `data/agents/README.md` gives the command
# that trained each) load in seconds, then 1000 observations are collected and encoded: under 2 minutes (102 s
# measured from a fresh clone, `data/results/notebooks_small/timing.csv`). `TRAIN = True` trains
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

agents = trained_agents(BUDGET, runs='../runs/trained', train=TRAIN)  # prints where each agent comes from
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
# ## Summary

# %%
trained = agents['base'].train_config
source = 'shipped in data/agents' if agents['base'].shipped else 'trained here'
print(f'{n_obs} observations of cartpole_swingup; agents trained at budget {trained.budget!r} '
      f'({trained.env_steps} env steps, seed {trained.seed}; {source})')
for name, row in stats.iterrows():
    print(f"  {name}: mean |off-diagonal corr| {row['mean_abs_offdiag_corr']:.3f}, "
          f"effective rank {row['effective_rank']:.1f} of {int(row['dims'])}, dead dims {int(row['dead_dims'])}")
lower = stats['mean_abs_offdiag_corr'].idxmin()
print(f'Lower redundancy here: {lower}. One seed and one task: a description of these two agents, not a general claim.')
