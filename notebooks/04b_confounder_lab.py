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
TRAIN = False  # small: read the committed sweep of data/results/lab_kinds_small; True: train seed SEED here
torch.manual_seed(SEED)
np.random.seed(SEED)
print(f'dr2_lite {dr2.__version__}, budget {BUDGET!r}')

# %% [markdown]
# # 04b · The confounder lab: what the mask can and cannot see
#
# **You will learn** why a loss computed on training data cannot tell a dimension that copies the state
# from the state itself, however the test distribution later treats it; which confounders a training loss
# *can* see (a copy that breaks in some training episodes, noise with rare huge draws); whether DR2's mask,
# placed on the observation dimensions where we know each one's kind, turns them down, with intervals over
# 10 seeds; and what the mask's meta-gradient pointed at, window by window, before and after the mask
# moved. The agent is the library's `sac` with the DR2 plug-in, trained by the same loop as on pixels, on
# `cartpole_swingup` observed through its 5-d state vector plus dimensions we plant.
#
# **How long:** at `small` (the default) about two minutes (134 s measured with two training runs sharing
# the 2 cores, `data/results/notebooks_small/timing.csv`): the main body reads the committed sweep of
# `data/results/lab_kinds_small/` (base and DR2 on two lab tasks, 10 seeds each at 24k env steps, plus the
# ablations, the oracle, the mask pinned and a faster mask; its README has the commands and the plan
# written before any run), and exercises 2 and 3 each train one DR2 run for the first evaluation window
# (8000 env steps, about 30 s on one core). `TRAIN = True` also trains seed `SEED`'s base and DR2 runs here
# (about 2.5 minutes more). `ci` trains tiny runs (a pipeline check); `full` trains 100k-step runs.

# %% [markdown]
# ## Predict first
#
# Write down your answers before you read on; the notebook measures each.
#
# 1. A *spurious* dimension copies a state dimension during training (plus a little noise) and is the same
#    signal inverted at test time. Can any loss computed from training data, DR2's meta-objective included,
#    learn to prefer the state dimension to its copy?
# 2. A *noise* dimension carries nothing. Will the mask turn it down?
# 3. A *flaky* copy is inverted in 30 % of training episodes; a *heavy* dimension is Student-t noise with
#    rare huge draws. Which way should the mask's meta-gradient push each, relative to the state?
# 4. If the mask does turn them down, by how much: to near 0, by half, by a few per cent?

# %% [markdown]
# ## The observation, dimension by dimension
#
# `make_env` builds a lab task from its name (`<dmc task>-states+<kind><k>...`); `env.layout` names every
# dimension and `env.kinds()` its kind. One task here holds all four planted kinds next to the 5 state
# dimensions; a random policy plays a few episodes in each mode. The physics is the same in both: only the
# planted dimensions differ.

# %%
import matplotlib.pyplot as plt
import pandas as pd

from dr2_lite.envs import make_env

ALL_KINDS = 'cartpole_swingup-states+noise8+spurious5+flaky5+heavy8'


def rollouts(mode, episodes, seed):
    """Observations, next observations and episode index of `episodes` random-policy episodes."""
    env = make_env(ALL_KINDS, seed=seed, mode=mode)
    rng = np.random.default_rng(seed)
    obs, nxt, episode = [], [], []
    for e in range(episodes):
        o = env.reset()[0]
        for _ in range(125):  # one episode: 1000 env steps at action repeat 8
            o2 = env.step(env.random_action(rng))[0]  # (obs, reward, terminated, truncated, info)
            obs.append(o); nxt.append(o2); episode.append(e)
            o = o2
    return env, np.array(obs), np.array(nxt), np.array(episode)


env, X_train, Y_train, ep_train = rollouts('train', 12, SEED)
_, X_eval, Y_eval, ep_eval = rollouts('eval', 4, SEED + 100)
kinds = env.kinds()
print(f'{ALL_KINDS}: {len(kinds)} dims = ' + ', '.join(f'{k} x{(kinds == k).sum()}' for k in dict.fromkeys(kinds)))
pole = env.layout.index('state:velocity1')
fig, axes = plt.subplots(1, 2, figsize=(11, 3), sharey=True)
for ax, (mode, X, ep) in zip(axes, (('train', X_train, ep_train), ('eval', X_eval, ep_eval))):
    steps = slice(0, 4 * 125)  # four episodes
    ax.plot(X[steps, pole], lw=1.4, label="state: the pole's angular velocity")
    for kind, style in (('spurious', '--'), ('flaky', ':')):
        ax.plot(X[steps, env.layout.index(f'{kind}:velocity1')], style, lw=1.1, label=f'its {kind} copy')
    ax.plot(X[steps, env.layout.index('heavy')], lw=0.6, alpha=0.7, label='a heavy dim')
    ax.set_title(f'{mode} mode, four episodes'); ax.set_xlabel('agent step')
