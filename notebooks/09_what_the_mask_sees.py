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
# # 09 · What the mask sees: Grad-CAM (Fig. 6) and the dimensions DR2 keeps
#
# **You will learn** how Grad-CAM turns gradients into a heat map over the input, how the baseline's and
# DR2's attention over the same frames compare, and which representation dimensions DR2's mask keeps.
#
# **How long:** at `small` (the default) the agents shipped in `data/agents/` (`sac` and `sac + DR2` on
# `cartpole_swingup`, seed 10, 40k env steps; `data/agents/README.md` gives the command that trained each)
# load in seconds, the Grad-CAM maps take seconds, and the 21 evaluation episodes of the mask-ranking test
# and its random-mask yardstick are read from `data/results/notebook_tables_small/mask_ranking.csv` (made
# by `scripts/notebook_tables_small.py` from the same agents): under a minute in all (40 s measured from a fresh clone with two training runs sharing the cores,
# `data/results/notebooks_small/timing.csv`). `TRAIN = True` trains them here
# first (1-2 hours each, shared with notebooks 00, 01, 02 and 05). `ci` about a minute with the agents of
# notebook 01 (trained for 2000 env steps, so the mask has barely moved); `full` trains at that budget first.

# %% [markdown]
# ## Grad-CAM, derived
#
# For the last conv layer's activations $A \in \mathbb{R}^{C\times H\times W}$ and a scalar output $y$ (here
# the size of the policy's mean action, $\lVert \mu(o) \rVert$: what drives the decision), channel $c$ gets weight $\alpha_c = \frac{1}{HW}\sum_{u,v}
# \partial y / \partial A_{c,u,v}$, and the map is $\mathrm{ReLU}(\sum_c \alpha_c A_c)$, upsampled to 84×84.

# %%
from dr2_lite import analysis
from dr2_lite.envs import make_env
from dr2_lite.experiments import trained_agents

agents = trained_agents(BUDGET, seed=SEED, runs='../runs/trained', train=TRAIN)  # prints where each agent comes from
env = make_env('cartpole_swingup', seed=SEED)
frames = analysis.collect_observations(agents['dr2'], env, 60, seed=SEED)[[10, 30, 50]]

agent = agents['base']
x = torch.from_numpy(frames[:1])
A = agent.encoder.conv_maps(x).detach().requires_grad_(True)
h = agent.masked(agent.encoder.forward_head(A.flatten(1)))
a, _ = agent.actor(h, deterministic=True)
y = a.norm()
alpha = torch.autograd.grad(y, A)[0].mean(dim=(2, 3), keepdim=True)
cam = torch.relu((alpha * A).sum(1, keepdim=True))
cam = torch.nn.functional.interpolate(cam, size=(84, 84), mode='bilinear', align_corners=False)[0, 0]
cam = (cam / cam.max() if cam.max() > 0 else cam).detach().numpy()  # an all-zero map stays zero
np.testing.assert_allclose(cam, analysis.grad_cam(agent, frames[0]), atol=1e-5)

# %%
from dr2_lite.plots import grad_cam_grid

maps = {f'sac/{v}': [analysis.grad_cam(a, f) for f in frames] for v, a in agents.items()}
fig, axes = grad_cam_grid(frames, maps)

# %% [markdown]
# ## Which dimensions the mask keeps
#
# DR2's mask weights, sorted. *If* the mask has learned which dimensions matter, zeroing the dimensions it
# weights lowest should hurt the policy less than zeroing those it weights highest. Zeroing the same number
# of dimensions picked at random is the yardstick (notebook 02's Fig. 2 experiment at one mask size): a
# mask that knows nothing puts "lowest" and "highest" among the random ones. Every setting plays the same
# seeded episodes, so the comparison is paired.
#
# **Predict first:** the weights below span a narrow range (look at the bar chart first). Do you expect the
# hypothesis to hold in this run, and by more than the episode-to-episode noise?

# %%
from dr2_lite.experiments import notebook_table
from dr2_lite.plots import mask_weights_bar

omega = agents['dr2'].dr2.weights().numpy()
fig, ax = mask_weights_bar(omega, title='DR2 mask weights (sorted)')
order = np.argsort(omega)
ranking = notebook_table('mask_ranking', BUDGET, TRAIN, SEED)  # at small: the shipped agent's 21 episodes, committed
if ranking is None:
    ranking = analysis.mask_ranking_evaluation(agents['dr2'], env, seed=SEED, **analysis.MASK_RANKING_SETTINGS[BUDGET])
k = analysis.MASK_RANKING_SETTINGS[BUDGET]['k']
# the table's "lowest" and "highest" sets are this agent's own lowest- and highest-weighted dims
def zeroed(setting):
    return sorted(int(d) for d in ranking.loc[ranking['setting'] == setting, 'dims'].iloc[0].split())


assert zeroed(f'lowest {k}') == sorted(order[:k].tolist()) and zeroed(f'highest {k}') == sorted(order[-k:].tolist())
per_episode = {name: g.sort_values('episode')['episode_return'].to_numpy() for name, g in ranking.groupby('setting', sort=False)}
episodes = len(per_episode['none'])
returns = {name: float(r.mean()) for name, r in per_episode.items()}
returns

# %% [markdown]
# ## Summary

