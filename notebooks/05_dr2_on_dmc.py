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
DR2_ARGS = {}  # DR2Config fields to turn, e.g. {'beta_rr': 0.5, 'mask_lr': 3e-3, 'meta_mode': 'first_order'}:
#   a changed knob trains here (1-2 h at small), into a folder of its own
torch.manual_seed(SEED)
np.random.seed(SEED)
print(f'dr2_lite {dr2.__version__}, budget {BUDGET!r}')

# %% [markdown]
# # 05 · The full agent: SAC + DR2 on DeepMind Control
#
# **You will learn** how the pieces of notebooks 03 and 04 assemble into one update (Eq. 4 on $\theta$, then
# Eq. 5-6 on $\omega$), checked on one library update (the encoder's gradient is that of
# $L_{TD} + \beta L_{RR}$ at frozen $\omega$; the mask moves by an Adam step), and how to read what DR2 does
# during training: the two RR terms, the mean |off-diagonal C|, and the mask weights, all logged per episode
# in `train.csv`.
#
# **How long:** at `small` (the default) seconds: it reads the `sac + DR2` run shipped in
# `data/agents/sac-dr2/cartpole_swingup/seed10/` (its `train.csv`, `eval.csv` and fp16 policy; 40k env
# steps, trained by the command in `data/agents/README.md`) and trains nothing (29 s measured from a fresh
# clone, `data/results/notebooks_small/timing.csv`). `TRAIN = True` trains it here instead:
# about 2 hours (one 40k-env-step run), or seconds if notebook 00 or 01 already trained it with `TRAIN`
# (the run is shared: `runs/trained/<budget>/`). `ci` about 1 minute (a pipeline check); `full` several hours.

# %% [markdown]
# ## Notation: the paper and the code
#
# | paper | code | |
# |---|---|---|
# | $z_t^1$ (Eq. 3), the representation | `h = encoder(aug1(obs))`, 50-d | what the critic, the actor and the mask read |
# | $\omega$, $\tilde z = z \otimes \omega$ (Eq. 3) | `dr2.mask`, `omega = sigmoid(logits)`; `agent.masked(h)` | omega detached in the Eq. 4 step |
# | $z^A$, $z^B$ (Eq. 1-2) | `projector(h)`; `target_projector(target_encoder(aug2(obs)))` | the target branch: no gradient, EMA weights (`target_tau`, `tau_encoder`, both 0.05) |
# | $C$ (Eq. 2) | `cross_correlation(z_a, z_b, center=False)` | uncentred, as the paper writes it (notebook 03) |
# | $\theta$ (Eq. 4) | encoder, critic, projector: `critic_optimizer` | SAC's actor and temperature have their own steps |
# | $\mathcal L_{RL}$ | `twin_td_loss`: MSE of both Q heads to the TD target | `L_TD` below |
# | $\beta$, $\lambda$, $\ell_\theta$ | $\beta$ relative (`rr_share` 0.03 of the rest's gradient at `h`; `beta_rr` 0.1 first), `lambda_offdiag` $1/D$, `meta_lr` $10^{-3}$ | `DR2Config`, none given by the paper; the shipped agents ran `beta_rr` 0.1 (absolute) |
#
# ## Key equations and one update in pseudocode
#
# $$\theta \leftarrow \text{Adam}\big(\nabla_\theta\, [\,L_{TD}(\theta, \omega) + \beta\, L_{RR}(\theta)\,]\big)
#   \quad \text{(Eq. 4, } \omega \text{ frozen)}$$
#
# $$\theta' = \theta - \ell_\theta\, \nabla_\theta L_{TD}(\theta, \omega) \quad \text{(Eq. 6)}, \qquad
#   \text{logits} \leftarrow \text{Adam}\Big(\frac{d}{d\,\text{logits}}\, L_{TD}\big(\theta'(\omega), \omega\big)\Big)
#   \quad \text{(Eq. 5)}$$
#
# ```
# batch = replay.sample(); obs1, next_obs = aug(obs), aug(next_obs); obs2 = aug(obs)
# with no_grad:  h_next = target_encoder(next_obs) * omega        # the masked target features
#                target = r + gamma * (min Q'(h_next, a') - alpha log pi(a'|h_next)),  a' ~ pi(h_next)
#                z_b = target_projector(target_encoder(obs2))    # stop-gradient branch
# h = encoder(obs1)
# L_TD = mse(Q1(h * omega.detach(), a), target) + mse(Q2(...), target)
# L_RR = sum_i (1 - C_ii)^2 + lambda * sum_{i!=j} C_ij^2,  C = C(projector(h), z_b)   # uncentred
# critic_optimizer (Adam, theta).step on L_TD + beta * L_RR                         # Eq. 4
# g = d/d logits L_TD(theta'(logits), logits), theta' = theta_head - meta_lr * grad   # Eq. 5-6
# mask_optimizer (Adam, mask_lr).step on g        # each logit moves by about mask_lr, whatever |g|
# every 2 updates: actor, alpha on h * omega (detached); EMA of target encoder, critic, projector
# ```
#
# Why Adam and not the paper's plain gradient step: the paper does not name the mask's optimiser;
# MetaMask uses SGD with momentum, and dr2_lite keeps Adam at `mask_lr` $10^{-3}$ because
# `data/results/mask_design` found no design that beat it on the confounder lab (`DR2Config.mask_lr`,
# `mask_optimizer`). Adam divides by the gradient's running scale, so the mask's step size is set by
# `mask_lr`, not by the meta-gradient's size (checked below).

