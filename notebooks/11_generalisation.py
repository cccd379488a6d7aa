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
# # 11 · Generalisation: the same task behind distracting pixels (Table 3)
#
# **You will learn** what DMC-GB's test-time distractions do to an observation, how to evaluate a
# trained agent under them, and how to ask whether DR2's mask turns down the dimensions a distraction
# moves. A changed background is the plainest "dimensional confounder" there is: it changes many pixels
# and nothing about the task.
#
# **How long:** at `small` (the default) the shipped `sac` and `sac + DR2` agents of `data/agents/`
# (cartpole_swingup, seed 10, 40k env steps) load in seconds; their evaluations under each distraction
# (2 agents x 5 conditions x 3 episodes) and how far each representation dimension moves under each one
# are read from `data/results/notebook_tables_small/` (made by `scripts/notebook_tables_small.py`), and the
# paired frames and the exercises' episodes take the rest: about two minutes (110 s measured
# from a fresh clone with two training runs sharing the cores, `data/results/notebooks_small/timing.csv`;
# `TRAIN = True` trains and evaluates here instead). `ci` trains 2000-env-step agents first (shared with
# notebook 01) and plays one episode per condition.
#
# **What this can show.** The paper's Table 3 trains SVEA and SVEA + DR2 for 500k frames and evaluates
# them on DMC-GB's real videos. Here: SAC agents played live (one seed, a few episodes), then Table 3's
# own pair, `svea` and `svea --dr2` at `small` (40k env steps), read from committed runs with the seeds
# they have (printed with them), and *proxies* for the videos, which cannot be downloaded
# (`docs/implementation-details.md`, "SVEA and the test-time distractions"). A gap between two agents
# here is a reading of two agents, not of two methods.

# %% [markdown]
# ## What each distraction changes
#
# `color_easy` / `color_hard` redraw the floor, sky and body colours at every reset (DMC-GB's colour
# levels); `video_easy_proxy` paints a moving texture over the sky, `video_hard_proxy` over the sky and
# the floor. The physics underneath are untouched: the same seed and actions give the same states and
# rewards (`tests/test_distractions.py`), so every panel below is *the same state*.

# %%
from dr2_lite import distractions, plots
from dr2_lite.envs import make_env

TASK = 'cartpole_swingup'
frames = {}
for name in (distractions.CLEAN, *distractions.DISTRACTIONS):
    env = make_env(TASK, seed=SEED, mode='eval')
    if name != distractions.CLEAN:
        env = distractions.DistractedEnv(env, name, seed=SEED)
    frame, _ = env.reset(seed=SEED)
    for _ in range(20):  # a few steps in, so the pole has moved and the video has panned
        frame, *_ = env.step(np.full(env.action_shape, 0.5, np.float32))
    frames[name] = frame
    env.close()
fig, _ = plots.frames_side_by_side(frames)
changed = {n: float((f != frames['clean']).any(axis=0).mean()) for n, f in frames.items() if n != 'clean'}
print('share of pixels changed:', {n: f'{v:.0%}' for n, v in changed.items()})

# %% [markdown]
# ## The paper's Table 3 on this task
#
# Only the video settings are tabulated (`data/paper/dmcgb.csv`); SVEA is the base, DR2 is SVEA + DR2.

# %%
table3 = dr2.paper_table('dmcgb')
table3[(table3.task == TASK) & table3.method.isin(['SVEA', 'DR2'])].pivot(index='method', columns='setting',
                                                                          values='mean')

# %% [markdown]
# ## Our agents under each distraction
#
# Episode `i` starts from the same seed under every condition, so the clean and distracted returns of
# one agent are paired episode by episode. `dr2_lite.generalization.distracted_evaluation` does it for
# an agent in memory; `python -m dr2_lite evaluate RUN --distraction ...` does it for run folders and
# writes `distraction_eval.csv` beside `eval.csv`.

# %%
import pandas as pd

from dr2_lite import generalization
from dr2_lite.experiments import notebook_table, trained_agents
from dr2_lite.generalization import distracted_evaluation