# %%
trained = agents['dr2'].train_config
source = 'shipped in data/agents' if agents['dr2'].shipped else 'trained here'
print(f"agents trained at budget {trained.budget!r} ({trained.env_steps} env steps; {source}); {episodes} episode(s) "
      "per setting")
print(f"mask weights span [{omega.min():.3f}, {omega.max():.3f}]")
for name, value in returns.items():
    print(f'  dims zeroed: {name:<12} return {value:.1f} (episodes {np.round(per_episode[name], 1).tolist()})')
spread = omega.max() - omega.min()
if spread < 0.05:
    print('The mask barely moved from 0.5 in this run: it cannot have selected dimensions yet.')
# The reading: the paired per-episode difference (highest zeroed - lowest zeroed) against its noise band.
lo, hi = per_episode[f'lowest {k}'], per_episode[f'highest {k}']
diff = hi - lo
band = 2 * diff.std(ddof=1) / np.sqrt(len(diff))  # about a 95 % band on the mean paired difference
random_means = [v for n, v in returns.items() if n.startswith('random')]
print(f'highest zeroed - lowest zeroed: {diff.mean():+.1f} +- {band:.1f} (2 standard errors, {len(diff)} paired episodes)')
if diff.mean() < -band:
    print('Held: zeroing the highest-weighted dimensions hurt more than zeroing the lowest-weighted, beyond the noise.')
elif diff.mean() > band:
    print('The opposite held: zeroing the highest-weighted dimensions hurt less, beyond the noise; '
          'the weights do not rank the dimensions by how much the policy needs them in this run.')
else:
    print('Not shown: the difference is inside the noise band, so this run cannot tell the mask\'s ranking '
          'from no ranking.')
if len(diff) < 5:
    print(f'({len(diff)} episodes per setting: the band itself is rough; the full budget plays 5.)')
inside = [n for n in (f'lowest {k}', f'highest {k}') if min(random_means) <= returns[n] <= max(random_means)]
print(f'random {k}-dim masks: {min(random_means):.1f} to {max(random_means):.1f}; '
      + (f"{' and '.join(inside)} fall inside that range" if inside else 'both fall outside that range'))

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
#
# 1. **Do the two agents look at the same place?** For each of the three frames, compute the correlation
#    between the base agent's and DR2's Grad-CAM maps. *Predict first:* near 1, near 0, or in between?
# 2. **What does the mask weigh?** Over 60 observations, compute each dimension's standard deviation in the
#    *unmasked* representation, and its Spearman rank correlation with DR2's mask weights. Does the mask
#    turn down the dimensions that vary least?
# 3. **Is Grad-CAM telling the truth?** A deletion test: set to 0 the 10 % of pixels that DR2's map marks
#    hottest in one frame, and measure how far the greedy action moves; compare with zeroing 10 % of the
#    pixels at random (5 draws). A faithful map moves the action more.

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1
for i, (m_base, m_dr2) in enumerate(zip(maps['sac/base'], maps['sac/dr2'])):
    if m_base.std() == 0 or m_dr2.std() == 0:
        print(f'frame {i}: one map is all zero (no positive evidence for the action): no correlation')
        continue
    print(f'frame {i}: correlation of the two maps {np.corrcoef(m_base.ravel(), m_dr2.ravel())[0, 1]:+.2f}')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2: encode() returns the masked representation h * omega, so dividing by omega gives h back.
import pandas as pd

obs60 = analysis.collect_observations(agents['dr2'], env, 60, seed=SEED)
unmasked = analysis.encode(agents['dr2'], obs60) / omega
spread = pd.Series(unmasked.std(axis=0))
rho = spread.corr(pd.Series(omega), method='spearman')
print(f'Spearman correlation of the mask weights with the dimensions\' std: {rho:+.2f} over {len(omega)} dims'
      + ('' if abs(rho) > 0.3 else ' (weak: the mask is not simply a variance filter here)'))
# by hand: Spearman's rho is Pearson's correlation of the ranks
from scipy.stats import rankdata

ranks = rankdata(spread.to_numpy()), rankdata(omega)
assert abs(rho - np.corrcoef(*ranks)[0, 1]) < 1e-9

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3
from dr2_lite.augment import center_crop

x0 = center_crop(torch.from_numpy(np.ascontiguousarray(frames[:1])), 84)


def greedy(agent, x):
    with torch.no_grad():
        return agent.actor(agent.policy_features(x), deterministic=True)[0][0]


def zero_pixels(x, flat_idx):
    y = x.clone().reshape(1, x.shape[1], -1)
    y[..., flat_idx] = 0
    return y.reshape(x.shape)


cam0 = maps['sac/dr2'][0]
n_zero = int(0.1 * cam0.size)
hot = np.argsort(cam0.ravel())[-n_zero:]
a0 = greedy(agents['dr2'], x0)
moved_hot = float((greedy(agents['dr2'], zero_pixels(x0, hot)) - a0).norm())
draws = np.random.default_rng(SEED)
moved_random = [float((greedy(agents['dr2'], zero_pixels(x0, draws.choice(cam0.size, n_zero, replace=False))) - a0).norm())
                for _ in range(5)]
print(f'action moved {moved_hot:.3f} with the hottest 10 % zeroed, {np.mean(moved_random):.3f} '
      f'(range {min(moved_random):.3f}-{max(moved_random):.3f}) with random 10 %: '
      + ('the map passes the deletion test on this frame' if moved_hot > max(moved_random) else
         'the map does not beat random pixels on this frame'))
