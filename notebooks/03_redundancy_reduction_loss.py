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
# # 03 · The redundancy-reduction loss (Eq. 1-2), from scratch
#
# **You will learn** how the batch-normalised cross-correlation $C$ of Eq. 2 and the RR loss of Eq. 1 are
# computed, what each of the loss's two terms does, what $\lambda$ and centring change, and you will watch
# an encoder's correlation matrix go to the identity.
#
# **How long:** under a minute at every budget (no environment involved; `small`/`full` only train the toy
# encoder longer).
#
# Notation: $z^A, z^B \in \mathbb{R}^{B\times D}$ are the online- and target-projector outputs of two
# augmented views of the same $B$ observations.

# %% [markdown]
# ## Eq. 2: the cross-correlation
#
# $$C_{ij} = \frac{\sum_b z^A_{b,i}\, z^B_{b,j}}{\sqrt{\sum_b (z^A_{b,i})^2}\,\sqrt{\sum_b (z^B_{b,j})^2}}$$
#
# Each column of $z^A$ and $z^B$ is scaled to unit length over the batch; $C$ is then one matrix product.

# %%
B, D = 256, 6
z_a = torch.randn(B, D)
z_b = z_a + 0.3 * torch.randn(B, D)          # a second 'view': same content, some noise

unit_a = z_a / z_a.pow(2).sum(0).sqrt()      # columns of unit norm
unit_b = z_b / z_b.pow(2).sum(0).sqrt()
C = unit_a.T @ unit_b                        # (D, D)

torch.testing.assert_close(C, dr2.cross_correlation(z_a, z_b))
print(C.diagonal().round(decimals=2))

# %% [markdown]
# ## Eq. 1: invariance and redundancy reduction
#
# $$L_{RR} = \underbrace{\sum_i (1 - C_{ii})^2}_{\text{invariance}} + \lambda \underbrace{\sum_{i\neq j} C_{ij}^2}_{\text{redundancy}}$$
#
# The first term asks each dimension to agree between the two views; the second asks different dimensions
# to be decorrelated, i.e. to carry different information.

# %%
invariance = (1 - C.diagonal()).pow(2).sum()
off_diagonal = C - torch.diag(C.diagonal())
redundancy = off_diagonal.pow(2).sum()
lam = 1 / D
loss = invariance + lam * redundancy

inv_lib, red_lib = dr2.rr_terms(z_a, z_b)
torch.testing.assert_close(invariance, inv_lib)
torch.testing.assert_close(redundancy, red_lib)
torch.testing.assert_close(loss, dr2.rr_loss(z_a, z_b, lambda_offdiag=lam))
print(f'invariance {invariance:.4f}, redundancy {redundancy:.4f}, loss {loss:.4f}')

# %% [markdown]
# ## The two failure modes the terms catch
#
# *Redundant*: every dimension is a copy of one signal, so the views agree perfectly (invariance 0) but the
# off-diagonal sum is maximal, $D(D-1)$. *Unrelated views*: each dimension is decorrelated, but the views
# disagree, so the invariance term is large.
#
# **Predict first:** for each of the three cases below (copies of one signal, unrelated views, the same
# orthonormal matrix as both views), write down roughly what the invariance term (at most $D = 6$) and the
# redundancy term (at most $D(D-1) = 30$) will be, then run the cell.

# %%
# NBVAL_CHECK_OUTPUT
torch.manual_seed(0)
signal = torch.randn(B, 1)
cases = {'redundant copies': (signal.repeat(1, D), signal.repeat(1, D)),
         'unrelated views': (torch.randn(B, D), torch.randn(B, D)),
         'ideal': (torch.linalg.qr(torch.randn(B, D))[0],) * 2}
for name, (a, b) in cases.items():
    inv, red = dr2.rr_terms(a, b)
    print(f'{name:>16}: invariance {inv.item():6.3f}   redundancy {red.item():6.3f}')
assert abs(dr2.rr_terms(*cases['redundant copies'])[1].item() - D * (D - 1)) < 1e-3

