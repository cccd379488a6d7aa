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
# computed, what each of the loss's two terms does, what $\lambda$ and centring change (and which $C$ the
# agents train: uncentred), how DR2's target branch differs from Barlow Twins' (stop-gradient, EMA), and
# you will watch an encoder's correlation matrix go to the identity.
#
# **How long:** under a minute at every budget (29 s measured at `small` from a fresh clone,
# `data/results/notebooks_small/timing.csv`; no environment involved; `small`/`full` only train the toy encoder longer).
#
# Notation: $z^A, z^B \in \mathbb{R}^{B\times D}$ are the online- and target-projector outputs of two
# augmented views of the same $B$ observations.
#
# ### Notation box: the paper and the code
#
# The paper uses $z$ twice: for the projector outputs of Eq. 1-2 and for the representation the mask
# multiplies in Eq. 3. The code keeps them apart: the representation is `h`, the projector output `z`.
#
# | paper | code (`dr2_lite/plugin.py`, `agents/base.py`) | what it is |
# |---|---|---|
# | $z_t^1$ (Eq. 3) | `h = encoder(aug1(obs))`, `(B, F)`, $F = 50$ | the representation the critic, the actor and the mask read |
# | $\tilde z_t^1 = z_t^1 \otimes \omega$ (Eq. 3) | `dr2.masked(h)` $=$ `h * omega`, omega detached | what the RL head reads (notebook 04) |
# | $z^A$ (Eq. 1-2) | `z_a = projector(h)`, `(B, D)`, $D$ = `proj_dim` 50 | online branch, trained |
# | $z^B$ (Eq. 1-2) | `z_b = target_projector(target_encoder(aug2(obs)))` | target branch: **no gradient**, weights an EMA of the online ones |
# | $C$ (Eq. 2) | `dr2.cross_correlation(z_a, z_b, center=False)` | uncentred in the agents (`DR2Config.center=False`) |
# | $\lambda$, $\beta$ (Eq. 1, 4) | `lambda_offdiag` ($1/D$ when None); $\beta$ set each update so that the RR term's gradient at `h` is `rr_share` (0.03) of the rest's (`beta_mode` relative; `beta_rr` 0.1 is the first update's) | the same share on every base (issue 55) |
# | $\omega$ (Eq. 3, 5) | `DR2.mask`: `omega = mask_scale * sigmoid(logits)` | trained only by the meta step |
# | $\theta = (\theta_E, \theta_P, \theta_\pi)$ (Eq. 4) | `agent.theta_parameters(encoder, critic)`: encoder, critic, projector | the Eq. 4 step; SAC's actor takes its own step on the detached `h * omega` |
# | $\ell_\theta$ (Eq. 6) | `meta_lr` ($10^{-3}$) | the trial step (notebook 04) |
#
# This notebook works with `z_a`, `z_b` only; notebook 05 puts the whole update together.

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
#
# **What the agents use:** `DR2Config.center=False`, the paper's Eq. 2 as written (`docs/implementation-details.md`,
# row "Centering in Eq. 2"). The toy encoder below trains with `center=True`, so that the $C$ it drives to the
# identity is the Pearson correlation; the section after it trains the same toy the agents' way.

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
# Both plots above show the **centred** $C$ (Pearson) of the toy encoder's outputs for two views, the
# loss the toy trained on. The `rr_mean_abs_offdiag` that the agents log (notebook 05) is the mean
# |off-diagonal| of the **uncentred** $C$ of Eq. 2 between the projector outputs $z^A$ and $z^B$, the $C$
# their loss reads.
#
# ## The same toy, trained the agents' way (`center=False`)
#
# **Predict first:** trained on the uncentred loss, will the toy's outputs be as decorrelated in the
# Pearson sense as when it trained on the centred one?