EPISODES = generalization.DISTRACTED_EPISODES[BUDGET]
agents = trained_agents(BUDGET, seed=SEED, runs='../runs/trained', train=TRAIN)
rows = notebook_table('distracted_evaluation', BUDGET, TRAIN, SEED)  # at small: the shipped agents' cells, committed
if rows is None:
    rows = pd.concat([distracted_evaluation(agent, agent.train_config.resolved(), episodes=EPISODES, seed=SEED,
                                            progress=False)
                      for agent in agents.values()], ignore_index=True)
fig, ax = plots.distraction_returns(rows, title=f'{TASK}, seed {SEED}, {EPISODES} episode(s) per bar')
wide = rows.pivot(index='variant', columns='distraction', values='episode_return')[rows['distraction'].unique()]
wide.round(1)

# %% [markdown]
# **Reading** (computed from the table above): the share of its clean return each agent keeps under each
# distraction.

# %%
kept = wide.drop(columns='clean').div(wide['clean'], axis=0)
for variant, row in kept.iterrows():
    worst = row.idxmin()
    print(f'{variant}: keeps {row.min():.0%} of its clean return {wide.loc[variant, "clean"]:.1f} under {worst} '
          f'(the hardest here), {row.max():.0%} under {row.idxmax()}')
if {'base', 'dr2'} <= set(kept.index):
    better = [d for d in kept.columns if kept.loc['dr2', d] > kept.loc['base', d]]
    print(f'DR2 keeps more of its clean return than the base under {len(better)} of {kept.shape[1]} distractions'
          f'{" (" + ", ".join(better) + ")" if better else ""}; with 1 seed and {EPISODES} episode(s) per cell this '
          'is a reading of two agents, not a measured difference between methods.')

# %% [markdown]
# ## SVEA and SVEA + DR2 at `small`: the committed runs
#
# Table 3's own pair, trained on clean frames: `svea` and `svea --dr2`, cartpole_swingup, `small` budget
# (40k env steps, 4000 updates), then evaluated under clean, `color_hard` and the two video proxies,
# 10 episodes per cell. These are runs committed in `data/results/svea_small/` (made by
# `scripts/svea_generalisation.py train`, `evaluate` and `collect`), read here whatever this notebook's
# budget. **Predict first:** trained on clean frames for 40k steps, should either agent keep much of its
# clean return behind a moving background? And should the mask, learned from the RL loss on clean frames,
# help?

# %%
from pathlib import Path

from dr2_lite import generalization, results

SVEA = Path('../data/results/svea_small')
svea_rows = results.load_results(SVEA / 'runs', kind='distraction_eval')
svea_rows = generalization.latest_distraction_rows(svea_rows[svea_rows['finished']])
svea_cells, svea_gaps = generalization.generalisation_cells(svea_rows), generalization.dr2_gaps(svea_rows)
fig, ax = plots.distraction_returns(svea_rows, title=f'svea, {TASK}: {svea_rows["seed"].nunique()} seed(s), '
                                                     f'{int(svea_rows["eval_episodes"].iloc[0])} episodes per bar')
svea_cost = pd.read_csv(SVEA / 'wall_time.csv')
for r in svea_cost.itertuples():
    print(f'svea {r.variant} seed {r.seed}: {r.env_steps} env steps, {r.updates} updates, {r.total_s / 3600:.2f} h '
          'with env steps and evaluations')
floor = pd.read_csv(SVEA / 'random_policy.csv').set_index('task').loc[TASK, 'mean_return']
clean_final = svea_cells[svea_cells['distraction'] == distractions.CLEAN].set_index('variant')['mean_return']
print(f'clean return against a uniform random policy ({floor:.1f}): ' + ', '.join(
    f'{v} {x:.1f} ({x / floor:.1f}x)' for v, x in clean_final.items()))
svea_cells.pivot(index='variant', columns='distraction', values='mean_return')[svea_rows['distraction'].unique()].round(1)

# %% [markdown]
# **Reading**, computed from those cells with Table 3's numbers beside each video proxy. Table 3 is 500k
# frames and real DAVIS videos, so compare the *shares of clean return kept*, not the returns, and the
# share of the return above random play too: an agent close to the random floor has little left to lose.

# %%
print(generalization.generalisation_reading(svea_cells, svea_gaps, dr2.paper_table('dmcgb'), TASK))
from dr2_lite.stats import seeds_needed