# %% [markdown]
# ## One update, in order (`dr2_lite/agents/sac.py`)
#
# 1. sample a batch; augment `obs` and `next_obs` (random shift);
# 2. TD target from the target encoder and target critic (the masked target features);
# 3. **Eq. 4**: the critic/encoder step on `L_TD + beta * L_RR`, with `z^A = projector(encoder(aug1(obs)))`,
#    `z^B = target_projector(target_encoder(aug2(obs)))`, and the mask frozen;
# 4. **Eq. 5-6**: the meta step: trial weights from the TD loss, and the mask from the TD loss at them.
#    Notebook 04 took $\theta$ to be every weight; here `DR2Config.meta_scope='head'` (the default) puts only
#    the weights *after* the conv stack (encoder trunk, its LayerNorm, the twin critic) into the trial
#    step, holding this update's conv features as constants. That keeps the meta step at about 1.4 base
#    updates instead of 3.2 (`docs/implementation-details.md`, row "theta of the trial step");
#    `meta_scope='all'` is the whole encoder and critic;
# 5. actor and temperature every 2 updates on the (detached) masked features; soft target updates.
#
# The data flow of one update (`~` marks an augmentation, `'` a target network, `[x]` what is frozen in
# that step):
#
# ```
#  obs ~aug1~> conv -> trunk -> h --(x omega [frozen])--> critic Q(h~, a) --> L_TD ----------+
#                               |                          actor pi(h~) (detached h~)         |
#                               +--> projector --> z^A --+                                    +--> Eq. 4: theta
#  obs ~aug2~> conv' -> trunk' -> h' --> projector' --> z^B +--> C (Eq. 2) --> beta * L_RR --+
#
#  meta step (Eq. 5-6): theta' = theta_head - lr * grad L_TD(theta_head, omega)   [conv features held]
#                       logits <- Adam(mask_lr) step on d/d logits L_TD(theta'(omega), omega)
# ```
#
# The same code runs from the command line: `python -m dr2_lite train --agent sac --dr2 --task cartpole_swingup`.