# %%
def toy_offdiag(center, n_steps, seed=SEED):
    """Train the toy encoder on L_RR (centred or not); mean |off-diagonal C| after, both ways."""
    torch.manual_seed(seed)
    mix, enc = torch.randn(3, 12), torch.nn.Linear(12, D)
    optimiser = torch.optim.Adam(enc.parameters(), lr=1e-2)

    def two_views():
        x = torch.randn(512, 3) @ mix + 0.5 * torch.randn(512, 12)
        return x + 0.1 * torch.randn_like(x), x + 0.1 * torch.randn_like(x)

    for _ in range(n_steps):
        loss = dr2.rr_loss(*[enc(v) for v in two_views()], lambda_offdiag=1 / D, center=center)
        optimiser.zero_grad(); loss.backward(); optimiser.step()
    with torch.no_grad():
        outs = [enc(v) for v in two_views()]
        return {f'C {"centred" if c else "uncentred"}': dr2.mean_abs_offdiag(dr2.cross_correlation(*outs, center=c)).item()
                for c in (True, False)}

trained_on = {f'trained center={c}': toy_offdiag(c, steps) for c in (True, False)}
print('mean |off-diagonal C| after training, read both ways:')
for name, row in trained_on.items():
    print(f'  {name:>19}: ' + ', '.join(f'{k} {v:.3f}' for k, v in row.items()))

# %%
unc = trained_on['trained center=False']
cen = trained_on['trained center=True']
print(f"Each loss decorrelates the C it reads: trained uncentred, the uncentred C ends at {unc['C uncentred']:.3f} "
      f"but the Pearson (centred) C at {unc['C centred']:.3f}, {unc['C centred'] / cen['C centred']:.1f}x what the "
      f"centred loss reaches ({cen['C centred']:.3f}). The uncentred C counts each dimension's batch mean as "
      "content, so driving it to the identity is not the same goal as decorrelating the dimensions' variations; "
      "it is the C the agents train (one toy, one seed).")
assert unc['C uncentred'] < unc['C centred'] and cen['C centred'] < cen['C uncentred']

# %% [markdown]
# ## The target branch: stop-gradient and EMA (not Barlow Twins)
#
# Barlow Twins feeds both views through the **same** network and back-propagates through both. DR2, as the
# paper writes it ("online projector" and "target projector"), has two branches: $z^A$ from the online
# encoder and projector, trained; $z^B$ from the *target* encoder and projector, computed without gradient
# (`DR2.rr_loss` runs the target projector under `torch.no_grad()`, and the agent computes the target
# encoder's view in a no-gradient block, `agents/base.py`), and their weights follow the online ones by an
# exponential moving average, $\bar\phi \leftarrow (1 - \tau)\,\bar\phi + \tau\,\phi$ (`DR2Config.target_tau`
# 0.05 for the projector; the SAC agent's `tau_encoder` 0.05 for the encoder). So the RR loss moves only
# the online branch towards a slowly moving target. Checked on the library's plug-in:

# %%
torch.manual_seed(SEED)
plug = dr2.DR2(feature_dim=8, cfg=dr2.DR2Config(proj_hidden=16, proj_dim=D))
h_online, h_target = torch.randn(32, 8, requires_grad=True), torch.randn(32, 8, requires_grad=True)
weighted_rr, _ = plug.rr_loss(h_online, h_target)
weighted_rr.backward()
assert h_online.grad is not None and h_online.grad.abs().sum() > 0   # the online branch gets a gradient
assert h_target.grad is None                                          # the target branch gets none
assert all(p.grad is None for p in plug.target_projector.parameters())
with torch.no_grad():                                                  # what the loss is: beta * Eq. 1, uncentred
    z_a, z_b = plug.projector(h_online), plug.target_projector(h_target)
torch.testing.assert_close(weighted_rr.detach(), plug.beta() * dr2.rr_loss(z_a, z_b, 1 / D, center=False))

with torch.no_grad():                                                  # move the online projector, then one EMA step
    for p in plug.projector.parameters():
        p.add_(torch.randn_like(p))
online_w = plug.projector.net[0].weight.detach().clone()
target_w = plug.target_projector.net[0].weight.detach().clone()
plug.update_target()
tau = plug.cfg.target_tau
torch.testing.assert_close(plug.target_projector.net[0].weight, (1 - tau) * target_w + tau * online_w)
print(f'target branch: no gradient; EMA step with tau = {tau}; the loss is beta ({plug.beta()}) * Eq. 1, uncentred')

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
