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
# # 04 · The dimensional mask and its meta-learning (Eq. 3-6)
#
# **You will learn** what the mask is (Eq. 3); how the trial weights (Eq. 6) and the second-order
# meta-gradient of Eq. 5 are computed, written out by the chain rule and checked term by term; the
# finite-difference (DARTS) approximation, written out; how the three `meta_mode`s differ on a toy and on
# the trained agents; a mask learning to suppress planted confounding dimensions, with the control that
# shows this toy does *not* need the trial step; and why a mask weight alone is not "the importance" of a
# dimension (a scale symmetry).
#
# **How long:** under a minute at `ci` and at `small` (48 s measured at `small` from a fresh clone with two training runs sharing the cores,
# `data/results/notebooks_small/timing.csv`); `full` longer (longer toy runs, three seeds for the control).
#
# **Notation.** The paper writes the representation the mask multiplies as $z$ (Eq. 3); the code calls it
# `h` (its $z$ is the projector output of Eq. 1-2, notebook 03). $\omega$ is the mask, $\theta$ the
# network weights, $\ell$ the trial step size (`lr` here, `DR2Config.meta_lr` in an agent), $L$ the RL loss.
# The library's $\omega$ is `scale * sigmoid(logits)` and it differentiates in the **logits**; the chain
# rule below is the same with $\omega$ read as the logits.

# %% [markdown]
# ## Eq. 3: one weight per dimension
#
# $\tilde z = z \odot \omega$. dr2_lite parameterises $\omega = \sigma(\text{logits})$ with logits at 0, so
# every weight starts at 0.5 and stays in $(0, 1)$.

# %%
# NBVAL_CHECK_OUTPUT
mask = dr2.DimensionalMask(5)
z = torch.arange(10.0).view(2, 5)
print(mask.weights())
torch.testing.assert_close(mask(z), z * 0.5)

# %% [markdown]
# ## Eq. 6 and Eq. 5 on a tiny model, by hand
#
# A linear model $f_\theta(x) = W x + b$ reads masked inputs; $L_{RL}$ is a squared error.
#
# 1. trial weights $\theta' = \theta - \ell\,\nabla_\theta L(\theta, \omega)$ (Eq. 6), keeping the graph so
#    that $\theta'$ is a function of $\omega$;
# 2. the meta objective $L(\theta'(\omega), \omega)$ (Eq. 5) and its gradient in the logits. It is
#    *second order*: differentiating $\theta'$ in $\omega$ differentiates a gradient.

# %%
torch.manual_seed(SEED)
x, y = torch.randn(32, 5), torch.randn(32, 1)
net = torch.nn.Linear(5, 1)
lr = 0.1
logits = torch.zeros(5, requires_grad=True)

def loss_at(W, b, logits):
    return ((x * torch.sigmoid(logits)) @ W.T + b - y).pow(2).mean()

W, b = net.weight.detach().requires_grad_(), net.bias.detach().requires_grad_()
gW, gb = torch.autograd.grad(loss_at(W, b, logits), (W, b), create_graph=True)
W_trial, b_trial = W - lr * gW, b - lr * gb                       # Eq. 6
meta_loss = loss_at(W_trial, b_trial, logits)                     # Eq. 5 objective
by_hand = torch.autograd.grad(meta_loss, logits)[0]

def rl_loss(params, lg):
    out = torch.func.functional_call(net, params, (x * torch.sigmoid(lg),))
    return (out - y).pow(2).mean()

library = dr2.mask_meta_grad(rl_loss, dict(net.named_parameters()), torch.zeros(5), lr, mode='second_order')
torch.testing.assert_close(by_hand, library)
print(by_hand)