axes[0].legend(fontsize=7, ncol=2)

# %% [markdown]
# Per episode, how each copy relates to its state dimension: the correlation of `spurious:velocity1` and
# `flaky:velocity1` with `state:velocity1` over each episode's 125 steps.

# %%
def episode_correlations(X, ep, kind):
    copy = env.layout.index(f'{kind}:velocity1')
    return np.array([np.corrcoef(X[ep == e, pole], X[ep == e, copy])[0, 1] for e in np.unique(ep)])


for kind in ('spurious', 'flaky'):
    c_train, c_eval = episode_correlations(X_train, ep_train, kind), episode_correlations(X_eval, ep_eval, kind)
    print(f'{kind:8s}: training episodes inverted {np.mean(c_train < 0):.0%} (of {len(c_train)}), '
          f'correlation {np.round(c_train, 2).min():+.2f} to {np.round(c_train, 2).max():+.2f}; '
          f'evaluation episodes inverted {np.mean(c_eval < 0):.0%}')
heavy = X_train[:, kinds == 'heavy']
noise = X_train[:, kinds == 'noise']
print(f'heavy dims: median |x| {np.median(np.abs(heavy)):.2f}, largest {np.abs(heavy).max():.0f}; '
      f'noise dims: median |x| {np.median(np.abs(noise)):.2f}, largest {np.abs(noise).max():.1f}')
assert (episode_correlations(X_train, ep_train, 'spurious') > 0.9).all()
assert (episode_correlations(X_eval, ep_eval, 'flaky') < -0.9).all()

# %% [markdown]
# The spurious copy never breaks in training (every episode's correlation is near +1); the flaky copy is
# inverted in some training episodes (each one with probability `FLAKY_BREAK_SHARE` = 30 %, drawn per
# episode, so a dozen episodes give a binomial count around 3.6). At evaluation both are inverted in every
# episode.
#
# ## Why a training loss cannot see a spurious copy
#
# Take the simplest loss there is, least squares, and ask it to predict the next state from the current
# observation. Fit three predictors on the **training** episodes: one that reads the 5 state dimensions,
# one that reads only their 5 spurious copies, one that reads only the 5 flaky copies. Then score all three
# on the training episodes and on the evaluation episodes (R², 1 is perfect, 0 is predicting the mean).
#
# The argument the table tests: during training `spurious_j = state_j + eps` with `eps ~ N(0, 0.1^2)`. For
# any function `f` of the state there is a function of the copies, `f(copy)`, that differs from it only
# through `eps`; so a loss computed on training data (the TD loss, the trial step's loss of Eq. 5, a
# least-squares fit) sees two copies of one signal, one slightly blurred, and can prefer the state only by
# the blur. Nothing in the training data says that the blurred copy will be inverted later.

# %%
from numpy.linalg import lstsq

state = kinds == 'state'


def r_squared(X, Y, cols, W):
    pred = np.c_[X[:, cols], np.ones(len(X))] @ W
    return 1 - ((Y[:, state] - pred) ** 2).sum() / ((Y[:, state] - Y[:, state].mean(0)) ** 2).sum()


fits = {}
for name in ('state', 'spurious', 'flaky'):
    cols = kinds == name
    W, *_ = lstsq(np.c_[X_train[:, cols], np.ones(len(X_train))], Y_train[:, state], rcond=None)
    fits[f'reads the {name} dims'] = {'training R2': r_squared(X_train, Y_train, cols, W),
                                      'evaluation R2': r_squared(X_eval, Y_eval, cols, W)}
fits = pd.DataFrame(fits).T
fits.round(3)

# %%
gap = fits.loc['reads the state dims', 'training R2'] - fits.loc['reads the spurious dims', 'training R2']
print(f'On training data the predictor that reads the spurious copies is {gap:.3f} R2 behind the one that reads '
      f'the state (the blur); at evaluation it scores {fits.loc["reads the spurious dims", "evaluation R2"]:.2f}.')