for g in svea_gaps[svea_gaps['seeds'] >= 2].itertuples():  # what the committed spread says a comparison needs
    if g.sd > 0 and g.mean_gap != 0:
        print(f'{g.distraction}: detecting the {g.mean_gap:+.1f} seen, at 80 % power, would take '
              f'{seeds_needed(abs(g.mean_gap), g.sd)} paired seeds at the spread of these {g.seeds} (sd {g.sd:.1f})')
# the share of clean return kept, the figure that compares across budgets: the paper's SVEA under each video
# (Table 3) over its clean return at 500k frames (Table 2's SVEA column), against our svea's; and the same
# share of the return *above random play* (the pixels do not change what a random policy scores), since an
# agent near the random floor has little left to lose
dmc = dr2.paper_table('dmc')
paper_clean = dmc[(dmc.benchmark == 'dmc500k') & (dmc.task == TASK)].set_index('method').loc['SVEA', 'mean']
ours = svea_cells[svea_cells.variant == 'base'].set_index('distraction')
for setting, value in table3[(table3.task == TASK) & (table3.method == 'SVEA')].set_index('setting')['mean'].items():
    mine = ours.loc[setting + '_proxy']
    above = (mine.mean_return - floor) / (ours.loc['clean', 'mean_return'] - floor)  # of the means over seeds
    print(f'SVEA under {setting}: the paper\'s SVEA keeps {value / paper_clean:.0%} of its clean {paper_clean:.0f} '
          f'({(value - floor) / (paper_clean - floor):.0%} above random; DAVIS videos, 500k frames); ours keeps '
          f'{mine.kept_of_clean:.0%} ({above:.0%} above random) under {setting}_proxy at 40k env steps')

# %% [markdown]
# ## What the mask does under a distraction
#
# Same states, two renderings: play the DR2 agent in the clean env, replay its actions in the distracted
# one, encode both and measure how far each representation dimension moves (in units of its own spread
# over the clean states). If the mask had learned to turn down what a background changes, the dimensions
# that move most would carry the smallest weights: a negative rank correlation between the shift and the
# weight.

# %%
from scipy.stats import spearmanr

from dr2_lite.generalization import SHIFT_STEPS, paired_observations, representation_shift, representation_shifts

agent = agents['dr2']
omega = agent.dr2.weights().numpy()
STEPS = SHIFT_STEPS[BUDGET]
moved = notebook_table('representation_shift', BUDGET, TRAIN, SEED)  # at small: both shipped agents', committed
if moved is None:  # what this notebook reads: DR2's shifts under every distraction, the base's under one
    moved = pd.concat([representation_shifts({'dr2': agent}, STEPS, seed=SEED),
                       representation_shifts({'base': agents['base']}, STEPS, seed=SEED, distractions=['video_hard_proxy'])])
shift_by = {name: g.sort_values('dim')['shift'].to_numpy()
            for name, g in moved[moved['agent'] == 'sac/dr2'].groupby('distraction', sort=False)}
# the shift by hand on 10 paired states: mean_t |h_i(distracted_t) - h_i(clean_t)| / std_t h_i(clean_t)
clean, distracted = paired_observations(agent, agent.train_config.resolved(), 'color_easy', steps=10, seed=SEED)
with torch.no_grad():
    h_c, h_d = agent.encoder(torch.from_numpy(clean)).numpy(), agent.encoder(torch.from_numpy(distracted)).numpy()
np.testing.assert_allclose(np.abs(h_d - h_c).mean(0) / (h_c.std(0) + 1e-6), representation_shift(agent, clean, distracted),
                           rtol=1e-5)
shift_rows = []
for name in distractions.DISTRACTIONS:
    shift = shift_by[name]
    rho = spearmanr(shift, omega).statistic
    masked_share = float((shift * omega).sum() / (shift.sum() * omega.mean()))
    shift_rows.append({'distraction': name, 'median_shift': float(np.median(shift)), 'max_shift': float(shift.max()),
                       'spearman_shift_vs_weight': rho, 'masked_vs_uniform': masked_share})
shifts = pd.DataFrame(shift_rows)
shifts.round(3)