# %% [markdown]
# ## The meta-gradient, written out
#
# Autograd did the differentiation above. Written out, $\theta'(\omega) = \theta - \ell\,\nabla_\theta
# L(\theta, \omega)$ depends on $\omega$ through the gradient, $\partial \theta' / \partial \omega =
# -\ell\, \nabla^2_{\theta\omega} L(\theta, \omega)$, and the chain rule on $L(\theta'(\omega), \omega)$ gives
#
# $$\frac{d}{d\omega} L\big(\theta'(\omega), \omega\big)
#   = \underbrace{\nabla_\omega L(\theta', \omega)}_{\text{first order: } \theta' \text{ held fixed}}
#   \;-\; \ell\, \underbrace{\nabla^2_{\omega\theta} L(\theta, \omega)\, v}_{\text{Hessian-vector product}},
#   \qquad v = \nabla_{\theta'} L(\theta', \omega).$$
#
# Note where each term is evaluated: the direct term and $v$ at the trial weights $\theta'$, the mixed
# second derivative at the current weights $\theta$ (that is where the trial step took its gradient).
# The Hessian-vector product needs no Hessian: it is the $\omega$-gradient of the scalar
# $\nabla_\theta L(\theta, \omega) \cdot v$ with $v$ held constant. Below, each term by hand, and their
# sum against the library.

# %%
lg = torch.zeros(5, requires_grad=True)
theta = {k: v.detach().requires_grad_(True) for k, v in net.named_parameters()}
grad_theta = torch.autograd.grad(rl_loss(theta, lg), list(theta.values()), create_graph=True)  # a function of omega
theta_trial = {k: (t - lr * g).detach().requires_grad_(True) for (k, t), g in zip(theta.items(), grad_theta)}
direct, *v = torch.autograd.grad(rl_loss(theta_trial, lg), [lg, *theta_trial.values()])  # at theta'
hvp = torch.autograd.grad(sum((g * vi).sum() for g, vi in zip(grad_theta, v)), lg)[0]     # at theta, v constant
chain_rule = direct - lr * hvp

torch.testing.assert_close(chain_rule, by_hand)
torch.testing.assert_close(chain_rule, library)
torch.testing.assert_close(direct, dr2.mask_meta_grad(rl_loss, dict(net.named_parameters()), torch.zeros(5), lr,
                                                      mode='first_order'))
share = ((lr * hvp).norm() / chain_rule.norm()).item()
assert share > 1e-3  # the second term is not negligible here, so the check above could have failed without it
print(f'the second-order term is {100 * share:.1f} % of the meta-gradient at trial step {lr}; '
      'direct term = mode "first_order", their sum = mode "second_order"')


# %% [markdown]
# ## The finite-difference (DARTS) approximation, written out
#
# MetaMask (after DARTS) avoids the second backward pass: the Hessian-vector product is a directional
# derivative of $\nabla_\omega L$ along $v$, so a central difference in $\theta$ estimates it from two
# ordinary gradients,
#
# $$\nabla^2_{\omega\theta} L(\theta, \omega)\, v \;\approx\;
#   \frac{\nabla_\omega L(\theta + r v, \omega) - \nabla_\omega L(\theta - r v, \omega)}{2r},
#   \qquad r = \frac{\varepsilon}{\lVert v \rVert},$$
#
# with $\varepsilon$ = `fd_eps` (0.01 by default). That is `mode='finite_difference'`
# (`dr2_lite/mask.py`, `mask_meta_grad`): the first-order term minus $\ell$ times this estimate.

# %%
fd_eps = 0.01
r = fd_eps / torch.sqrt(sum((vi * vi).sum() for vi in v))

def grad_omega_at(sign):
    shifted = {k: (t + sign * r * vi).detach() for (k, t), vi in zip(theta.items(), v)}
    return torch.autograd.grad(rl_loss(shifted, lg), lg)[0]

hvp_fd = (grad_omega_at(+1) - grad_omega_at(-1)) / (2 * r)
darts = direct - lr * hvp_fd
torch.testing.assert_close(darts, dr2.mask_meta_grad(rl_loss, dict(net.named_parameters()), torch.zeros(5), lr,
                                                     mode='finite_difference', fd_eps=fd_eps))
torch.testing.assert_close(hvp_fd, hvp, rtol=1e-3, atol=1e-5)
hvp_error = ((hvp_fd - hvp).norm() / hvp.norm()).item()
print(f'finite-difference Hessian-vector product off the exact one by {hvp_error:.1e} (relative)')