print(f'The flaky copies already fail in training (R2 {fits.loc["reads the flaky dims", "training R2"]:.2f}): '
      'a training loss can see that they mislead.')
# the same fit by hand for the state predictor: the normal equations
A = np.c_[X_train[:, state], np.ones(len(X_train))]
W_normal = np.linalg.solve(A.T @ A, A.T @ Y_train[:, state])
assert abs(r_squared(X_train, Y_train, state, W_normal) - fits.loc['reads the state dims', 'training R2']) < 1e-6

# %% [markdown]
# And the noise dimensions: fit the state predictor again with the 8 noise and 8 heavy dimensions added.
# Least squares gives them weights near 0 by itself, so zeroing those inputs (what a mask weight of 0
# would do) barely changes the loss: once a critic has learned to ignore a noise dimension, the mask's
# meta-gradient on it has little left to push. A noise dimension is harmless at test time for the same
# reason.

# %%
extra = state | (kinds == 'noise') | (kinds == 'heavy')
W_extra, *_ = lstsq(np.c_[X_train[:, extra], np.ones(len(X_train))], Y_train[:, state], rcond=None)
zeroed = W_extra.copy()
zeroed[:-1][(kinds[extra] != 'state')] = 0.0
with_noise, noise_zeroed = r_squared(X_train, Y_train, extra, W_extra), r_squared(X_train, Y_train, extra, zeroed)
print(f'training R2 with the 16 noise and heavy dims read: {with_noise:.4f}; their weights zeroed: {noise_zeroed:.4f} '
      f'(a change of {with_noise - noise_zeroed:.4f}); the largest weight on one of them '
      f'{np.abs(W_extra[:-1][kinds[extra] != "state"]).max():.3f}, on a state dim {np.abs(W_extra[:-1][kinds[extra] == "state"]).max():.2f}')

# %% [markdown]
# So the lab's first task, `+noise8+spurious5`, asks the mask for something no training loss can give: its
# spurious copies are the state on the training distribution, and its noise is ignored anyway. The two new
# kinds are built so that a training loss can see them: the flaky copy misleads in 30 % of training
# episodes, and a heavy dimension's rare large draws move any read-out of it by far more than its typical
# size. The argument is also in `lab.py`'s docstring and `docs/implementation-details.md`.
#
# ## The committed sweep: 10 seeds per method
#
# `data/results/lab_kinds_small/` trained base and DR2 on both tasks with 10 seeds each (the ablations, the
# oracle, the pinned mask and the faster mask with 5) at `small`, with the mask placed on the observation
# dimensions (`--set state_encoder=dimwise`: `omega_d` multiplies observation dimension `d` before the MLP
# encoder, so its weights read directly against the kinds; the paper's placement on `h` is the default,
# and notebook 09 reads it). With `TRAIN = True` (or at `ci`) the next cell trains seed `SEED`'s base and
# DR2 here instead of reading them.

# %%
from pathlib import Path

from dr2_lite.experiments import run_grid
from dr2_lite.lab_analysis import method_name
from dr2_lite.lab_plots import lab_returns
from dr2_lite.results import load_results

COMMITTED = Path('../data/results/lab_kinds_small')
NEW = 'cartpole_swingup-states+flaky5+heavy8'
CURRENT = 'cartpole_swingup-states+noise8+spurious5'
DIMWISE = {'state_encoder': 'dimwise'}
if BUDGET == 'small' and not TRAIN:
    LAB = COMMITTED / 'runs' / 'new'
    evals = load_results(LAB)
    evals = evals[evals['seed'] == SEED]
    print(f'read seed {SEED} of the committed runs in {LAB} (TRAIN = True trains it here instead)')
else:
    LAB = Path(f'../runs/lab_kinds/{BUDGET}')
    evals = run_grid(['sac'], ['base', 'dr2'], [NEW], [SEED], BUDGET, LAB, progress=True, agent_args=DIMWISE)
evals['method'] = [method_name(v, t) for v, t in zip(evals['variant'], evals['task'])]
fig, axes = lab_returns(evals)
evals.groupby('method').tail(1)[['method', 'env_step', 'train_dist_return', 'episode_return']]