# %% [markdown]
# ## Eq. 4, checked on one library update
#
# A small `sac + DR2` (the library's `SACAgent` with the default `DR2Config`, narrow networks so it is
# fast) makes one `update` on a replay of random frames. A hook on its critic optimiser records the
# encoder's gradient at the moment of the $\theta$ step, and one on the mask optimiser the meta-gradient.
# Then, from a copy of the agent taken before the update and the same random draws, the loss of Eq. 4 is
# written out by hand: the TD target from the target networks, $L_{TD}$ on `h * omega` with $\omega$ a
# constant, $L_{RR}$ of Eq. 1 (uncentred) against the target branch, and its gradient in the encoder.

# %%
import copy

import torch.nn.functional as F

from dr2_lite.agents import AGENTS
from dr2_lite.replay import ReplayBuffer

torch.manual_seed(SEED)
rng = np.random.default_rng(SEED)
replay = ReplayBuffer(100, (3, 84, 84), (1,), frame_stack=3, seed=SEED)
for episode in range(2):
    replay.start_episode(rng.integers(0, 255, (3, 84, 84), dtype=np.uint8))
    for t in range(20):
        replay.add(rng.uniform(-1, 1, 1).astype(np.float32), float(rng.random()),
                   rng.integers(0, 255, (3, 84, 84), dtype=np.uint8), episode_end=t == 19)
sac = AGENTS['sac']
small_sac = sac.cls((9, 84, 84), (1,), sac.config(batch_size=16, hidden_dim=64, num_filters=8), dr2.DR2Config())
before, replay_before = copy.deepcopy(small_sac), copy.deepcopy(replay)

seen = {}
def at_theta_step(optimizer, args, kwargs):
    seen['encoder'] = [p.grad.clone() for p in small_sac.encoder.parameters()]
    seen['logits'] = small_sac.dr2.mask.logits.grad       # None: L_TD + beta L_RR did not reach omega

def at_mask_step(optimizer, args, kwargs):
    seen['meta_grad'] = small_sac.dr2.mask.logits.grad.clone()

hooks = [small_sac.critic_optimizer.register_step_pre_hook(at_theta_step),
         small_sac.dr2.mask_optimizer.register_step_pre_hook(at_mask_step)]
torch.manual_seed(SEED + 1)
small_sac.update(replay)                                  # the library's update, steps 1-7 of agents/base.py
for hook in hooks:
    hook.remove()

# %%
torch.manual_seed(SEED + 1)                               # the same draws, in the update's order
batch = replay_before.sample(16, n_step=1, gamma=before.cfg.gamma)
obs1, next_obs, obs2 = before.augment(batch['obs']), before.augment(batch['next_obs']), before.augment(batch['obs'])
omega = before.dr2.weights()                              # a constant: omega frozen
with torch.no_grad():
    h_next = before.target_encoder(next_obs) * omega
    z_b = before.dr2.target_projector(before.target_encoder(obs2))
    next_action, next_log_prob = before.actor(h_next)
    target = batch['reward'] + batch['discount'] * (torch.min(*before.target_critic(h_next, next_action))
                                                    - before.log_alpha.exp() * next_log_prob)
h = before.encoder(obs1)
q1, q2 = before.critic(h * omega, batch['action'])
L_td = F.mse_loss(q1, target) + F.mse_loss(q2, target)
L_rr = dr2.rr_loss(before.dr2.projector(h), z_b, lambda_offdiag=1 / before.dr2.cfg.proj_dim, center=False)
beta = before.dr2.beta()  # the weight in force at this update (beta_rr, or the relative beta's)
encoder_params = list(before.encoder.parameters())
eq4 = torch.autograd.grad(L_td + beta * L_rr, encoder_params, retain_graph=True)
td_only = torch.autograd.grad(L_td, encoder_params)

for got, want in zip(seen['encoder'], eq4):
    torch.testing.assert_close(got, want)
assert seen['logits'] is None
flat = lambda grads: torch.cat([g.flatten() for g in grads])  # noqa: E731
rr_part = ((flat(eq4) - flat(td_only)).norm() / flat(eq4).norm()).item()
td_part = (flat(td_only).norm() / flat(eq4).norm()).item()
assert rr_part > 0.01  # without the RR term the check would fail
print(f'the encoder gradient of one library update = grad of L_TD + {beta} * L_RR at frozen omega '
      f'({sum(p.numel() for p in encoder_params)} numbers); the mask had no gradient at that step')