# %% [markdown]
# On this linear model $\nabla_\omega L$ is a quadratic function of $\theta$, and a central difference of a
# quadratic has no truncation error: what the line above prints is float32 rounding. On the trained agents
# the same estimate is off by about a percent (the measurement two sections below).
#
# ## Checked against a finite difference in $\omega$
#
# A different finite difference, one that checks the whole derivation rather than approximating a part of
# it: nudge one logit by $\pm\varepsilon$, redo the trial step, and difference the meta objective itself.
# It costs two trial steps per dimension (the DARTS one costs two gradients in all), and it must give the
# exact gradient: the derivation has no approximation in it.

# %%
def meta_objective(lg):
    trial = dr2.trial_weights(lambda p: rl_loss(p, lg), dict(net.named_parameters()), lr, create_graph=False)
    return rl_loss(trial, lg).item()

eps = 1e-3
fd = torch.tensor([(meta_objective(torch.zeros(5) + eps * e) - meta_objective(torch.zeros(5) - eps * e)) / (2 * eps)
                   for e in torch.eye(5)])
torch.testing.assert_close(fd, library, atol=2e-4, rtol=2e-3)
print('finite difference agrees to', f'{(fd - library).abs().max():.1e}')

# %% [markdown]
# ## Three modes: exact, first order, finite difference
#
# `second_order` is exact. `first_order` treats $\theta'$ as a constant (one reading of the paper's remark
# that back-propagation is excluded while computing the trial weights). `finite_difference` is the DARTS
# approximation MetaMask uses: two extra gradient evaluations instead of a Hessian-vector product.

# %%
modes = {m: dr2.mask_meta_grad(rl_loss, dict(net.named_parameters()), torch.zeros(5), lr, mode=m)
         for m in ('second_order', 'first_order', 'finite_difference')}
exact = modes['second_order']
toy_cosine = {}
for m, g in modes.items():
    toy_cosine[m] = torch.nn.functional.cosine_similarity(g, exact, dim=0).item()
    print(f'{m:>17}: |g| {g.norm():.4f}, cosine to exact {toy_cosine[m]:.4f}')
assert toy_cosine['finite_difference'] > 0.99

# %% [markdown]
# ## What the agents measured: the modes on trained agents
#
# On the toy the three modes nearly agree. The agents measured the same three at the final weights of
# trained `sac + DR2` runs (`data/results/meta_modes/`, made by `scripts/measure_meta_modes.py`; its README
# has the command): the pixel cartpole run shipped in `data/agents/` (one run) and the five DR2 seeds of
# the confounder lab (state vectors with planted noise), 8 replay batches each, the default `meta_lr`
# $10^{-3}$. `cosine` is the mean cosine of a mode's gradient with the exact one; `correction_share` is
# $\lVert g_{2nd} - g_{1st} \rVert / \lVert g_{2nd} \rVert$; `relative_error` how far a mode's estimate of
# the second-order correction is off (1 for first order by definition).

# %%
import pandas as pd

meta_modes = pd.read_csv('../data/results/meta_modes/meta_modes.csv')
meta_modes['agent'] = meta_modes['task'].map(lambda t: 'lab sac + DR2' if 'noise' in t else 'pixel sac + DR2')
meta_modes['mode'] = meta_modes['mode'] + meta_modes['fd_eps'].map(lambda e: '' if pd.isna(e) else f' (fd_eps {e:g})')
modes_table = (meta_modes[meta_modes['fd_eps'].isna() | (meta_modes['fd_eps'] == 0.01)]
               .groupby(['agent', 'mode'])[['cosine', 'relative_error', 'correction_share']].median())
modes_table['runs'] = meta_modes.groupby(['agent', 'mode'])['run'].nunique()
print(modes_table.round(3).to_string())