# %% [markdown]
# **Predict:** will DR2 beat the base on the shifted distribution, over 10 paired seeds? The next cell pairs
# the committed runs' final returns by seed (DR2 minus base, the same seed) and gives the 95 % t interval
# over seeds.

# %%
from dr2_lite import stats

finals = {lab: pd.read_csv(COMMITTED / lab / 'final_returns.csv') for lab in ('new', 'current')}
rows = []
for lab, final in finals.items():
    by = {m: g.set_index('seed') for m, g in final.groupby('method')}
    for column, dist in (('train_return', 'training'), ('eval_return', 'shifted')):
        c = stats.paired_comparison(by['base'][column].to_dict(), by['dr2'][column].to_dict())
        rows.append({'lab': lab, 'distribution': dist, 'diff': c.mean, 'low': c.t_low, 'high': c.t_high,
                     'seeds': c.n, 'ahead': c.ahead})
paired = pd.DataFrame(rows)
oracle = finals['new'].query("method == 'oracle'")['eval_return'].mean()
base_shifted = finals['new'].query("method == 'base'")['eval_return'].mean()
for r in paired.itertuples():
    print(f"{r.lab:7s} {r.distribution:8s}: DR2 - base {r.diff:+.0f} (t [{r.low:+.0f}, {r.high:+.0f}]) over {r.seeds} "
          f"seeds, DR2 ahead on {r.ahead}: " + ('no difference detected' if r.low <= 0 <= r.high else
                                               'DR2 ahead' if r.low > 0 else 'DR2 behind'))
print(f'the oracle (true state only) scores {oracle:.0f} on the shifted distribution, the base {base_shifted:.0f} '
      f'(new kinds, means over seeds): the confounders cost {oracle - base_shifted:.0f}, and none of it comes back '
      'with DR2 by an amount 10 seeds can show.')
# the t interval by hand: mean +- t_{0.975, n-1} sd / sqrt(n)
from scipy.stats import t as student_t

d = (finals['new'].query("method == 'dr2'").set_index('seed')['eval_return']
     - finals['new'].query("method == 'base'").set_index('seed')['eval_return'])
half = student_t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
new_shifted = paired.iloc[1]
assert abs(d.mean() - half - new_shifted['low']) < 1e-9 and abs(d.mean() + half - new_shifted['high']) < 1e-9

# %% [markdown]
# ## The mask's weights per kind
#
# The input-site mask holds one weight per observation dimension. The **ratio** kind/state divides a
# kind's mean weight by the state dimensions' mean weight in the same run: 1 means the mask weighs that
# kind like the state, below 1 that it turned the kind down. Go back to your predictions 2 and 4, then read
# the plot: a dot per seed, the mean with its 95 % t interval over seeds.

# %%
from dr2_lite.lab_analysis import ratio_intervals
from dr2_lite.lab_plots import mask_ratios

labels = {'new': '+flaky5+heavy8', 'current': '+noise8+spurious5'}
per_seed = pd.concat([pd.read_csv(COMMITTED / lab / 'mask_ratio.csv').assign(lab=labels[lab]) for lab in labels])
per_seed = per_seed[per_seed['method'] == 'dr2']
intervals = pd.concat([ratio_intervals(g).assign(lab=lab) for lab, g in per_seed.groupby('lab', sort=False)])
fig, axes = mask_ratios(per_seed, intervals)
for r in intervals.itertuples():
    verdict = (f'turned down, by {1 - r.ratio:.0%}' if r.high < 1 else f'turned up, by {r.ratio - 1:.0%}' if r.low > 1
               else 'not told apart from the state (the interval covers 1)')
    print(f'{r.kind + "/state":15s} {r.ratio:.3f} (t [{r.low:.3f}, {r.high:.3f}], below 1 on {r.below} of {r.seeds} seeds): '
          f'{verdict}')

# %% [markdown]
# The mask does rank the heavy dimensions below the state on every seed, and the spurious copies a few per
# cent below; the noise dimensions and the flaky copies (which a training loss can see) are not told apart. None of it is large: the
# weights all sit near 0.6, and the differences are 1-12 % of that. Why so small, and why the heavy kind? The
# mask's meta-gradient, logged at every evaluation window (`meta_grad.csv`), says.
#
# ## What the meta-gradient saw
#
# In every run the loop writes, per mask dimension and evaluation window, the mean meta-gradient
# `dL_RL(theta', omega)/d omega` of the window's meta steps, the share of steps whose sign agrees with
# that mean, and how far the logit has travelled against the travel Adam allows (`mask_lr` per step).
# `push_vs_state` is a kind's mean meta-gradient minus the state dimensions': positive turns the kind down
# *relative to* the state, the right way for a confounder. **Predict** (your prediction 3): in the first
# window, before the mask has moved, which way does each kind go, and does it stay that way?