# %% [markdown]
# ## $\lambda$ and centring
#
# $\lambda$ trades the two terms. With $D$ dimensions there are $D(D-1)$ off-diagonal entries against $D$
# diagonal ones, so a fixed $\lambda$ means a different balance at every width; dr2_lite uses
# $\lambda = 1/D$ (see `docs/implementation-details.md`).
#
# The paper's Eq. 2 does **not** subtract the batch mean. If every dimension has a large common offset,
# the uncentred $C$ sees the offset, not the content: all entries approach 1. Centring (`center=True`)
# gives the Pearson correlation that Barlow Twins uses.

# %%
offset = z_a + 5.0                            # same content, shifted
uncentred = dr2.cross_correlation(offset, offset)
centred = dr2.cross_correlation(offset, offset, center=True)
print(f'mean |off-diagonal C|  uncentred {dr2.mean_abs_offdiag(uncentred):.3f}   '
      f'centred {dr2.mean_abs_offdiag(centred):.3f}')
pearson = torch.corrcoef(offset.T)
torch.testing.assert_close(centred, pearson, atol=1e-5, rtol=1e-4)
assert dr2.mean_abs_offdiag(uncentred) > 0.9 > dr2.mean_abs_offdiag(centred)

# %% [markdown]
# ## Watching an encoder decorrelate
#
# A linear encoder maps 12-d inputs whose coordinates are strongly correlated (they mix 3 latent factors)
# to $D=6$ dimensions. Two views add independent noise. Minimising $L_{RR}$ alone drives $C$ towards the
# identity: the six output dimensions stop repeating each other.

# %%
torch.manual_seed(SEED)
mixing = torch.randn(3, 12)
encoder = torch.nn.Linear(12, D)
opt = torch.optim.Adam(encoder.parameters(), lr=1e-2)
steps = {'ci': 150, 'small': 600, 'full': 600}[BUDGET]

def views():
    factors = torch.randn(512, 3)
    x = factors @ mixing + 0.5 * torch.randn(512, 12)
    return x + 0.1 * torch.randn_like(x), x + 0.1 * torch.randn_like(x)

with torch.no_grad():
    C_before = dr2.cross_correlation(*[encoder(v) for v in views()], center=True)
history = []
for step in range(steps):
    xa, xb = views()
    loss = dr2.rr_loss(encoder(xa), encoder(xb), lambda_offdiag=1 / D, center=True)
    opt.zero_grad(); loss.backward(); opt.step()
    history.append(loss.item())
with torch.no_grad():
    C_after = dr2.cross_correlation(*[encoder(v) for v in views()], center=True)
print(f'RR loss {history[0]:.3f} -> {history[-1]:.3f}')

# %%
from dr2_lite.plots import correlation_heatmaps

fig, axes = correlation_heatmaps({'before training': C_before.numpy(), 'after training': C_after.numpy()},
                                 label='encoder output dimension')

# %%
import matplotlib.pyplot as plt

fig, ax = plt.subplots(figsize=(5, 3))
ax.plot(history)
ax.set(xlabel='training step', ylabel='$L_{RR}$ (centred, $\\lambda = 1/D$)', yscale='log',
       title='the RR loss of the toy encoder')
fig.tight_layout()

# %% [markdown]
# ## Summary