# %%
fo = modes_table.xs('first_order', level='mode')
fd = modes_table.xs('finite_difference (fd_eps 0.01)', level='mode')
print(f"On the trained agents the second-order correction is {fo['correction_share'].min():.2f}-"
      f"{fo['correction_share'].max():.2f} times the exact meta-gradient (the 5-d toy at trial step {lr}: {share:.3f}), "
      f"and first order points against the exact gradient (median cosine {fo.loc['pixel sac + DR2', 'cosine']:.2f} "
      f"pixel, {fo.loc['lab sac + DR2', 'cosine']:.2f} lab; toy: {toy_cosine['first_order']:.3f}); finite differences "
      f"stay within {100 * fd['relative_error'].max():.1f} % of the correction (cosine >= {fd['cosine'].min():.4f}).")
assert (fo['cosine'] < 0).all() and (fd['cosine'] > 0.99).all()

# %% [markdown]
# So where it was measured, the mode matters: first order is not a small approximation of Eq. 5 on a
# trained agent, it is a different direction. This is one point of training per run (the final weights),
# 8 batches; it does not say how the modes compare early in training, nor whether following the exact
# direction trains a better mask.

# %% [markdown]
# ## The mask finds planted confounders
#
# Four informative input dimensions and four loud noise dimensions (a toy
# regression problem; notebook 02's planted confounder is a different toy). $\theta$
# trains on the loss with $\omega$ frozen (Eq. 4), and $\omega$ only through the meta step (Eq. 5-6).
# The noise dimensions hurt the trial step's loss, so their weights fall.
#
# **Predict first:** all eight weights start at 0.5. Where will the informative ones and the noise ones end
# after the run, and will any noise weight reach 0?

# %%
d_inf, d_noise = 4, 4
steps = {'ci': 300, 'small': 1000, 'full': 1000}[BUDGET]
TRIAL_LR = 0.01  # the trial step size l of Eq. 6 in this toy

def confounder_toy(n_steps, mode='second_order', seed=SEED, loud_informative=False):
    """Train the toy; return the mask weights after every step (n_steps, 8), the model and the mask.
    ``mode``: a ``meta_mode`` of ``dr2.mask_meta_grad``, or ``'joint'`` (no trial step: omega descends
    the gradient of L(theta, omega) itself, the control below)."""
    torch.manual_seed(seed)
    model, m = torch.nn.Linear(d_inf + d_noise, 1), dr2.DimensionalMask(d_inf + d_noise)
    o_theta, o_mask = torch.optim.SGD(model.parameters(), lr=0.01), torch.optim.Adam(m.parameters(), lr=0.02)
    weights = []
    for _ in range(n_steps):
        sig, loud = torch.randn(128, d_inf), 3.0 * torch.randn(128, d_noise)
        xs = torch.cat([sig, loud], 1)
        ys = sig.sum(1, keepdim=True) + (loud.sum(1, keepdim=True) / 3 if loud_informative else 0.0)
        fit = (model(xs * m.weights().detach()) - ys).pow(2).mean()       # Eq. 4, omega frozen
        o_theta.zero_grad(); fit.backward(); o_theta.step()

        def toy_loss(p, lg):
            return (torch.func.functional_call(model, p, (xs * m.weights(lg),)) - ys).pow(2).mean()
        o_mask.zero_grad()
        if mode == 'joint':                                                 # d/d omega L(theta, omega)
            m.logits.grad = torch.autograd.grad(toy_loss(dict(model.named_parameters()), m.logits), m.logits)[0]
        else:                                                               # Eq. 5-6
            m.logits.grad = dr2.mask_meta_grad(toy_loss, dict(model.named_parameters()), m.logits, TRIAL_LR,
                                               mode=mode)
        o_mask.step()
        weights.append(m.weights().detach().numpy().copy())
    return np.array(weights), model, m

trace, net, mask = confounder_toy(steps)

# %%
from dr2_lite.plots import mask_trajectories

fig, ax = mask_trajectories(trace, groups={'informative': range(d_inf), 'noise': range(d_inf, d_inf + d_noise)})

# %%
final = trace[-1]
print(f'after {steps} meta steps: informative weights {final[:d_inf].round(2)}, noise weights {final[d_inf:].round(2)}')
assert final[d_inf:].max() < final[:d_inf].min()
print('every noise weight ended below every informative weight')