# %%
from dr2_lite.lab_analysis import window_pushes
from dr2_lite.lab_plots import meta_window

window = pd.read_csv(COMMITTED / 'new' / 'meta_window.csv')
window = window[window['method'] == 'dr2']
fig, axes = meta_window(window)
pushes = window_pushes(window)
for r in pushes.itertuples():
    print(f'{r.window:5s} window, {r.kind}: push {r.push:+.4f} (t [{r.low:+.4f}, {r.high:+.4f}]), '
          f'the right way on {r.right_way} of {r.seeds} seeds')
first = window[window['env_step'] == window['env_step'].min()]
print(f"in the first window the logits had travelled at most {first['travel'].max():.2f} "
      f"(of {first['allowed_travel'].iloc[0]:.2f} allowed): the mask had barely moved.")

# %% [markdown]
# Read it in three steps.
#
# 1. **Before the mask moves, the meta-gradient points the right way**: in the first window (the first 8000
#    env steps) both new kinds are pushed down relative to the state on every seed, with intervals above 0.
# 2. **Then it turns**: by the last window heavy is pushed *up* relative to the state on every seed. The
#    critic has learned by then, and what lowers the trial step's loss has changed. With the mask pinned at
#    0.5 (`mask_lr=0`, the next cell) the same turn happens, so it is the critic's, not a response to the
#    mask's own movement.
# 3. **The steps nearly cancel**: the sign agreement sits near 0.5 in every window (half the steps push each
#    way), and Adam moves each logit by about `mask_lr` per step whatever the gradient's size, so the logits
#    travel a fraction of what Adam allows. The heavy dims' meta-gradient is spiky (rare huge draws), which
#    inflates Adam's second-moment estimate and shrinks their steps: every logit drifts up together, the
#    heavy ones least. That, not a sustained push, is the heavy kind's ratio below 1.

# %%
pinned = pd.read_csv(COMMITTED / 'mask_pinned' / 'meta_window.csv')
pinned_pushes = window_pushes(pinned[pinned['method'] == 'dr2'])
both = pd.concat({'mask learning': pushes.set_index(['window', 'kind'])['push'],
                  'mask pinned': pinned_pushes.set_index(['window', 'kind'])['push']}, axis=1)
print(both.round(4).to_string())
last_heavy = pinned_pushes.set_index(['window', 'kind']).loc[('last', 'heavy')]
print(f"mask pinned, last window: heavy pushed {'up' if last_heavy.high < 0 else 'either way'} relative to the state "
      f"(t [{last_heavy.low:+.3f}, {last_heavy.high:+.3f}], {last_heavy.seeds - last_heavy.right_way} of "
      f"{last_heavy.seeds} seeds up)")
travel = window[window['env_step'] == window['env_step'].max()].groupby('kind')['travel'].mean()
print("logits' travel by the end, DR2: " + ', '.join(f'{k} {v:.2f}' for k, v in travel.items())
      + f" of {window['allowed_travel'].max():.2f} allowed")
# push_vs_state by hand from one run's meta_grad.csv: the kind's mean column g<i> minus the state's
run = next((COMMITTED / 'runs' / 'new').glob(f'*/sac-dr2/{NEW}/seed{SEED}'))
meta = pd.read_csv(run / 'meta_grad.csv').iloc[0]
new_kinds = make_env(NEW).kinds()
g = np.array([meta[f'g{i}'] for i in range(len(new_kinds))])
row = window[(window['seed'] == SEED) & (window['env_step'] == meta['env_step']) & (window['kind'] == 'heavy')]
assert abs(g[new_kinds == 'heavy'].mean() - g[new_kinds == 'state'].mean() - row['push_vs_state'].iloc[0]) < 1e-12

# %% [markdown]
# ## A faster mask
#
# At `mask_lr` 1e-3 the mask can travel at most 2.75 logits in 2750 meta steps. The sweep also ran
# `mask_lr` 0.01 (5 seeds, paired with 1e-3 by seed; `mask_lr.txt`):