print(f'in norm, the beta * L_RR part is {rr_part:.2f} and the L_TD part {td_part:.3f} of that gradient: at this '
      'fresh agent (random frames, untrained critic) the RR term dominates the encoder\'s gradient')
assert rr_part > td_part

# %% [markdown]
# The meta step that followed, read from the same update: Adam's first step is
# $-\text{lr}\; g / (|g| + \epsilon)$, so every logit moves by `mask_lr`, however large its meta-gradient.

# %%
moved = small_sac.dr2.logits() - before.dr2.logits()
g = seen['meta_grad']
mask_lr = before.dr2.cfg.mask_lr
torch.testing.assert_close(moved, -mask_lr * g / (g.abs() + 1e-8))   # Adam's first step (eps 1e-8)
print(f'|meta-gradient| per logit from {g.abs().min():.1e} to {g.abs().max():.1e} '
      f'({g.abs().max() / g.abs().min():.0f}x); |logit step| from {moved.abs().min():.2e} to {moved.abs().max():.2e} '
      f'(mask_lr {mask_lr:g})')

# %% [markdown]
# `trained_agents` loads the shipped run at `small` (unless `TRAIN`) and otherwise trains it here with
# the one training loop (`dr2.train(...)` from Python), into the folder notebooks 00, 01, 02 and 09 share.
# Either way `agent.run_dir` is the run folder whose logs we read, and `agent.provenance['command']` the
# command that trained it.

# %%
from dr2_lite.experiments import trained_agents

agent = trained_agents(BUDGET, seed=SEED, variants=('dr2',), runs='../runs/trained', train=TRAIN,
                       dr2_args=DR2_ARGS)['dr2']
run = agent.run_dir
print(f'run folder: {run}')
print(agent.train_config)

# %%
from dr2_lite.results import load_run

logs = load_run(run, 'train')
evals = load_run(run, 'eval')
logs[['env_step', 'episode_return', 'critic_loss', 'rr_invariance', 'rr_redundancy', 'rr_mean_abs_offdiag',
      'mask_min', 'mask_mean', 'mask_max', 'mask_below_half_max']].tail()

# %% [markdown]
# **Predict first:** will the mean |off-diagonal C| fall steadily once updates start, or can it rise again
# while the critic's loss grows? Will the mask's mean weight stay near its start of 0.5? The summary below
# reads the whole curves, not only their ends.

# %%
from dr2_lite.plots import training_logs

fig, axes = training_logs(logs, ['episode_return', 'critic_loss', 'rr_invariance', 'rr_mean_abs_offdiag',
                                 'mask_mean', 'meta_grad_norm'])

# %% [markdown]
# Note what the logged C is about: the **uncentred** $C$ of Eq. 2 (`center=False`) between the projector
# outputs $z^A$ and $z^B$ of one update's batch, averaged over the episode's updates; not the
# representation $h$ the critic, the actor and the mask read. A falling mean |off-diagonal C| says the *projector's* dimensions decorrelate;
# notebook 01 (section "`h` is not `z`") and notebook 04b set $h$'s and $z$'s correlations side by side,
# and in the confounder lab DR2's $h$ stays about as correlated as the base's.
#
# The mask itself after training: one weight per representation dimension, read from the exported policy
# (its logits are stored in fp16, about 3 significant digits). `mask_below_half_max` counts dimensions the
# mask has pushed below half of its largest weight.

# %%
from dr2_lite.plots import mask_weights_bar

omega = agent.dr2.weights()
fig, ax = mask_weights_bar(omega.numpy(), title=f'DR2 mask after {int(logs.env_step.max())} env steps')

# %% [markdown]
# ## Summary

