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
# **You will learn** what the mask is (Eq. 3), how the trial weights (Eq. 6) and the second-order
# meta-gradient of Eq. 5 are computed, how the three `meta_mode`s differ, and you will see a mask learn to
# suppress planted confounding dimensions.
#
# **How long:** under a minute at `ci`, about a minute at `small`/`full` (a longer toy run).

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
# ## Checked against a finite difference
#
# Nudging one logit by $\pm\varepsilon$, redoing the trial step, and differencing the meta objective
# must give the same gradient: the derivation has no approximation in it.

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
for m, g in modes.items():
    cos = torch.nn.functional.cosine_similarity(g, exact, dim=0).item()
    print(f'{m:>17}: |g| {g.norm():.4f}, cosine to exact {cos:.4f}')
assert torch.nn.functional.cosine_similarity(modes['finite_difference'], exact, dim=0) > 0.99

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
torch.manual_seed(SEED)
d_inf, d_noise = 4, 4
net = torch.nn.Linear(d_inf + d_noise, 1)
mask = dr2.DimensionalMask(d_inf + d_noise)
opt_theta = torch.optim.SGD(net.parameters(), lr=0.01)
opt_mask = torch.optim.Adam(mask.parameters(), lr=0.02)
steps = {'ci': 300, 'small': 1000, 'full': 1000}[BUDGET]
trace = []
for step in range(steps):
    signal, noise = torch.randn(128, d_inf), 3.0 * torch.randn(128, d_noise)
    xb, yb = torch.cat([signal, noise], 1), signal.sum(1, keepdim=True)
    loss = (net(xb * mask.weights().detach()) - yb).pow(2).mean()           # Eq. 4, omega frozen
    opt_theta.zero_grad(); loss.backward(); opt_theta.step()

    def toy_rl(params, lg):
        return (torch.func.functional_call(net, params, (xb * mask.weights(lg),)) - yb).pow(2).mean()
    opt_mask.zero_grad()
    mask.logits.grad = dr2.mask_meta_grad(toy_rl, dict(net.named_parameters()), mask.logits, 0.01)
    opt_mask.step()
    trace.append(mask.weights().detach().numpy().copy())
trace = np.array(trace)

# %%
from dr2_lite.plots import mask_trajectories

fig, ax = mask_trajectories(trace, groups={'informative': range(d_inf), 'noise': range(d_inf, d_inf + d_noise)})

# %% [markdown]
# ## Summary

# %%
final = trace[-1]
print(f'after {steps} meta steps: informative weights {final[:d_inf].round(2)}, noise weights {final[d_inf:].round(2)}')
assert final[d_inf:].max() < final[:d_inf].min()
print('every noise weight ended below every informative weight')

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
# with 3x the scale is fitted less well by the same step. The mask weighs usefulness to the trial step,
# not relevance alone.
def confounder_toy(n_steps, loud_informative):
    torch.manual_seed(SEED)
    model, m = torch.nn.Linear(d_inf + d_noise, 1), dr2.DimensionalMask(d_inf + d_noise)
    o_theta, o_mask = torch.optim.SGD(model.parameters(), lr=0.01), torch.optim.Adam(m.parameters(), lr=0.02)
    for _ in range(n_steps):
        sig, loud = torch.randn(128, d_inf), 3.0 * torch.randn(128, d_noise)
        xs = torch.cat([sig, loud], 1)
        ys = sig.sum(1, keepdim=True) + (loud.sum(1, keepdim=True) / 3 if loud_informative else 0.0)
        fit = (model(xs * m.weights().detach()) - ys).pow(2).mean()
        o_theta.zero_grad(); fit.backward(); o_theta.step()

        def toy_loss(p, lg):
            return (torch.func.functional_call(model, p, (xs * m.weights(lg),)) - ys).pow(2).mean()
        o_mask.zero_grad()
        m.logits.grad = dr2.mask_meta_grad(toy_loss, dict(model.named_parameters()), m.logits, 0.01)
        o_mask.step()
    return m.weights().detach().numpy()

pure, informative = confounder_toy(steps, False), confounder_toy(steps, True)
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