# %% [markdown]
# `masked_vs_uniform` is the shift that survives the mask, over what a uniform mask of the same mean would
# let through: below 1 means the mask weighs the distraction-sensitive dimensions down.

# %%
for _, r in shifts.iterrows():
    verdict = ('turns the moved dimensions down' if r.masked_vs_uniform < 0.95 and r.spearman_shift_vs_weight < 0
               else 'does not single out the moved dimensions')
    print(f'{r.distraction}: median shift {r.median_shift:.2f} spreads; rank correlation with the weight '
          f'{r.spearman_shift_vs_weight:+.2f}; masked / uniform {r.masked_vs_uniform:.2f}: the mask {verdict}')
print(f'(mask weights from {omega.min():.2f} to {omega.max():.2f}; the agent saw no distraction in training)')

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
#
# 1. **Is the base agent's representation moved as much?** Measure `representation_shift` for the base agent
#    under `video_hard_proxy` and compare its median with DR2's. *Predict first:* does the RR loss, which
#    decorrelates dimensions, make the representation more or less sensitive to a background?
# 2. **Does the return follow the pixels?** Across the four distractions, rank-correlate the share of pixels
#    each one changes (`changed`, above) with the share of its clean return the base agent keeps (`kept`).
# 3. **Switch the moved dimensions off.** Zero the 10 % of DR2's dimensions that `video_hard_proxy` moves
#    most (`agent.test_mask`, as in notebook 02) and play the same episodes under that distraction with and
#    without them (paired by episode seed). Does the return go up (they carried the distraction) or down
#    (they carried the task too), and what can one agent's episodes say about that?

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1
hard = moved[(moved['agent'] == 'sac/base') & (moved['distraction'] == 'video_hard_proxy')]
base_shift = hard.sort_values('dim')['shift'].to_numpy()  # the table above holds the base agent's too
dr2_shift = shifts.set_index('distraction').loc['video_hard_proxy', 'median_shift']
print(f'median shift under video_hard_proxy: base {np.median(base_shift):.2f}, DR2 {dr2_shift:.2f} (spreads of each '
      'agent\'s own clean representation; one seed each)')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2
pixels = pd.Series(changed)
kept_base = kept.loc['base', pixels.index] if 'base' in kept.index else kept.iloc[0][pixels.index]
rho_pixels = pixels.corr(kept_base, method='spearman')
print(f'Spearman(share of pixels changed, share of clean return kept) = {rho_pixels:+.2f} over {len(pixels)} '
      'distractions' + (': more changed pixels, less return kept' if rho_pixels < 0 else '')
      + f'; with {len(pixels)} points a rank correlation this size is no evidence either way')
# by hand: Spearman's rho is Pearson's correlation of the ranks
from scipy.stats import rankdata

by_hand = np.corrcoef(rankdata(pixels.to_numpy()), rankdata(kept_base.to_numpy()))[0, 1]
assert abs(rho_pixels - by_hand) < 1e-9

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3
from dr2_lite.evaluate import evaluate

shift_hard = shift_by['video_hard_proxy']  # measured above
top = np.argsort(shift_hard)[-max(1, len(shift_hard) // 10):]
cfg = agent.train_config.resolved()
from dr2_lite.loop import make_eval_env

episodes = {'ci': 1, 'small': 2, 'full': 5}[BUDGET]
env = distractions.DistractedEnv(make_eval_env(cfg, agent.cfg.render_size), 'video_hard_proxy', seed=SEED)
before = evaluate(agent, env, episodes, seed=SEED)  # the same episode seeds twice: paired episodes
agent.test_mask = torch.ones(len(shift_hard))
agent.test_mask[torch.from_numpy(top)] = 0.0
after = evaluate(agent, env, episodes, seed=SEED)
agent.test_mask = None
env.close()
diffs = after - before
print(f'video_hard_proxy, {episodes} paired episode(s): {before.mean():.1f} as trained, {after.mean():.1f} with the '
      f'{len(top)} most-moved dimensions zeroed; per episode {", ".join(f"{d:+.1f}" for d in diffs)}')
print(f'{int((diffs > 0).sum())} of {episodes} episode(s) up: episodes of one agent measure this agent\'s '
      'evaluation noise, not a direction; a direction needs the comparison repeated over training seeds')