# %%
print((COMMITTED / 'mask_lr.txt').read_text())

# %% [markdown]
# Ten times the step moves the heavy dims further down (their ratio is lower on 5 of 5 seeds, though the t
# interval over 5 seeds just covers no change) and changes nothing the returns can show; the other kinds
# stay within a few per cent of 1. A faster mask amplifies what Adam's
# per-coordinate steps already did; it does not find a direction the meta-gradient never held.
#
# ## `h` is not `z`: what RR decorrelates
#
# The RR loss (Eq. 1) acts on the projector's output `z`; the mask (Eq. 3) in the paper's placement
# multiplies the encoder's output `h`, which the actor and critic read. The first lab sweep
# (`data/results/lab_small`, 5 seeds, mask on `h`) measured how correlated each is, as the mean absolute
# off-diagonal **Pearson** (centred) correlation over 1000 replay observations, unlike the **uncentred** C
# of Eq. 2 that the agents train on and log (`center=False`).

# %%
corr = pd.read_csv('../data/results/lab_small/correlation.csv')
table = corr.groupby(['method', 'of'])['mean_abs_offdiag'].agg(['mean', 'min', 'max']).round(3)
print(table.to_string())
h = corr[corr['of'] == 'h'].pivot(index='seed', columns='method', values='mean_abs_offdiag')
z = corr[(corr['of'] == 'z') & (corr['method'] == 'dr2')].set_index('seed')['mean_abs_offdiag']
c = stats.paired_comparison(h['base'].to_dict(), h['dr2'].to_dict())
print(f"DR2's z is {(h['dr2'] / z).mean():.1f}x less correlated than its own h; DR2's h minus the base's h "
      f"{c.mean:+.3f} (t [{c.t_low:+.3f}, {c.t_high:+.3f}]) over {c.n} seeds: the decorrelation stays in the projector.")

# %% [markdown]
# ## Summary

# %%
print('Committed sweep, small budget (24k env steps, 10 seeds per task for base and DR2, input-site mask):')
for r in paired.itertuples():
    print(f'  returns, {r.lab} lab, {r.distribution}: DR2 - base {r.diff:+.0f} (t [{r.low:+.0f}, {r.high:+.0f}])')
for r in intervals.itertuples():
    print(f'  mask weight {r.kind}/state {r.ratio:.3f} (t [{r.low:.3f}, {r.high:.3f}]), below 1 on {r.below} of {r.seeds}')
for r in pushes[pushes['window'] == 'first'].itertuples():
    print(f'  first window, {r.kind}: pushed down relative to the state on {r.right_way} of {r.seeds} seeds')
if BUDGET == 'ci':
    print('At ci the runs trained in this notebook have seen 2000 env steps: they check the pipeline only.')

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
# Exercises 2 and 3 train one DR2 run each for the first evaluation window only (8000 env steps at `small`,
# about 30 s on one core; 2000 at `ci`), into `runs/lab_kinds/exercises-<budget>/`. One seed shows one seed:
# compare it with the committed 10-seed intervals above, and run a sweep (the README's commands with the
# task changed) before you trust a direction.
#
# 1. **Blur, not content.** In the current lab's first window (`current/meta_window.csv`), the spurious
#    copies and the noise dims are both pushed down relative to the state. *Predict* which is pushed harder,
#    using the least-squares argument, then pair the two pushes by seed with a t interval.
# 2. **Both copies in one task.** Train DR2 on `cartpole_swingup-states+spurious5+flaky5` for one window.
#    *Predict* from the identifiability argument which copy the first window pushes down harder relative to
#    the state, then read the run's `meta_grad.csv`.
# 3. **Fewer heavy dims.** Change the heavy kind's strength from 8 dims to 2
#    (`cartpole_swingup-states+flaky5+heavy2`) and train one window. Each heavy dim is read by its own input
#    weights, so *predict* whether a heavy dim's push and its weight ratio after the window change, and
#    compare them with the same seed's committed `+heavy8` run at 8000 env steps.

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1: a spurious copy is its state dimension plus a blur of sd 0.1, so the trial step's loss gains
# little from turning it down; a noise dim, while the critic still reads it early on, adds a full unit of
# variance. Expect noise pushed harder.
current = pd.read_csv(COMMITTED / 'current' / 'meta_window.csv')
current = current[(current['method'] == 'dr2') & (current['env_step'] == current['env_step'].min())]
push = current.pivot(index='seed', columns='kind', values='push_vs_state')
c = stats.paired_comparison(push['spurious'].to_dict(), push['noise'].to_dict())
print(f"first window, noise push minus spurious push: {c.mean:+.4f} (t [{c.t_low:+.4f}, {c.t_high:+.4f}]) over {c.n} "
      f"seeds, noise harder on {c.ahead}: " + ('noise is pushed harder' if c.t_low > 0 else
                                              'spurious is pushed harder' if c.t_high < 0 else 'not told apart'))