# %% [markdown]
# ## A control: does this toy need the trial step?
#
# The run above shows a mask trained by Eq. 5-6 finding the confounders. It does not show that Eq. 5-6 is
# what found them. The control: train $\omega$ exactly as before but on the gradient of $L(\theta, \omega)$
# itself (`'joint'`: no trial step, $\omega$ and $\theta$ descending the same loss side by side), and, in
# between, `'first_order'` (the trial step taken, but not differentiated through).
#
# **Predict first:** will the joint mask still separate the two groups, and by how much will its weights
# differ from the second-order mask's?

# %%
control_seeds = [SEED] if BUDGET == 'ci' else [1, 2, 3]
control = []
for seed in control_seeds:
    for mode in ('second_order', 'first_order', 'joint'):
        w = trace[-1] if (seed, mode) == (SEED, 'second_order') else confounder_toy(steps, mode, seed)[0][-1]
        control.append({'seed': seed, 'mode': mode, 'informative min': w[:d_inf].min(),
                        'informative max': w[:d_inf].max(), 'noise min': w[d_inf:].min(),
                        'noise max': w[d_inf:].max(), 'separated': w[d_inf:].max() < w[:d_inf].min(),
                        'weights': w})
control = pd.DataFrame(control)
print(control.drop(columns='weights').round(2).to_string(index=False))

# %%
by_mode = {(r.seed, r.mode): r.weights for r in control.itertuples()}
gap = max(np.abs(by_mode[(s, 'joint')] - by_mode[(s, 'second_order')]).max() for s in control_seeds)
print(f"{int(control['separated'].sum())} of {len(control)} runs ({len(control_seeds)} seed(s) x 3 modes) end with "
      f"every noise weight below every informative one; joint and second-order weights differ by at most {gap:.2f}.")
if control['separated'].all():
    print('So on this toy the trial step is not needed: plain gradient descent on L(theta, omega) finds the '
          'planted confounders as well. The toy shows the mask *can* suppress them; it is no evidence for Eq. 5-6.')
assert control.loc[control['mode'] == 'joint', 'separated'].all()

# %% [markdown]
# Why: the second-order term is $\ell$ times a Hessian-vector product, and with the toy's trial step
# $\ell = 0.01$ it is a small correction (exercise 1 measures how it grows with $\ell$), while the
# first-order gradient at $\theta'$ is one small SGD step away from the joint gradient at $\theta$. Where
# the trial step would matter is where the correction is large: on the trained agents above it is larger
# than the gradient it corrects. A toy that showed Eq. 5-6 changing *which* dimensions are kept is still
# to be built.

# %% [markdown]
# ## The scale symmetry: a weight is not an importance
#
# The mask's output feeds a linear layer, $f(x) = W (x \odot \omega) + b = \sum_k W_{:,k}\, \omega_k\, x_k + b$.
# Only the products $W_{:,k}\,\omega_k$ enter the function: scaling $\omega_k$ by $c > 0$ and the column
# $W_{:,k}$ by $1/c$ gives the same network. So "dimension $k$ matters little" can be written with a small
# $\omega_k$ or with a small column of $W$, and which one training picks depends on learning rates,
# initialisation and the optimiser, not on the task alone. The same holds in an agent: $\omega$ multiplies
# $h$, which the critic's and the actor's first `Linear` layers read (`dr2_lite/nets.py`), so each
# $\omega_k$ trades off against column $k$ of those layers. (The library's $\omega$ lies in $(0, $`scale`$)$,
# so $c$ is limited to keep $c\,\omega_k$ inside it.)

# %%
c = torch.ones(d_inf + d_noise)
c[0], c[d_inf] = 0.5, 1.8                              # halve one informative weight, raise one noise weight
omega_now = mask.weights().detach()
assert (omega_now * c).max() < mask.scale            # still a valid mask
probe = torch.randn(64, d_inf + d_noise)
rescaled = torch.nn.Linear(d_inf + d_noise, 1)
with torch.no_grad():
    rescaled.weight.copy_(net.weight / c)
    rescaled.bias.copy_(net.bias)
    torch.testing.assert_close(rescaled(probe * omega_now * c), net(probe * omega_now))
