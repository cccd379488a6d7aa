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
# # 00 · Quickstart: DR2 in five minutes
#
# **You will learn** what the two parts of DR2 are and how to train a pixel SAC agent with and without
# them from Python.
#
# **How long:** at `small` (the default) seconds (17 s measured from a fresh clone, `data/results/notebooks_small/timing.csv`):
# nothing is trained, nothing is evaluated. The two agents,
# `sac` and `sac + DR2` on `cartpole_swingup` (seed 10, 40k environment steps each: one pair of the pre-registered comparison of
# notebook 10, trained side by side on one CPU), are shipped in
# `data/agents/`, where `data/agents/README.md` gives the command that trained each one; this notebook draws
# their committed learning curves. With `TRAIN = True` (first cell) it trains them here instead, roughly 1.5-2 hours on 2
# CPU cores, into `runs/trained/small/`, where notebooks 01, 02, 05, 09 and 11 find them when their own `TRAIN`
# is True (runs resume, finished runs are skipped). `ci` (what the test suite runs) always trains two tiny
# agents of 2000 env steps, about 3 minutes: a pipeline check, not a result; `full` (the paper's 100k) always
# trains, for hours.
#
# DR2 adds two things to any pixel agent whose encoder produces a representation $h$:
#
# 1. a **redundancy-reduction loss** (Eq. 1): the cross-correlation $C$ (Eq. 2) between the online
#    projector's output $z^A$ and the target projector's output $z^B$ of two augmented views is pushed
#    to the identity, $\sum_i (1-C_{ii})^2 + \lambda \sum_{i\neq j} C_{ij}^2$;
# 2. a **dimensional mask** $\omega$, one weight per dimension, $\tilde h = h \odot \omega$ (Eq. 3),
#    learned from the RL loss alone through a trial step $\theta' = \theta - \ell\,\nabla_\theta L_{RL}$
#    (Eq. 6) and $\omega \leftarrow \arg\min_\omega L_{RL}(\theta', \omega)$ (Eq. 5).

# %% [markdown]
# ## The RR loss on two toy embeddings
#
# A batch whose 8 dimensions are copies of one signal is maximally redundant; an orthogonal batch is not
# redundant at all.

# %%
# NBVAL_CHECK_OUTPUT
signal = torch.randn(256, 1)
redundant = signal.repeat(1, 8)
decorrelated, _ = torch.linalg.qr(torch.randn(256, 8))
for name, z in [('redundant', redundant), ('decorrelated', decorrelated)]:
    inv, red = dr2.rr_terms(z, z)
    print(f'{name:>12}: invariance {inv.item():.3f}, off-diagonal sum {red.item():.3f}')
inv, red = dr2.rr_terms(redundant, redundant)
assert abs(red.item() - 8 * 7) < 1e-3  # every off-diagonal C_ij is 1
assert dr2.rr_loss(decorrelated, decorrelated, lambda_offdiag=1.0).item() < 1e-6

# %% [markdown]
# ## `sac` and `sac + DR2`: loaded, or trained here
#
# Both agents were trained by the same training loop as `python -m dr2_lite train`, once without and once
# with DR2, on `cartpole_swingup`. Step counts are **environment steps** (agent steps × action repeat 8).
# At `small` this cell reads the shipped runs (`data/agents/sac-{base,dr2}/cartpole_swingup/seed10/`: each
# run's `eval.csv` and the provenance of its policy); with `TRAIN = True`, or at `ci`/`full`,
# `run_grid` trains both here at seed `SEED` (resumable: rerunning this cell skips finished runs).

# %%
from dr2_lite import catalogue
from dr2_lite.experiments import final_scores, run_grid, use_shipped
from dr2_lite.results import load_results

shipped = use_shipped(BUDGET, TRAIN, seed=SEED)
if shipped:  # the committed runs: nothing is trained
    for run in catalogue.shipped_table().itertuples():
        print(f'{run.agent}/{run.variant} ({run.task}, seed {run.seed}): {run.env_steps} env steps at budget '
              f'{run.budget!r}, final evaluation return {run.final_return:.1f}; trained in {run.trained_in} '
              f'on {run.cpu} (the same run as `{run.command}`)')
    evals = load_results(catalogue.AGENTS_DIR)
    evals = evals[(evals['task'] == 'cartpole_swingup') & (evals['seed'] == SEED)]
    table = final_scores(evals)
else:  # trained here, into the folders notebooks 01, 02, 05, 09 and 11 read when they train
    out = f'../runs/trained/{BUDGET}'
    run_grid(['sac'], ['base', 'dr2'], ['cartpole_swingup'], [SEED], BUDGET, out)
    evals = load_results([f'{out}/sac-{v}/cartpole_swingup/seed{SEED}' for v in ('base', 'dr2')])  # these two only
    table = final_scores(evals)

# %%
from dr2_lite.plots import learning_curves

source = 'shipped in data/agents' if shipped else 'trained here'
fig, ax = learning_curves(evals, title=f'cartpole_swingup, budget {BUDGET} ({source})')

# %% [markdown]
# ## Summary

# %%
final = table.set_index('variant')['mean']
steps = int(table['env_step'].max())
print(f'After {steps} environment steps (budget {BUDGET!r}, one seed; {source}):')
for variant, value in final.items():
    print(f'  sac/{variant}: final evaluation return {value:.1f}')
if BUDGET == 'ci':
    print('At the ci budget this only shows that the pipeline runs end to end.')
else:
    print('One seed: a difference between the two is not evidence either way; notebook 10 sets the committed '
          'sac and sac + DR2 runs (data/results/cartpole_small) beside the paper.')
