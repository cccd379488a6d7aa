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
torch.manual_seed(SEED)
np.random.seed(SEED)
print(f'dr2_lite {dr2.__version__}, budget {BUDGET!r}')

# %% [markdown]
# # 04b · The confounder lab: DR2 where we know which dimensions are confounders
#
# **You will learn** what DR2's mask and RR loss do when the confounders are known: the same `sac`, the
# same DR2 plug-in and the same training loop as on pixels, on `cartpole_swingup` observed through its
# 5-d state vector plus dimensions we plant ourselves: 8 of loud noise, and 5 *spurious* ones that copy a
# state dimension during training and flip sign at evaluation time. You will train a base, a DR2 agent
# and the *oracle* (the same agent on the true state alone), watch the gap between the training and the
# shifted evaluation distribution open, and read the mask's weight and a linear probe per kind of dimension.
#
# **How long:** `ci` 34 s under nbval here (three tiny runs); `small` trains three runs of 24k env steps
# one after another (base about 1.5 minutes, DR2 3, the oracle 2 on one core of this 2-core Xeon,
# `data/results/lab_small/rerun_eval8000/wall_time.csv`): about 7.5 minutes for the whole notebook (450 s
# measured from a fresh clone, `data/results/notebooks_small/timing.csv`). `full` (100k env steps) about four
# times the training. The 5-seed comparison at
# the end is loaded from `data/results/lab_small/` (its README has the commands).

# %% [markdown]
# ## The observation, dimension by dimension
#
# `make_env` builds a lab task from its name. `env.layout` names every dimension; in training mode a
# spurious dimension follows its state dimension (plus a little noise), in evaluation mode it is the same
# signal inverted. The physics is the same in both: only the planted dimensions differ.

# %%
import matplotlib.pyplot as plt
import pandas as pd

from dr2_lite.envs import make_env

TASK = 'cartpole_swingup-states+noise8+spurious5'
ORACLE = 'cartpole_swingup-states'
episodes = {}
for mode in ('train', 'eval'):
    env = make_env(TASK, seed=SEED, mode=mode)
    rng = np.random.default_rng(SEED)
    obs = [env.reset()[0]]
    for _ in range(125):  # one episode: 1000 env steps at action repeat 8
        obs.append(env.step(env.random_action(rng))[0])  # (frame, reward, terminated, truncated, info)
    episodes[mode] = np.array(obs)
print(f'{TASK}: {env.frame_shape[0]} dims = ' + ', '.join(f'{k} x{n}' for k, n in
      zip(*np.unique(env.kinds(), return_counts=True))))
pole, spurious = env.layout.index('state:velocity1'), env.layout.index('spurious:velocity1')
fig, axes = plt.subplots(1, 2, figsize=(10, 3), sharey=True)
for ax, (mode, o) in zip(axes, episodes.items()):
    ax.plot(o[:, pole], label="state: the pole's angular velocity")
    ax.plot(o[:, spurious], '--', label='spurious copy')
    ax.plot(o[:, env.layout.index('noise')], lw=0.6, alpha=0.6, label='a noise dim')
    ax.set_title(f'{mode} mode'); ax.set_xlabel('agent step')
axes[0].legend(fontsize=8)
assert np.corrcoef(episodes['train'][:, pole], episodes['train'][:, spurious])[0, 1] > 0.9
assert np.corrcoef(episodes['eval'][:, pole], episodes['eval'][:, spurious])[0, 1] < -0.9

# %% [markdown]
# ## Train base, DR2 and the oracle
#
# `run_grid` calls the same `train` as `python -m dr2_lite train`; each run folder also holds `mask.csv`
# (DR2's mask weights at every evaluation), and `eval.csv` scores both distributions: `episode_return` on
# the shifted one, `train_dist_return` on the training one. Rerunning the cell skips finished runs.

# %%
from dr2_lite.experiments import run_grid
from dr2_lite.lab_analysis import method_name
from dr2_lite.results import load_results

LAB = f'../runs/lab/{BUDGET}'
run_grid(['sac'], ['base', 'dr2'], [TASK], [SEED], BUDGET, LAB, progress=True)
run_grid(['sac'], ['base'], [ORACLE], [SEED], BUDGET, LAB, progress=True)
evals = load_results(LAB)
evals['method'] = [method_name(v, t) for v, t in zip(evals['variant'], evals['task'])]
evals.groupby('method').tail(1)[['method', 'env_step', 'train_dist_return', 'episode_return']]