print('omega_k * c with W[:, k] / c: the same outputs on 64 random inputs')
print(f'omega     {omega_now.numpy().round(2)}')
print(f'omega * c {(omega_now * c).numpy().round(2)}  (same function: now noise dim {d_inf} outweighs '
      f'informative dim 0: {omega_now[d_inf] * c[d_inf]:.2f} > {omega_now[0] * c[0]:.2f})')
effective = (net.weight.detach()[0] * omega_now).numpy()
print(f'W[0, k] * omega_k, what the function uses: {effective.round(3)}')

# %%
noise_eff, inf_eff = np.abs(effective[d_inf:]).max(), np.abs(effective[:d_inf]).min()
by_omega = final[:d_inf].min() / final[d_inf:].max()
print(f"In the trained toy the noise dimensions' weights are {final[d_inf:].min():.2f}-{final[d_inf:].max():.2f}, "
      f"but their effective gains |W[0, k] omega_k| are at most {noise_eff:.1e} against at least {inf_eff:.3f} for the "
      f"informative ones: the function has switched them off by a factor of {inf_eff / noise_eff:.0e} or more, of "
      f"which omega accounts for {by_omega:.1f}; the rest is in W.")
assert noise_eff < inf_eff and inf_eff / noise_eff > 10 * by_omega
late = trace[-steps // 10:, d_inf:]
print(f"And once W[0, k] is near 0 the mask stops: the direct (first-order) term of dL/d omega_k carries a factor "
      f"W[0, k], and the noise weights "
      f"moved by at most {np.abs(late - late[0]).max():.1e} over the last {steps // 10} steps. That is why none "
      "of them reaches 0.")

# %% [markdown]
# Exercise 2 below shows the same thing from the other side: dimensions that carry as much of $y$ as the
# informative ones, but at 3x the scale, get a lower weight, because $W$ needs only a third of the gain
# for them. Read a mask weight as "what this mask, with this network, ended at", and compare the
# effective gains $W_{:,k}\,\omega_k$ (or, in an agent, a masking test like notebook 02's) before calling a
# dimension important.

# %% [markdown]
# ## Summary

# %%
print(f'Eq. 5 by the chain rule = library second order; DARTS finite difference = library finite_difference '
      f'(its Hessian-vector product off by {hvp_error:.1e} on the linear toy).')
print(f"Trained agents (data/results/meta_modes): first-order cosine with exact {fo['cosine'].min():.2f} to "
      f"{fo['cosine'].max():.2f}; the toy's: {toy_cosine['first_order']:.3f}.")
print(f"Confounder toy, {steps} steps: noise weights {final[d_inf:].min():.2f}-{final[d_inf:].max():.2f} vs informative "
      f"{final[:d_inf].min():.2f}-{final[:d_inf].max():.2f}; without a trial step (joint) the same to within {gap:.2f}.")

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
#
# 1. **How second-order is the second-order step?** On the tiny linear model, compute the relative size of
#    the second-order correction, $\|g_{2nd} - g_{1st}\| / \|g_{2nd}\|$, for trial-step sizes
#    $\ell \in \{10^{-3}, 10^{-2}, 10^{-1}, 1\}$. *Predict first:* how does it scale with $\ell$? DR2's
#    default `meta_lr` is $10^{-3}$: what does that say about the default step (see
#    `data/results/trial_step/` for the same question on the trained agents)?
# 2. **Informative "noise".** Rerun the confounder toy with a target that also depends on the loud
#    dimensions, `y = signal.sum(1) + noise.sum(1) / 3` (each loud dimension then carries as much of `y` as
#    an informative one). *Predict first:* do their weights still fall below the informative ones?
# 3. **Where the mask starts.** `DimensionalMask(D)` starts every weight at 0.5, `DimensionalMask(D, scale=2)`
#    at 1. Show what each does to the output of a network at initialisation, and explain why a DR2 agent
#    with the default mask does not start from the same function as its base (the rescaling that
#    `data/results/mask_design/` measured).
# 4. **Implement the first-order mode.** Compute the trial weights without keeping the graph, then the
#    gradient of $L(\theta', \omega)$ in the logits with $\theta'$ held fixed, and check it against
#    `mode='first_order'`.

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1: the correction is first order in the trial step (theta' - theta = -lr * grad), so it grows
# about linearly with lr while lr is small: at 1e-3 it is about a thousandth of the meta-gradient on this
# linear toy. On the trained agents it is not small at the same lr (data/results/trial_step/ reads
# 112-156 % of the meta-gradient): a toy's curvature is not an agent's, so measure before you assume.
torch.manual_seed(SEED)
tiny = torch.nn.Linear(5, 1)
x_t, y_t = torch.randn(32, 5), torch.randn(32, 1)

def tiny_loss(p, lg):
    return (torch.func.functional_call(tiny, p, (x_t * torch.sigmoid(lg),)) - y_t).pow(2).mean()

correction = {}
for step_size in (1e-3, 1e-2, 1e-1, 1.0):
    g2, g1 = (dr2.mask_meta_grad(tiny_loss, dict(tiny.named_parameters()), torch.zeros(5), step_size, mode=m)
              for m in ('second_order', 'first_order'))
    correction[step_size] = ((g2 - g1).norm() / g2.norm()).item()
print(', '.join(f'lr {k:g}: {v:.4f}' for k, v in correction.items()))
values = list(correction.values())
assert all(a < b for a, b in zip(values, values[1:]))
assert correction[1e-3] < 0.01 < correction[1e-1]

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2: the loud dimensions' weights rise compared with when they were pure noise, but can stay below
# the informative ones: the meta-gradient also sees how well one SGD step fits a dimension, and a dimension
# with 3x the scale is fitted less well by the same step, and W needs only a third of the gain for it (the
# scale symmetry above). The mask weighs usefulness to the trial step, not relevance alone.
pure = trace[-1]
informative = confounder_toy(steps, loud_informative=True)[0][-1]
print(f'loud dims as noise: {pure[d_inf:].round(2)}; loud dims informative: {informative[d_inf:].round(2)}; '
      f'informative dims: {informative[:d_inf].round(2)}')
assert informative[d_inf:].mean() > pure[d_inf:].mean()
below = informative[d_inf:].max() < informative[:d_inf].min()
print('the loud weights still end below the informative ones' if below else
      'the loud weights now reach the informative ones')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3: scale 1 halves every feature, so a masked network computes W (h / 2) + b, not W h + b:
# a different function from the base at step 0. scale 2 starts at exactly the base's function.
torch.manual_seed(SEED)
head, feats = torch.nn.Linear(6, 1), torch.randn(10, 6)
half, whole = dr2.DimensionalMask(6), dr2.DimensionalMask(6, scale=2.0)
torch.testing.assert_close(head(whole(feats)), head(feats))
torch.testing.assert_close(head(half(feats)) - head.bias, 0.5 * (head(feats) - head.bias))
print('scale 2: same output as the unmasked network at init; scale 1: the bias-free part halved')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 4
def first_order_by_hand(loss_fn, params, lg, step_size):
    theta = {k: v.detach().requires_grad_(True) for k, v in params.items()}
    grads = torch.autograd.grad(loss_fn(theta, lg), list(theta.values()))
    fixed = {k: (v - step_size * g).detach() for (k, v), g in zip(theta.items(), grads)}
    w = lg.detach().requires_grad_(True)
    return torch.autograd.grad(loss_fn(fixed, w), w)[0]

mine = first_order_by_hand(tiny_loss, dict(tiny.named_parameters()), torch.zeros(5), 0.1)
torch.testing.assert_close(mine, dr2.mask_meta_grad(tiny_loss, dict(tiny.named_parameters()), torch.zeros(5), 0.1,
                                                    mode='first_order'))
print('first_order_by_hand agrees with mode="first_order"')