# %%
updating = logs.dropna(subset=['rr_invariance'])  # episodes before the first update log no losses
first, last = updating.iloc[0], logs.iloc[-1]
source = 'shipped in data/agents' if agent.shipped else 'trained here'
print(f"budget {BUDGET!r} ({source}): {int(last['env_step'])} env steps, {int(evals['env_step'].max())} at the last "
      "evaluation")
print(f"from the first episode with updates (env step {int(first['env_step'])}) to the last: "
      f"RR invariance {first['rr_invariance']:.2f} -> {last['rr_invariance']:.2f}; "
      f"mean |off-diag C| {first['rr_mean_abs_offdiag']:.3f} -> {last['rr_mean_abs_offdiag']:.3f}")
for col in ('rr_mean_abs_offdiag', 'critic_loss'):  # the whole curve: where it bottomed out, where it peaked after
    series = updating.set_index('env_step')[col].dropna()
    low_step = series.idxmin()
    after = series.loc[low_step:]
    high_step = after.idxmax()
    line = (f"  {col}: min {series.min():.3f} at env step {int(low_step)}, then max {after.max():.3f} at "
            f"{int(high_step)}, last {series.iloc[-1]:.3f}")
    if after.max() > 2 * series.min() and col == 'rr_mean_abs_offdiag':
        line += (f"; it rose again after its minimum (critic loss there "
                 f"{updating.set_index('env_step')['critic_loss'].get(high_step, float('nan')):.2f})")
    print(line)
print(f"mask weights now in [{omega.min():.3f}, {omega.max():.3f}], mean {omega.mean():.3f}")
print(f"final evaluation return {evals['episode_return'].iloc[-1]:.1f} (random policy: see notebook 00's floor)")
if BUDGET == 'ci':
    print('ci budget: the numbers only show the logging works.')

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
#
# 1. **Read $\lambda$ off the logs.** `train.csv` logs `rr_loss`, `rr_invariance` and `rr_redundancy` per
#    episode (means over its updates). Recover the $\lambda$ the agent used from them, and check it against
#    `agent.dr2.lambda_offdiag`.
# 2. **Which term dominates?** Plot the redundancy term's share of the RR loss,
#    $\lambda\,\text{redundancy} / L_{RR}$, over training. *Predict first:* the invariance term starts near
#    its maximum $D$ when the projector is random; does the redundancy term's share rise as the views come
#    to agree, or do both terms fall together?
# 3. **How fast does RR act?** Find the first logged episode at which the mean |off-diagonal C| is below
#    half its first logged value, and how many updates that took.
# 4. **One DR2 update by hand.** The cells of "Eq. 4 on one library update" wrote the theta step's gradient.
#    Finish that update yourself and check each part against the library's (`small_sac` after
#    `small_sac.update(replay)`, `before` as it was):
#    (a) **the meta step**: with the conv features as constants (`meta_scope='head'`) and theta the weights
#    after the theta step (the library runs the meta step second), the trial weights
#    $\theta' = \theta - \ell\,\nabla_\theta L_{TD}(\theta, \omega)$ (Eq. 6, kept in the graph), the
#    meta-gradient $\nabla_{\text{logits}} L_{TD}(\theta', \omega)$ (Eq. 5) and the mask's Adam step;
#    (b) **the theta step**: the encoder's new weights after Adam's first step on the Eq. 4 gradient.

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1: each logged value is a mean over the episode's updates, and L_RR is linear in the two terms,
# so rr_loss = rr_invariance + lambda * rr_redundancy holds for the means too.
rr_rows = logs.dropna(subset=['rr_loss', 'rr_invariance', 'rr_redundancy'])
lam_logged = ((rr_rows['rr_loss'] - rr_rows['rr_invariance']) / rr_rows['rr_redundancy']).median()
print(f'lambda from the logs {lam_logged:.5f}; agent.dr2.lambda_offdiag {agent.dr2.lambda_offdiag:.5f}')
assert abs(lam_logged - agent.dr2.lambda_offdiag) < 1e-3 * agent.dr2.lambda_offdiag + 1e-6

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2: both terms fall; which falls faster is a property of the run, so read it off the curve rather
# than assume it (the shipped small run's share drifts down, a ci run's up).
import matplotlib.pyplot as plt