# %%
from dr2_lite.plots import lab_returns

fig, axes = lab_returns(evals)

# %% [markdown]
# ## Did the mask turn the confounders down?
#
# The mask weighs the 50 latent dimensions of `h`, which mix all 18 observation dimensions. Its
# *effective weight on an observation dimension* is how much less that dimension moves the masked
# representation than the unmasked one (`lab_diagnostics.input_gain`); with no preference the three kinds
# sit at the same value. A linear probe (`confounder_probe`) tells how much of each dimension `h` still
# carries, after shuffling the planted dimensions so that they are independent of the state.

# %%
from dr2_lite import lab_analysis, lab_diagnostics, run_reader

readings = {m: lab_analysis.run_readings(f'{LAB}/sac-{v}/{t}/seed{SEED}') for m, v, t in
            [('base', 'base', TASK), ('dr2', 'dr2', TASK)]}
gain = pd.concat([r['gain'] for r in readings.values()])
probe = pd.concat([r['probe'] for r in readings.values()])
summary = pd.concat({'mask effective weight': gain.groupby(['method', 'kind'])['effective_weight'].mean(),
                     'probe R^2 from h': probe.groupby(['method', 'kind'])['r2_h'].mean()}, axis=1)
summary

# %%
from dr2_lite.plots import correlation_heatmaps

agent = run_reader.load_run_agent(f'{LAB}/sac-dr2/{TASK}/seed{SEED}')
obs = run_reader.replay_observations(f'{LAB}/sac-dr2/{TASK}/seed{SEED}', 1000)
mats = lab_diagnostics.correlations(agent, obs)
base_agent = run_reader.load_run_agent(f'{LAB}/sac-base/{TASK}/seed{SEED}')
mats = {'base: h': lab_diagnostics.correlations(base_agent, obs)['h'], 'DR2: h': mats['h'], 'DR2: z': mats['z']}
fig, axes = correlation_heatmaps(mats)
print('mean |off-diagonal correlation|: ' + ', '.join(
    f'{k} {lab_diagnostics.mean_abs_offdiagonal(c):.3f}' for k, c in mats.items()))

# %% [markdown]
# ### RR decorrelates `z`; the mask weighs `h`
#
# Two different 50-d spaces. The RR loss (Eq. 1) acts on the projector's output `z` (online and target
# projectors, two views); the mask (Eq. 3) multiplies the encoder's output `h`, which is what the actor and
# critic read. The paper's picture of "masking the decorrelated dimensions" would need `h` itself to be
# decorrelated. The heatmaps above say whether it is: a projector can absorb the decorrelation and leave `h`
# as correlated as the base's. The next cell reads that from the numbers.

# %%
off = {k: lab_diagnostics.mean_abs_offdiagonal(c) for k, c in mats.items()}
print(f"DR2's z is {off['DR2: h'] / off['DR2: z']:.1f}x less correlated than its own h "
      f"({off['DR2: z']:.3f} vs {off['DR2: h']:.3f}).")
same = abs(off['DR2: h'] - off['base: h']) < 0.5 * off['base: h']
print(f"DR2's h ({off['DR2: h']:.3f}) is " + ("about as correlated as the base's" if same else
      ("less correlated than the base's" if off['DR2: h'] < off['base: h'] else "more correlated than the base's"))
      + f" ({off['base: h']:.3f}): " + ("the decorrelation stays in the projector, and the mask weighs dimensions "
      "that still move together." if same else "some of the decorrelation reaches what the mask weighs."))
print(f'One seed at budget {BUDGET!r}; data/results/lab_small/correlation.csv has five.')

# %% [markdown]
# ## Five seeds, all five methods (committed)
#
# One seed per method cannot separate them. `data/results/lab_small/` holds the comparison the issue asks
# for: base, DR2, DR2 w/o RR, DR2 w/o mask and the oracle, 5 seeds each at `small`, with rliable IQM and
# 95% stratified-bootstrap intervals, written by `python -m dr2_lite lab-report` (its README has the
# commands).

# %%
from pathlib import Path

