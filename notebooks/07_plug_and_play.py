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
# # 07 · Plug and play (Fig. 5 in small): CURL vs CURL+DR2, PlayVirtual vs PlayVirtual+DR2
#
# **You will learn** that DR2 is one plug-in (`dr2_lite/plugin.py`) that any agent hands its
# representation to, and how to compare each base with and without it.
#
# **How long:** `ci` about 3 minutes (4 runs of 1000 env steps); `small` 2 bases × 2 variants × 1 seed on
# cartpole_swingup at 40k env steps, 4.6 CPU-hours measured (`wall_time.csv` of `data/results/curl_small`,
# CURL 53-59 min a run, and of `data/results/ablations_small`, PlayVirtual 73-89 min); the playvirtual runs
# are those of notebook 06's sweep (`runs/ablations-small`), so only CURL's two (1.9 h) are trained here;
# `full` a cluster job.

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

pv_out = '../runs/nb07-ci-playvirtual' if BUDGET == 'ci' else f'../runs/ablations-{BUDGET}'  # shared with notebook 06
evals = pd.concat([run_grid(['curl'], ['base', 'dr2'], ['cartpole_swingup'], seeds, BUDGET,
                            f'../runs/nb07-{BUDGET}', env_steps=steps),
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
print('A single seed at a small budget shows the plug-in runs on every base; it cannot show an improvement.')
from dr2_lite.paper import dr2_gap

for r in dr2_gap(['cartpole_swingup']).itertuples():
    print(f"Context: on {r.task} Table 2 itself reports PlayVirtual {r.base_mean:.0f} ± {r.base_std:.0f} and DR2 "
          f"{r.dr2_mean:.0f} ± {r.dr2_std:.0f}" + (', no DR2 gain: a +DR2 gap here is not what the paper predicts '
          'for this task.' if r.within_std else f', a gap of {r.gap:+.0f}.'))