share = agent.dr2.lambda_offdiag * rr_rows['rr_redundancy'] / rr_rows['rr_loss']
fig, ax = plt.subplots(figsize=(5, 3))
ax.plot(rr_rows['env_step'], share)
ax.set(xlabel='env step', ylabel='redundancy share of $L_{RR}$', ylim=(0, 1))
trend = 'rose' if share.iloc[-1] > share.iloc[0] + 0.05 else 'fell' if share.iloc[-1] < share.iloc[0] - 0.05 else 'stayed'
print(f'redundancy share: first {share.iloc[0]:.2f}, last {share.iloc[-1]:.2f}: it {trend} '
      '(by more than 0.05)' if trend != 'stayed' else f'redundancy share: first {share.iloc[0]:.2f}, '
      f'last {share.iloc[-1]:.2f}: within 0.05, both terms fell together')
# rr_loss = invariance + lambda * redundancy (Solution 1), so the share is also 1 - invariance / rr_loss
np.testing.assert_allclose(share, 1 - rr_rows['rr_invariance'] / rr_rows['rr_loss'], rtol=1e-3, atol=1e-6)

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3
offdiag = rr_rows.set_index('env_step')['rr_mean_abs_offdiag']
below = offdiag[offdiag < offdiag.iloc[0] / 2]
if len(below):
    step = int(below.index[0])
    updates_then = int(rr_rows.loc[rr_rows['env_step'] <= step, 'updates'].sum())
    print(f'mean |off-diag C| fell below half its first value ({offdiag.iloc[0]:.3f}) at env step {step}, '
          f'after {updates_then} updates')
else:
    print(f'mean |off-diag C| never fell below half its first value ({offdiag.iloc[0]:.3f}) in this run')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 4: (a) the meta step, from the trial step to the mask update
from torch.func import functional_call

cfg = before.dr2.cfg
features = before.encoder.forward_conv(obs1).detach()   # this update's conv features, constants ('head')
theta = {k: v.detach().requires_grad_(True) for k, v in small_sac.encoder_q.named_parameters()
         if not k.startswith('encoder.convs.')}          # trunk, LayerNorm, critic: after the theta step
logits = before.dr2.logits().requires_grad_(True)

def L_td_at(params, lg):
    mask = lambda h: h * cfg.mask_scale * torch.sigmoid(lg)  # noqa: E731  (Eq. 3 at logits lg)
    q = functional_call(small_sac.encoder_q, params, (features, mask, True, batch['action']))
    return F.mse_loss(q[0], target) + F.mse_loss(q[1], target)

grads = torch.autograd.grad(L_td_at(theta, logits), list(theta.values()), create_graph=True)
trial = {k: v - cfg.meta_lr * g for (k, v), g in zip(theta.items(), grads)}   # Eq. 6, in the graph
meta_grad, = torch.autograd.grad(L_td_at(trial, logits), logits)               # Eq. 5, second order
torch.testing.assert_close(meta_grad, seen['meta_grad'])
new_logits = before.dr2.logits() - cfg.mask_lr * meta_grad / (meta_grad.abs() + 1e-8)  # Adam's first step
torch.testing.assert_close(new_logits, small_sac.dr2.logits())

# (b) the theta step: Adam's first step on the Eq. 4 gradient, for every encoder weight
lr = before.cfg.lr
for old, g, new in zip(before.encoder.parameters(), eq4, small_sac.encoder.parameters()):
    torch.testing.assert_close(old.detach() - lr * g / (g.abs() + 1e-8), new.detach())
print(f'by hand = library: the meta-gradient ({meta_grad.numel()} logits), the new logits, and all '
      f'{sum(p.numel() for p in small_sac.encoder.parameters())} encoder weights after the theta step')