COMMITTED = Path('../data/results/lab_small')
iqm = pd.read_csv(COMMITTED / 'iqm.csv')
iqm.pivot(index='method', columns='distribution', values='iqm').round(0)

# %%
from IPython.display import Image

Image(filename=str(COMMITTED / 'lab_returns.png'))

# %% [markdown]
# ## Summary

# %%
last = evals.sort_values('env_step').groupby('method').tail(1).set_index('method')
steps = int(last['env_step'].max())
print(f'This notebook, budget {BUDGET!r}, seed {SEED}, {steps} env steps:')
for m, row in last.iterrows():
    print(f'  {m}: training distribution {row.train_dist_return:.0f}, shifted evaluation {row.episode_return:.0f}')
kinds = summary['mask effective weight'].loc['dr2']
print(f"  DR2's mask, effective weight: " + ', '.join(f'{k} {v:.2f}' for k, v in kinds.items()))
if BUDGET == 'ci':
    print('At ci the agents have seen 2000 env steps: this checks the pipeline, not what DR2 does.')
print('Committed 5-seed comparison (small budget):')
print(lab_analysis.reading({'iqm': iqm, 'final': pd.read_csv(COMMITTED / 'final_returns.csv')}))

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
# They read the committed 5-seed comparison (`data/results/lab_small/`), so they answer the same at every
# budget.
#
# 1. **Overlap.** On the shifted distribution, do DR2's and the base's 95 % IQM intervals overlap? What would
#    you need before calling one better?
# 2. **How much is there to win?** The oracle sees no confounders. What share of the oracle's advantage over
#    the base on the shifted distribution does each DR2 variant recover,
#    $(\mathrm{IQM}_v - \mathrm{IQM}_{base}) / (\mathrm{IQM}_{oracle} - \mathrm{IQM}_{base})$?
# 3. **Did the mask tell the kinds apart?** From `input_gain.csv`, average DR2's effective weight per kind of
#    observation dimension over the 5 seeds. *Predict first:* if the mask had found the confounders, how
#    would the spurious and noise weights compare with the state's?

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1: overlapping intervals do not say the two are equal, only that 5 seeds cannot order them;
# more seeds (narrower intervals) or a paired test would be needed.
shifted = iqm[iqm['distribution'] == 'shifted evaluation'].set_index('method')
b, d = shifted.loc['base'], shifted.loc['dr2']
overlap = d['low'] <= b['high'] and b['low'] <= d['high']
print(f"shifted IQM: base {b['iqm']:.1f} [{b['low']:.1f}, {b['high']:.1f}], DR2 {d['iqm']:.1f} "
      f"[{d['low']:.1f}, {d['high']:.1f}]: " + ('the intervals overlap' if overlap else 'the intervals do not overlap'))

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2
room = shifted.loc['oracle', 'iqm'] - shifted.loc['base', 'iqm']
print(f"oracle - base on the shifted distribution: {room:.1f}")
for v in ('dr2', 'dr2_no_rr', 'dr2_no_mask'):
    share_won = (shifted.loc[v, 'iqm'] - shifted.loc['base', 'iqm']) / room
    print(f'  {v}: recovers {share_won:+.0%} of it')
# by hand: rliable's IQM is the mean of the middle half of the runs (scipy's trim_mean, 25 % cut each side)
from scipy.stats import trim_mean

final_runs = pd.read_csv(COMMITTED / 'final_returns.csv')
for method in ('base', 'oracle'):
    by_hand = trim_mean(final_runs.loc[final_runs['method'] == method, 'eval_return'], 0.25)
    assert abs(by_hand - shifted.loc[method, 'iqm']) < 1e-6 * max(1.0, abs(by_hand))

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3: a mask that found the confounders would give the spurious (and noise) dims a clearly lower
# effective weight than the state dims; ratios near 1 mean it weighs every kind about alike.
committed_gain = pd.read_csv(COMMITTED / 'input_gain.csv')
per_kind = committed_gain[committed_gain['method'] == 'dr2'].groupby('kind')['effective_weight'].mean()
print(per_kind.round(3).to_string())
for kind in ('noise', 'spurious'):
    ratio = per_kind[kind] / per_kind['state']
    print(f'{kind}/state effective weight {ratio:.3f}: ' + ('lower' if ratio < 0.95 else 'about the same' if ratio < 1.05
                                                            else 'higher'))
