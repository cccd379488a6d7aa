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
# Four informative input dimensions and four loud noise dimensions (the toy of notebook 02). $\theta$
# trains on the loss with $\omega$ frozen (Eq. 4), and $\omega$ only through the meta step (Eq. 5-6).
# The noise dimensions hurt the trial step's loss, so their weights fall.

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