# %%
before, after = dr2.mean_abs_offdiag(C_before).item(), dr2.mean_abs_offdiag(C_after).item()
print(f'mean |off-diagonal C|: {before:.3f} before, {after:.3f} after {steps} steps of L_RR alone')
print(f'mean diagonal C: {C_before.diagonal().mean():.3f} before, {C_after.diagonal().mean():.3f} after')
assert after < before

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution,
# so they stay correct).
#
# 1. **Drop the redundancy term.** Retrain the toy encoder with $\lambda = 0$ (invariance only), $1/D$ and
#    $1$. *Predict first:* which ends with the largest mean |off-diagonal $C$|, and why would an encoder
#    trained only to agree with itself across views do that?
# 2. **Batch-normalised.** Show that multiplying one dimension of $z^A$ by a positive number leaves $C$
#    unchanged, and that a negative number flips the sign of that row. What does this say about a
#    representation whose dimensions have very different scales?
# 3. **Batch size against width.** With $B$ samples, the centred $C$ of one view with itself has rank at most
#    $B - 1$. Show it for $B = 4, D = 6$, and show that $L_{RR}$ with $\lambda = 1$ (then
#    $\|C - I\|_F^2$) can never go below $D - (B - 1)$. The DMC agents here have $D = 50$; at which of the
#    budgets' batch sizes (`dr2_lite.config.BUDGET_DEFAULTS`; `full` uses the agent's 512) does the limit
#    bite?
# 4. **Implement it.** Write the centred RR loss in a few lines of your own (subtract the batch mean,
#    scale each column to unit norm, one matrix product, the two sums) and check it against
#    `dr2.rr_loss(..., center=True)`.

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1: without the redundancy term nothing stops the six dimensions from copying one view-invariant
# signal (the easiest way to agree across views); any lambda > 0 keeps them apart.
def train_toy(lam, n_steps, seed=SEED):
    torch.manual_seed(seed)
    mix, enc = torch.randn(3, 12), torch.nn.Linear(12, D)
    optimiser = torch.optim.Adam(enc.parameters(), lr=1e-2)

    def two_views():
        x = torch.randn(512, 3) @ mix + 0.5 * torch.randn(512, 12)
        return x + 0.1 * torch.randn_like(x), x + 0.1 * torch.randn_like(x)

    for _ in range(n_steps):
        loss = dr2.rr_loss(*[enc(v) for v in two_views()], lambda_offdiag=lam, center=True)
        optimiser.zero_grad(); loss.backward(); optimiser.step()
    with torch.no_grad():
        return dr2.mean_abs_offdiag(dr2.cross_correlation(*[enc(v) for v in two_views()], center=True)).item()

offdiag = {lam: train_toy(lam, steps) for lam in (0.0, 1 / D, 1.0)}
print(', '.join(f'lambda {lam:.3g}: mean |off-diagonal C| {v:.3f}' for lam, v in offdiag.items()))
assert offdiag[0.0] > 5 * max(offdiag[1 / D], offdiag[1.0])

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2: each column is divided by its own norm, so a column's scale cancels; its sign does not.
# The RR loss is blind to per-dimension scale: a loud dimension and a quiet one count the same.
scale = torch.ones(D)
scale[2] = 7.0
torch.testing.assert_close(dr2.cross_correlation(z_a * scale, z_b), dr2.cross_correlation(z_a, z_b))
scale[2] = -7.0
flipped, original = dr2.cross_correlation(z_a * scale, z_b), dr2.cross_correlation(z_a, z_b)
torch.testing.assert_close(flipped[2], -original[2])
torch.testing.assert_close(flipped[3:], original[3:])
print('positive scale: C unchanged; negative scale: row 2 flips sign')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3: centring removes one direction, so C = U^T U with U of rank <= B - 1; C - I then has at least
# D - (B - 1) eigenvalues equal to -1. At D = 50 the limit bites for batches of 50 or fewer: the ci budget's.
from dr2_lite.config import BUDGET_DEFAULTS

small_b, wide_d = 4, 6
for seed in range(5):
    zs = torch.randn(small_b, wide_d, generator=torch.Generator().manual_seed(seed))
    C_small = dr2.cross_correlation(zs, zs, center=True)
    assert torch.linalg.matrix_rank(C_small) <= small_b - 1
    assert dr2.rr_loss(zs, zs, lambda_offdiag=1.0, center=True) >= wide_d - (small_b - 1) - 1e-4
print(f'B = {small_b}, D = {wide_d}: rank <= {small_b - 1}, L_RR (lambda = 1) >= {wide_d - (small_b - 1)}')
for name, settings in BUDGET_DEFAULTS.items():
    batch = settings['batch_size'] or 512
    floor = max(0, 50 - (batch - 1))
    print(f'budget {name!r}: batch {batch}, D = 50: L_RR (lambda = 1) >= {floor}'
          + (' (the limit bites)' if floor else ''))

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 4
def my_rr_loss(a, b, lam):
    a, b = a - a.mean(0), b - b.mean(0)
    c = (a / a.norm(dim=0)).T @ (b / b.norm(dim=0))
    return (1 - c.diagonal()).pow(2).sum() + lam * (c - torch.diag(c.diagonal())).pow(2).sum()

torch.testing.assert_close(my_rr_loss(z_a, z_b, 1 / D), dr2.rr_loss(z_a, z_b, lambda_offdiag=1 / D, center=True))
print('my_rr_loss agrees with dr2.rr_loss(center=True)')