assert abs(c.mean - (push['noise'] - push['spurious']).mean()) < 1e-12

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2: the flaky copy contradicts its state dim in 30 % of training episodes, the spurious copy never
# does, so a loss computed on training data has a reason to turn the flaky copy down and only the blur's to
# turn the spurious one down: expect flaky pushed harder. One seed can say it the other way.
from dr2_lite.lab_analysis import meta_window_over_training

EXERCISES = Path(f'../runs/lab_kinds/exercises-{BUDGET}')
ONE_WINDOW = {'env_steps': 8000} if BUDGET == 'small' else {}
BOTH = 'cartpole_swingup-states+spurious5+flaky5'
run_grid(['sac'], ['dr2'], [BOTH], [SEED], BUDGET, EXERCISES, agent_args=DIMWISE, **ONE_WINDOW)
seen = meta_window_over_training(EXERCISES / 'sac-dr2' / BOTH / f'seed{SEED}')
first_both = seen[seen['env_step'] == seen['env_step'].min()].set_index('kind')
print(first_both[['push_vs_state', 'sign_agree', 'travel']].round(4).to_string())
harder = 'flaky' if first_both.loc['flaky', 'push_vs_state'] > first_both.loc['spurious', 'push_vs_state'] else 'spurious'
print(f'seed {SEED}, first window: the {harder} copies are pushed down harder relative to the state '
      '(one seed: a sweep over seeds decides)')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3: to first order a heavy dim's meta-gradient is its own (its own input weights), and Adam's step
# hardly depends on the gradient's size, so expect about the same push per dim and about the same ratio as
# with 8; more heavy dims do make the TD error spikier for every dim, so a change is possible.
from dr2_lite.lab_analysis import mask_weight_ratios

FEWER = 'cartpole_swingup-states+flaky5+heavy2'
run_grid(['sac'], ['dr2'], [FEWER], [SEED], BUDGET, EXERCISES, agent_args=DIMWISE, **ONE_WINDOW)
fewer_run = EXERCISES / 'sac-dr2' / FEWER / f'seed{SEED}'
fewer = mask_weight_ratios(fewer_run).set_index('kind')
fewer_push = meta_window_over_training(fewer_run).query("kind == 'heavy'")['push_vs_state'].iloc[0]
step = int(fewer['env_step'].iloc[0])
committed_mask = pd.read_csv(run / 'mask.csv').set_index('env_step')
w8 = committed_mask.loc[step] if step in committed_mask.index else None
heavy8_push = window[(window['seed'] == SEED) & (window['env_step'] == window['env_step'].min())
                     & (window['kind'] == 'heavy')]['push_vs_state'].iloc[0]
print(f'seed {SEED}, {step} env steps: heavy2 ratio {fewer.loc["heavy", "ratio"]:.3f}, push {fewer_push:+.4f}')
if w8 is not None:
    ratio8 = (w8[[f'w{i}' for i in np.flatnonzero(new_kinds == 'heavy')]].mean()
              / w8[[f'w{i}' for i in np.flatnonzero(new_kinds == 'state')]].mean())
    print(f'committed heavy8, same seed and step: ratio {ratio8:.3f}, first-window push {heavy8_push:+.4f}')
else:
    print(f'(the committed heavy8 run has no mask row at {step} env steps: compare at small)')
w = pd.read_csv(fewer_run / 'mask.csv').iloc[-1]
fewer_kinds = make_env(FEWER).kinds()
by_hand = w[[f'w{i}' for i in np.flatnonzero(fewer_kinds == 'heavy')]].mean() / w[[f'w{i}' for i in np.flatnonzero(fewer_kinds == 'state')]].mean()
assert abs(by_hand - fewer.loc['heavy', 'ratio']) < 1e-12
