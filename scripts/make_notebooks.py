"""Writes the ordered notebooks in notebooks/ from the cell lists below (reviewable as plain Python).

    .venv/bin/python scripts/make_notebooks.py [NAME ...]     # all, or only the named ones

Every notebook opens with the same parameters-tagged cell (imports, seed, budget), then a "you will
learn / how long" note, builds its piece in plain torch/numpy, checks it against the library with an
assertion, and ends with a summary cell that prints what the run showed.
"""
from __future__ import annotations

import sys
from pathlib import Path

import nbformat as nbf

FIRST = ("import numpy as np\nimport torch\n\nimport dr2_lite as dr2\n\n"
         "SEED = 1\nBUDGET = dr2.budget()  # DR2_BUDGET=ci|small|full; default small\n"
         "torch.manual_seed(SEED)\nnp.random.seed(SEED)\nprint(f'dr2_lite {dr2.__version__}, budget {BUDGET!r}')")


def md(text: str):
    return nbf.v4.new_markdown_cell(text.strip("\n"))


def code(src: str, check: bool = False):
    src = src.strip("\n")
    return nbf.v4.new_code_cell(("# NBVAL_CHECK_OUTPUT\n" + src) if check else src)  # compared by nbval
    # only where a notebook carries outputs; committed notebooks are cleared, so the cell's assertions
    # are what tests it


def parameter(src: str):
    """A notebook's own parameter (``TRAIN = False``): :func:`notebook` puts it into the parameters-tagged
    first cell, after ``BUDGET``, so that papermill can override it like the others."""
    return nbf.v4.new_code_cell(src.strip("\n"), metadata={"parameter": True})


def notebook(cells) -> nbf.NotebookNode:
    own = [c.source for c in cells if c.metadata.get("parameter")]
    source = FIRST.replace("\ntorch.manual_seed", "".join(f"\n{line}" for line in own) + "\ntorch.manual_seed", 1)
    first = nbf.v4.new_code_cell(source, metadata={"tags": ["parameters"]})
    cells = [c for c in cells if not c.metadata.get("parameter")]
    return nbf.v4.new_notebook(cells=[first, *cells], metadata={
        "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}})


NOTEBOOKS: dict[str, list] = {}

TRAIN = parameter("TRAIN = False  # small: load the agents shipped in data/agents; True: train them here (1-2 h). "
                  "ci/full always train")

# --------------------------------------------------------------------------------------------- 00
NOTEBOOKS["00_quickstart"] = [
    TRAIN,
    md(r"""
# 00 · Quickstart: DR2 in five minutes

**You will learn** what the two parts of DR2 are and how to train a pixel SAC agent with and without
them from Python.

**How long:** at `small` (the default) seconds: nothing is trained, nothing is evaluated. The two agents,
`sac` and `sac + DR2` on `cartpole_swingup` (seed 1, 40k environment steps each), are shipped in
`data/agents/`, where `data/agents/README.md` gives the command that trained each one; this notebook draws
their committed learning curves. With `TRAIN = True` (first cell) it trains them here instead, roughly 1.5-2 hours on 2
CPU cores, into `runs/trained/small/`, where notebooks 01, 02, 05 and 09 find them when their own `TRAIN`
is True (runs resume, finished runs are skipped). `ci` (what the test suite runs) always trains two tiny
agents of 2000 env steps, about 3 minutes: a pipeline check, not a result; `full` (the paper's 100k) always
trains, for hours.

DR2 adds two things to any pixel agent whose encoder produces a representation $h$:

1. a **redundancy-reduction loss** (Eq. 1): the cross-correlation $C$ (Eq. 2) between the online
   projector's output $z^A$ and the target projector's output $z^B$ of two augmented views is pushed
   to the identity, $\sum_i (1-C_{ii})^2 + \lambda \sum_{i\neq j} C_{ij}^2$;
2. a **dimensional mask** $\omega$, one weight per dimension, $\tilde h = h \odot \omega$ (Eq. 3),
   learned from the RL loss alone through a trial step $\theta' = \theta - \ell\,\nabla_\theta L_{RL}$
   (Eq. 6) and $\omega \leftarrow \arg\min_\omega L_{RL}(\theta', \omega)$ (Eq. 5).
"""),
    md("""
## The RR loss on two toy embeddings

A batch whose 8 dimensions are copies of one signal is maximally redundant; an orthogonal batch is not
redundant at all.
"""),
    code("""
signal = torch.randn(256, 1)
redundant = signal.repeat(1, 8)
decorrelated, _ = torch.linalg.qr(torch.randn(256, 8))
for name, z in [('redundant', redundant), ('decorrelated', decorrelated)]:
    inv, red = dr2.rr_terms(z, z)
    print(f'{name:>12}: invariance {inv.item():.3f}, off-diagonal sum {red.item():.3f}')
inv, red = dr2.rr_terms(redundant, redundant)
assert abs(red.item() - 8 * 7) < 1e-3  # every off-diagonal C_ij is 1
assert dr2.rr_loss(decorrelated, decorrelated, lambda_offdiag=1.0).item() < 1e-6
""", check=True),
    md("""
## `sac` and `sac + DR2`: loaded, or trained here

Both agents were trained by the same training loop as `python -m dr2_lite train`, once without and once
with DR2, on `cartpole_swingup`. Step counts are **environment steps** (agent steps × action repeat 8).
At `small` this cell reads the shipped runs (`data/agents/sac-{base,dr2}/cartpole_swingup/seed1/`: each
run's `eval.csv` and the provenance of its policy); with `TRAIN = True`, or at `ci`/`full`,
`dr2.experiments.demo` trains both here (resumable: rerunning this cell skips finished runs).
"""),
    code("""
from dr2_lite import pretrained
from dr2_lite.experiments import demo, final_scores, use_shipped
from dr2_lite.results import load_results

shipped = use_shipped(BUDGET, TRAIN)
if shipped:  # the committed runs: nothing is trained
    for run in pretrained.shipped_table().itertuples():
        print(f'{run.agent}/{run.variant} ({run.task}, seed {run.seed}): {run.env_steps} env steps at budget '
              f'{run.budget!r}, final evaluation return {run.final_return:.1f}; trained by `{run.command}`')
    evals = load_results(pretrained.AGENTS_DIR)
    evals = evals[(evals['task'] == 'cartpole_swingup') & (evals['seed'] == SEED)]
    table = final_scores(evals)
else:  # trained here, into the folder notebooks 01, 02, 05 and 09 read when they train
    table = demo(budget=BUDGET, seeds=1, out=f'../runs/trained/{BUDGET}', task='cartpole_swingup', progress=False)
    evals = load_results(f'../runs/trained/{BUDGET}')
"""),
    code("""
from dr2_lite.plots import learning_curves

source = 'shipped in data/agents' if shipped else 'trained here'
fig, ax = learning_curves(evals, title=f'cartpole_swingup, budget {BUDGET} ({source})')
"""),
    md("## Summary"),
    code("""
final = table.set_index('variant')['mean']
steps = int(table['env_step'].max())
print(f'After {steps} environment steps (budget {BUDGET!r}, one seed; {source}):')
for variant, value in final.items():
    print(f'  sac/{variant}: final evaluation return {value:.1f}')
if BUDGET == 'ci':
    print('At the ci budget this only shows that the pipeline runs end to end.')
else:
    print('One seed: a difference between the two is not evidence either way; see notebook 06.')
"""),
]

# --------------------------------------------------------------------------------------------- 03
NOTEBOOKS["03_redundancy_reduction_loss"] = [
    md(r"""
# 03 · The redundancy-reduction loss (Eq. 1-2), from scratch

**You will learn** how the batch-normalised cross-correlation $C$ of Eq. 2 and the RR loss of Eq. 1 are
computed, what each of the loss's two terms does, what $\lambda$ and centring change, and you will watch
an encoder's correlation matrix go to the identity.

**How long:** under a minute at every budget (no environment involved; `small`/`full` only train the toy
encoder longer).

Notation: $z^A, z^B \in \mathbb{R}^{B\times D}$ are the online- and target-projector outputs of two
augmented views of the same $B$ observations.
"""),
    md(r"""
## Eq. 2: the cross-correlation

$$C_{ij} = \frac{\sum_b z^A_{b,i}\, z^B_{b,j}}{\sqrt{\sum_b (z^A_{b,i})^2}\,\sqrt{\sum_b (z^B_{b,j})^2}}$$

Each column of $z^A$ and $z^B$ is scaled to unit length over the batch; $C$ is then one matrix product.
"""),
    code("""
B, D = 256, 6
z_a = torch.randn(B, D)
z_b = z_a + 0.3 * torch.randn(B, D)          # a second 'view': same content, some noise

unit_a = z_a / z_a.pow(2).sum(0).sqrt()      # columns of unit norm
unit_b = z_b / z_b.pow(2).sum(0).sqrt()
C = unit_a.T @ unit_b                        # (D, D)

torch.testing.assert_close(C, dr2.cross_correlation(z_a, z_b))
print(C.diagonal().round(decimals=2))
"""),
    md(r"""
## Eq. 1: invariance and redundancy reduction

$$L_{RR} = \underbrace{\sum_i (1 - C_{ii})^2}_{\text{invariance}} + \lambda \underbrace{\sum_{i\neq j} C_{ij}^2}_{\text{redundancy}}$$

The first term asks each dimension to agree between the two views; the second asks different dimensions
to be decorrelated, i.e. to carry different information.
"""),
    code("""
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
"""),
    md("""
## The two failure modes the terms catch

*Redundant*: every dimension is a copy of one signal, so the views agree perfectly (invariance 0) but the
off-diagonal sum is maximal, $D(D-1)$. *Unrelated views*: each dimension is decorrelated, but the views
disagree, so the invariance term is large.
"""),
    code("""
torch.manual_seed(0)
signal = torch.randn(B, 1)
cases = {'redundant copies': (signal.repeat(1, D), signal.repeat(1, D)),
         'unrelated views': (torch.randn(B, D), torch.randn(B, D)),
         'ideal': (torch.linalg.qr(torch.randn(B, D))[0],) * 2}
for name, (a, b) in cases.items():
    inv, red = dr2.rr_terms(a, b)
    print(f'{name:>16}: invariance {inv.item():6.3f}   redundancy {red.item():6.3f}')
assert abs(dr2.rr_terms(*cases['redundant copies'])[1].item() - D * (D - 1)) < 1e-3
""", check=True),
    md(r"""
## $\lambda$ and centring

$\lambda$ trades the two terms. With $D$ dimensions there are $D(D-1)$ off-diagonal entries against $D$
diagonal ones, so a fixed $\lambda$ means a different balance at every width; dr2_lite uses
$\lambda = 1/D$ (see `docs/implementation-details.md`).

The paper's Eq. 2 does **not** subtract the batch mean. If every dimension has a large common offset,
the uncentred $C$ sees the offset, not the content: all entries approach 1. Centring (`center=True`)
gives the Pearson correlation that Barlow Twins uses.
"""),
    code("""
offset = z_a + 5.0                            # same content, shifted
uncentred = dr2.cross_correlation(offset, offset)
centred = dr2.cross_correlation(offset, offset, center=True)
print(f'mean |off-diagonal C|  uncentred {dr2.mean_abs_offdiag(uncentred):.3f}   '
      f'centred {dr2.mean_abs_offdiag(centred):.3f}')
pearson = torch.corrcoef(offset.T)
torch.testing.assert_close(centred, pearson, atol=1e-5, rtol=1e-4)
assert dr2.mean_abs_offdiag(uncentred) > 0.9 > dr2.mean_abs_offdiag(centred)
"""),
    md("""
## Watching an encoder decorrelate

A linear encoder maps 12-d inputs whose coordinates are strongly correlated (they mix 3 latent factors)
to $D=6$ dimensions. Two views add independent noise. Minimising $L_{RR}$ alone drives $C$ towards the
identity: the six output dimensions stop repeating each other.
"""),
    code("""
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
"""),
    code("""
from dr2_lite.plots import correlation_heatmaps

fig, axes = correlation_heatmaps({'before training': C_before.numpy(), 'after training': C_after.numpy()})
"""),
    md("## Summary"),
    code("""
before, after = dr2.mean_abs_offdiag(C_before).item(), dr2.mean_abs_offdiag(C_after).item()
print(f'mean |off-diagonal C|: {before:.3f} before, {after:.3f} after {steps} steps of L_RR alone')
print(f'mean diagonal C: {C_before.diagonal().mean():.3f} before, {C_after.diagonal().mean():.3f} after')
assert after < before
"""),
]

# --------------------------------------------------------------------------------------------- 04
NOTEBOOKS["04_dimensional_mask_and_meta_learning"] = [
    md(r"""
# 04 · The dimensional mask and its meta-learning (Eq. 3-6)

**You will learn** what the mask is (Eq. 3), how the trial weights (Eq. 6) and the second-order
meta-gradient of Eq. 5 are computed, how the three `meta_mode`s differ, and you will see a mask learn to
suppress planted confounding dimensions.

**How long:** under a minute at `ci`, about a minute at `small`/`full` (a longer toy run).
"""),
    md(r"""
## Eq. 3: one weight per dimension

$\tilde z = z \odot \omega$. dr2_lite parameterises $\omega = \sigma(\text{logits})$ with logits at 0, so
every weight starts at 0.5 and stays in $(0, 1)$.
"""),
    code("""
mask = dr2.DimensionalMask(5)
z = torch.arange(10.0).view(2, 5)
print(mask.weights())
torch.testing.assert_close(mask(z), z * 0.5)
""", check=True),
    md(r"""
## Eq. 6 and Eq. 5 on a tiny model, by hand

A linear model $f_\theta(x) = W x + b$ reads masked inputs; $L_{RL}$ is a squared error.

1. trial weights $\theta' = \theta - \ell\,\nabla_\theta L(\theta, \omega)$ (Eq. 6), keeping the graph so
   that $\theta'$ is a function of $\omega$;
2. the meta objective $L(\theta'(\omega), \omega)$ (Eq. 5) and its gradient in the logits. It is
   *second order*: differentiating $\theta'$ in $\omega$ differentiates a gradient.
"""),
    code("""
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
"""),
    md(r"""
## Checked against a finite difference

Nudging one logit by $\pm\varepsilon$, redoing the trial step, and differencing the meta objective
must give the same gradient: the derivation has no approximation in it.
"""),
    code("""
def meta_objective(lg):
    trial = dr2.trial_weights(lambda p: rl_loss(p, lg), dict(net.named_parameters()), lr, create_graph=False)
    return rl_loss(trial, lg).item()

eps = 1e-3
fd = torch.tensor([(meta_objective(torch.zeros(5) + eps * e) - meta_objective(torch.zeros(5) - eps * e)) / (2 * eps)
                   for e in torch.eye(5)])
torch.testing.assert_close(fd, library, atol=2e-4, rtol=2e-3)
print('finite difference agrees to', f'{(fd - library).abs().max():.1e}')
"""),
    md(r"""
## Three modes: exact, first order, finite difference

`second_order` is exact. `first_order` treats $\theta'$ as a constant (one reading of the paper's remark
that back-propagation is excluded while computing the trial weights). `finite_difference` is the DARTS
approximation MetaMask uses: two extra gradient evaluations instead of a Hessian-vector product.
"""),
    code("""
modes = {m: dr2.mask_meta_grad(rl_loss, dict(net.named_parameters()), torch.zeros(5), lr, mode=m)
         for m in ('second_order', 'first_order', 'finite_difference')}
exact = modes['second_order']
for m, g in modes.items():
    cos = torch.nn.functional.cosine_similarity(g, exact, dim=0).item()
    print(f'{m:>17}: |g| {g.norm():.4f}, cosine to exact {cos:.4f}')
assert torch.nn.functional.cosine_similarity(modes['finite_difference'], exact, dim=0) > 0.99
"""),
    md("""
## The mask finds planted confounders

Four informative input dimensions and four loud noise dimensions (the toy of notebook 02). $\\theta$
trains on the loss with $\\omega$ frozen (Eq. 4), and $\\omega$ only through the meta step (Eq. 5-6).
The noise dimensions hurt the trial step's loss, so their weights fall.
"""),
    code("""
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
"""),
    code("""
from dr2_lite.plots import mask_trajectories

fig, ax = mask_trajectories(trace, groups={'informative': range(d_inf), 'noise': range(d_inf, d_inf + d_noise)})
"""),
    md("## Summary"),
    code("""
final = trace[-1]
print(f'after {steps} meta steps: informative weights {final[:d_inf].round(2)}, noise weights {final[d_inf:].round(2)}')
assert final[d_inf:].max() < final[:d_inf].min()
print('every noise weight ended below every informative weight')
"""),
]

# --------------------------------------------------------------------------------------------- 01
NOTEBOOKS["01_dimensional_redundancy"] = [
    TRAIN,
    md(r"""
# 01 · Dimensional redundancy in a trained agent's representation

**You will learn** what redundancy in a representation is and how to see and measure it: the paper's
Fig. 1 picture (samples × dimensions as an RGB image), the correlation matrix, and two statistics
(mean |off-diagonal correlation| and effective rank), for a pixel SAC agent and the same agent with DR2.

**How long:** at `small` (the default) nothing is trained: the two agents shipped in `data/agents/` (`sac`
and `sac + DR2` on `cartpole_swingup`, seed 1, 40k env steps; `data/agents/README.md` gives the command
that trained each) load in seconds, then 1000 observations are collected and encoded: under 2 minutes (102 s
measured from a fresh clone, `data/results/notebooks_small/timing.csv`). `TRAIN = True` trains
them here instead (about 1-2 hours each at `small`; shared with notebooks 00, 02, 05 and 09 through
`runs/trained/<budget>/`: whichever trains first, the others load). `ci` trains both for 2000 env steps
first, about 3 minutes, unless another notebook already did: far too little to show what a trained
representation looks like, enough to run every step. `full` trains at that budget.

A representation $h \in \mathbb{R}^{50}$ is *redundant* when several dimensions carry the same
information: their values move together over observations, so the correlation matrix has large
off-diagonal entries and the variance concentrates in few directions (low effective rank).
"""),
    code("""
from dr2_lite import analysis
from dr2_lite.envs import make_env
from dr2_lite.experiments import trained_agents

agents = trained_agents(BUDGET, runs='../runs/trained', train=TRAIN)  # prints where each agent comes from
env = make_env('cartpole_swingup', seed=SEED)
n_obs = {'ci': 200, 'small': 1000, 'full': 1000}[BUDGET]
frames = analysis.collect_observations(agents['base'], env, n_obs, seed=SEED)
embeddings = {v: analysis.encode(a, frames) for v, a in agents.items()}
print({v: z.shape for v, z in embeddings.items()})
"""),
    md("""
## Fig. 1: embeddings as an image

Rows are observations, and each pixel packs three consecutive dimensions into (R, G, B), each scaled
to [0, 1] over the samples. Columns whose colours change together down the image are dimensions that
repeat each other.
"""),
    code("""
from dr2_lite.plots import embedding_images

fig, axes = embedding_images({f'sac/{v}': analysis.embedding_image(z) for v, z in embeddings.items()})
"""),
    md("""
## Derive the statistics, then check them against the library

The Pearson correlation between dimensions $i, j$ over $N$ samples is the centred cross-correlation
of notebook 03 with $z^A = z^B = z$. The effective rank is $\\exp(H(p))$ with $p$ the normalised
singular values of the centred embeddings.
"""),
    code("""
z = embeddings['base'].astype(np.float64)
centred = z - z.mean(0)
norms = np.sqrt((centred ** 2).sum(0))
corr = (centred / np.where(norms > 0, norms, 1)).T @ (centred / np.where(norms > 0, norms, 1))
np.testing.assert_allclose(corr, analysis.correlation_matrix(z), atol=1e-10)
s = np.linalg.svd(centred, compute_uv=False)
p = s / s.sum()
p = p[p > 0]
np.testing.assert_allclose(np.exp(-(p * np.log(p)).sum()), analysis.effective_rank(z))
torch.testing.assert_close(torch.tensor(corr), dr2.cross_correlation(torch.tensor(z), torch.tensor(z), center=True),
                           atol=1e-6, rtol=1e-6)
"""),
    code("""
from dr2_lite.plots import correlation_heatmaps

fig, axes = correlation_heatmaps({f'sac/{v}': analysis.correlation_matrix(z) for v, z in embeddings.items()})
"""),
    code("""
import pandas as pd

stats = pd.DataFrame({f'sac/{v}': analysis.redundancy_stats(z) for v, z in embeddings.items()}).T
stats
"""),
    md("## Summary"),
    code("""
trained = agents['base'].train_config
source = 'shipped in data/agents' if agents['base'].shipped else 'trained here'
print(f'{n_obs} observations of cartpole_swingup; agents trained at budget {trained.budget!r} '
      f'({trained.env_steps} env steps, seed {trained.seed}; {source})')
for name, row in stats.iterrows():
    print(f"  {name}: mean |off-diagonal corr| {row['mean_abs_offdiag_corr']:.3f}, "
          f"effective rank {row['effective_rank']:.1f} of {int(row['dims'])}, dead dims {int(row['dead_dims'])}")
lower = stats['mean_abs_offdiag_corr'].idxmin()
print(f'Lower redundancy here: {lower}. One seed and one task: a description of these two agents, not a general claim.')
"""),
]

# --------------------------------------------------------------------------------------------- 02
NOTEBOOKS["02_dimensional_confounders"] = [
    TRAIN,
    md(r"""
# 02 · Dimensional confounders: when removing dimensions helps

**You will learn** what a *dimensional confounder* is (a dimension whose presence makes the decision
worse), how to plant one in a toy problem and detect it by zeroing dimensions, and then the paper's
Fig. 2 experiment: a trained agent evaluated with random subsets of its representation zeroed at test
time. Some masked agents beating the unmasked one is the paper's evidence for confounders.

**How long:** at `small` (the default) the agents shipped in `data/agents/` (`sac` and `sac + DR2` on
`cartpole_swingup`, seed 1, 40k env steps; `data/agents/README.md` gives the command that trained each)
load in seconds; what takes time is evaluating each under 10 masks, 2 episodes per mask (a pixel episode
renders 125 frames, about 10 s here): about 7 minutes (403 s measured from a fresh clone,
`data/results/notebooks_small/timing.csv`).
`TRAIN = True` trains the agents here first (1-2 hours each, shared with notebooks 00, 01, 05 and 09).
`ci` about 2 minutes (the agents trained for 2000 env steps, 1 episode per mask); `full` trains and
evaluates more.
"""),
    md("""
## A toy with a planted confounder

A linear model reads 4 informative dimensions and 4 dimensions that are pure noise but, in the small
training set, happen to correlate with the target. Fitted on that set, the model leans on the noise
dimensions; on fresh data they only add error. Zeroing them at test time *lowers* the error.
"""),
    code("""
rng = np.random.default_rng(SEED)
def make(n, spurious):
    signal, noise = rng.normal(size=(n, 4)), rng.normal(size=(n, 4))
    y = signal.sum(1) + rng.normal(scale=0.5, size=n)
    if spurious:  # in the training set the noise dims echo the target
        noise += 0.8 * y[:, None]
    return np.hstack([signal, noise]), y

x_train, y_train = make(40, spurious=True)
x_test, y_test = make(2000, spurious=False)
w, *_ = np.linalg.lstsq(x_train, y_train, rcond=None)

def test_error(keep):
    return float(np.mean((x_test @ (w * keep) - y_test) ** 2))

full = test_error(np.ones(8))
no_noise = test_error(np.r_[np.ones(4), np.zeros(4)])
print(f'test MSE unmasked {full:.2f}; with the 4 confounding dims zeroed {no_noise:.2f}')
assert no_noise < full
"""),
    md("""
Random masks make the same point without knowing which dimensions are bad: zero 25 % of the dimensions
at random, many times, and look at how the error spreads around the unmasked model's.
"""),
    code("""
from dr2_lite import analysis

masks = analysis.random_masks(8, 0.25, 30, seed=SEED)
errors = np.array([test_error(m) for m in masks])
better = masks[errors < full]
print(f'{(errors < full).sum()} of {len(masks)} random masks beat the unmasked model;')
print(f'those masks zeroed noise dims {better[:, 4:].size - better[:, 4:].sum():.0f} times and informative dims '
      f'{better[:, :4].size - better[:, :4].sum():.0f} times')
"""),
    md("""
## Fig. 2 on trained agents

`dr2.analysis.masked_evaluation` evaluates an agent with a fixed random subset of its 50 representation
dimensions zeroed (on top of DR2's own mask), for several mask ratios, on the same seeded episodes.
"""),
    code("""
import pandas as pd

from dr2_lite.envs import make_env
from dr2_lite.experiments import trained_agents

agents = trained_agents(BUDGET, runs='../runs/trained', train=TRAIN)  # prints where each agent comes from
settings = {'ci': dict(ratios=(0.0, 0.1, 0.3), masks_per_ratio=3, episodes=1),
            'small': dict(ratios=(0.0, 0.1, 0.3, 0.5), masks_per_ratio=3, episodes=2),
            'full': dict(ratios=(0.0, 0.1, 0.2, 0.3, 0.4, 0.5), masks_per_ratio=10, episodes=5)}[BUDGET]
results = {}
for variant, agent in agents.items():
    env = make_env('cartpole_swingup', seed=SEED)
    results[variant] = analysis.masked_evaluation(agent, env, seed=SEED, **settings).assign(agent=f'sac/{variant}')
    env.close()
masked = pd.concat(results.values(), ignore_index=True)
masked.groupby(['agent', 'ratio'])['episode_return'].agg(['mean', 'min', 'max', 'count'])
"""),
    code("""
from dr2_lite.plots import masked_evaluation_scatter

fig, ax = masked_evaluation_scatter(masked)
"""),
    md("## Summary"),
    code("""
trained = agents['base'].train_config
source = 'shipped in data/agents' if agents['base'].shipped else 'trained here'
print(f"agents trained at budget {trained.budget!r} ({trained.env_steps} env steps; {source}); masks evaluated "
      f"over {settings['episodes']} episode(s) each")
for name, group in masked.groupby('agent'):
    unmasked = group.loc[group['ratio'] == 0, 'episode_return'].iloc[0]
    masked_rows = group[group['ratio'] > 0]
    print(f"  {name}: unmasked return {unmasked:.1f}; {int(masked_rows['beats_unmasked'].sum())} of "
          f"{len(masked_rows)} random masks beat it")
print('With 1-2 episodes per mask, a mask that beats the unmasked agent by a little may be episode noise;'
      ' the full budget evaluates more episodes.')
"""),
]

# --------------------------------------------------------------------------------------------- 05
NOTEBOOKS["05_dr2_on_dmc"] = [
    TRAIN,
    md(r"""
# 05 · The full agent: SAC + DR2 on DeepMind Control

**You will learn** how the pieces of notebooks 03 and 04 assemble into one update (Eq. 4 on $\theta$, then
Eq. 5-6 on $\omega$), and how to read what DR2 does during training: the two RR terms, the mean
|off-diagonal C|, and the mask weights, all logged per episode in `train.csv`.

**How long:** at `small` (the default) seconds: it reads the `sac + DR2` run shipped in
`data/agents/sac-dr2/cartpole_swingup/seed1/` (its `train.csv`, `eval.csv` and fp16 policy; 40k env
steps, trained by the command in `data/agents/README.md`) and trains nothing (29 s measured from a fresh
clone, `data/results/notebooks_small/timing.csv`). `TRAIN = True` trains it here instead:
about 2 hours (one 40k-env-step run), or seconds if notebook 00 or 01 already trained it with `TRAIN`
(the run is shared: `runs/trained/<budget>/`). `ci` about 1 minute (a pipeline check); `full` several hours.
"""),
    md("""
## One update, in order (`dr2_lite/agents/sac.py`)

1. sample a batch; augment `obs` and `next_obs` (random shift);
2. TD target from the target encoder and target critic (the masked target features);
3. **Eq. 4**: the critic/encoder step on `L_TD + beta * L_RR`, with `z^A = projector(encoder(aug1(obs)))`,
   `z^B = target_projector(target_encoder(aug2(obs)))`, and the mask frozen;
4. **Eq. 5-6**: the meta step: trial weights from the TD loss, and the mask from the TD loss at them;
5. actor and temperature every 2 updates on the (detached) masked features; soft target updates.

The same code runs from the command line: `python -m dr2_lite train --agent sac --dr2 --task cartpole_swingup`.
"""),
    md("""
`trained_agents` loads the shipped run at `small` (unless `TRAIN`) and otherwise trains it here with
`dr2_lite.train.train`, into the folder notebooks 00, 01, 02 and 09 share. Either way `agent.run_dir` is the
run folder whose logs we read, and `agent.provenance['command']` the command that trained it.
"""),
    code("""
from dr2_lite.experiments import trained_agents

agent = trained_agents(BUDGET, variants=('dr2',), runs='../runs/trained', train=TRAIN)['dr2']
run = agent.run_dir
print(f'run folder: {run}')
print(agent.train_config)
"""),
    code("""
from dr2_lite.results import load_run

logs = load_run(run, 'train')
evals = load_run(run, 'eval')
logs[['env_step', 'episode_return', 'critic_loss', 'rr_invariance', 'rr_redundancy', 'rr_mean_abs_offdiag',
      'mask_min', 'mask_mean', 'mask_max', 'mask_below_half_max']].tail()
"""),
    code("""
from dr2_lite.plots import training_logs

fig, axes = training_logs(logs, ['episode_return', 'critic_loss', 'rr_invariance', 'rr_mean_abs_offdiag',
                                 'mask_mean', 'meta_grad_norm'])
"""),
    md("""
The mask itself after training: one weight per representation dimension, read from the exported policy
(its logits are stored in fp16, about 3 significant digits). `mask_below_half_max` counts dimensions the
mask has pushed below half of its largest weight.
"""),
    code("""
from dr2_lite.plots import mask_weights_bar

omega = agent.dr2.mask.weights().detach()
fig, ax = mask_weights_bar(omega.numpy(), title=f'DR2 mask after {int(logs.env_step.max())} env steps')
"""),
    md("## Summary"),
    code("""
updating = logs.dropna(subset=['rr_invariance'])  # episodes before the first update log no losses
first, last = updating.iloc[0], logs.iloc[-1]
source = 'shipped in data/agents' if agent.shipped else 'trained here'
print(f"budget {BUDGET!r} ({source}): {int(last['env_step'])} env steps, {int(evals['env_step'].max())} at the last "
      "evaluation")
print(f"from the first episode with updates (env step {int(first['env_step'])}) to the last: "
      f"RR invariance {first['rr_invariance']:.2f} -> {last['rr_invariance']:.2f}; "
      f"mean |off-diag C| {first['rr_mean_abs_offdiag']:.3f} -> {last['rr_mean_abs_offdiag']:.3f}")
print(f"mask weights now in [{omega.min():.3f}, {omega.max():.3f}], mean {omega.mean():.3f}")
print(f"final evaluation return {evals['episode_return'].iloc[-1]:.1f} (random policy: see notebook 00's floor)")
if BUDGET == 'ci':
    print('ci budget: the numbers only show the logging works.')
"""),
]

# --------------------------------------------------------------------------------------------- 04b
NOTEBOOKS["04b_confounder_lab"] = [
    md(r"""
# 04b · The confounder lab: DR2 where we know which dimensions are confounders

**You will learn** what DR2's mask and RR loss do when the confounders are known: the same `sac`, the
same DR2 plug-in and the same training loop as on pixels, on `cartpole_swingup` observed through its
5-d state vector plus dimensions we plant ourselves: 8 of loud noise, and 5 *spurious* ones that copy a
state dimension during training and flip sign at evaluation time. You will train a base, a DR2 agent
and the *oracle* (the same agent on the true state alone), watch the gap between the training and the
shifted evaluation distribution open, and read the mask's weight and a linear probe per kind of dimension.

**How long:** `ci` 34 s under nbval here (three tiny runs); `small` trains three runs of 24k env steps
one after another (base about 1.5 minutes, DR2 3, the oracle 2 on one core of this 2-core Xeon,
`data/results/lab_small/rerun_eval8000/wall_time.csv`): about 7 minutes for the whole notebook (432 s
measured from a fresh clone, `data/results/notebooks_small/timing.csv`). `full` (100k env steps) about four
times the training. The 5-seed comparison at
the end is loaded from `data/results/lab_small/` (its README has the commands).
"""),
    md("""
## The observation, dimension by dimension

`make_env` builds a lab task from its name. `env.layout` names every dimension; in training mode a
spurious dimension follows its state dimension (plus a little noise), in evaluation mode it is the same
signal inverted. The physics is the same in both: only the planted dimensions differ.
"""),
    code("""
import matplotlib.pyplot as plt
import pandas as pd

from dr2_lite.envs import make_env

TASK = 'cartpole_swingup-states+noise8+spurious5'
ORACLE = 'cartpole_swingup-states'
episodes = {}
for mode in ('train', 'eval'):
    env = make_env(TASK, seed=SEED, mode=mode)
    rng = np.random.default_rng(SEED)
    obs = [env.reset()]
    for _ in range(125):  # one episode: 1000 env steps at action repeat 8
        obs.append(env.step(env.random_action(rng)).frame)
    episodes[mode] = np.array(obs)
print(f'{TASK}: {env.frame_shape[0]} dims = ' + ', '.join(f'{k} x{n}' for k, n in
      zip(*np.unique(env.kinds(), return_counts=True))))
pole, spurious = env.layout.index('state:velocity1'), env.layout.index('spurious:velocity1')
fig, axes = plt.subplots(1, 2, figsize=(10, 3), sharey=True)
for ax, (mode, o) in zip(axes, episodes.items()):
    ax.plot(o[:, pole], label="state: the pole's angular velocity")
    ax.plot(o[:, spurious], '--', label='spurious copy')
    ax.plot(o[:, env.layout.index('noise')], lw=0.6, alpha=0.6, label='a noise dim')
    ax.set_title(f'{mode} mode'); ax.set_xlabel('agent step')
axes[0].legend(fontsize=8)
assert np.corrcoef(episodes['train'][:, pole], episodes['train'][:, spurious])[0, 1] > 0.9
assert np.corrcoef(episodes['eval'][:, pole], episodes['eval'][:, spurious])[0, 1] < -0.9
"""),
    md("""
## Train base, DR2 and the oracle

`run_grid` calls the same `train` as `python -m dr2_lite train`; each run folder also holds `mask.csv`
(DR2's mask weights at every evaluation), and `eval.csv` scores both distributions: `episode_return` on
the shifted one, `train_dist_return` on the training one. Rerunning the cell skips finished runs.
"""),
    code("""
from dr2_lite.experiments import run_grid
from dr2_lite.lab_analysis import method_name
from dr2_lite.results import load_results

LAB = f'../runs/lab/{BUDGET}'
run_grid(['sac'], ['base', 'dr2'], [TASK], [SEED], BUDGET, LAB, progress=True)
run_grid(['sac'], ['base'], [ORACLE], [SEED], BUDGET, LAB, progress=True)
evals = load_results(LAB)
evals['method'] = [method_name(v, t) for v, t in zip(evals['variant'], evals['task'])]
evals.groupby('method').tail(1)[['method', 'env_step', 'train_dist_return', 'episode_return']]
"""),
    code("""
from dr2_lite.plots import lab_returns

fig, axes = lab_returns(evals)
"""),
    md("""
## Did the mask turn the confounders down?

The mask weighs the 50 latent dimensions of `h`, which mix all 18 observation dimensions. Its
*effective weight on an observation dimension* is how much less that dimension moves the masked
representation than the unmasked one (`lab_analysis.input_gain`); with no preference the three kinds
sit at the same value. A linear probe (`confounder_probe`) tells how much of each dimension `h` still
carries, after shuffling the planted dimensions so that they are independent of the state.
"""),
    code("""
from dr2_lite import lab_analysis

readings = {m: lab_analysis.run_readings(f'{LAB}/sac-{v}/{t}/seed{SEED}') for m, v, t in
            [('base', 'base', TASK), ('dr2', 'dr2', TASK)]}
gain = pd.concat([r['gain'] for r in readings.values()])
probe = pd.concat([r['probe'] for r in readings.values()])
summary = pd.concat({'mask effective weight': gain.groupby(['method', 'kind'])['effective_weight'].mean(),
                     'probe R^2 from h': probe.groupby(['method', 'kind'])['r2_h'].mean()}, axis=1)
summary
"""),
    code("""
from dr2_lite.plots import correlation_heatmaps

agent = lab_analysis.load_run_agent(f'{LAB}/sac-dr2/{TASK}/seed{SEED}')
obs = lab_analysis.replay_observations(f'{LAB}/sac-dr2/{TASK}/seed{SEED}', 1000)
mats = lab_analysis.correlations(agent, obs)
base_agent = lab_analysis.load_run_agent(f'{LAB}/sac-base/{TASK}/seed{SEED}')
mats = {'base: h': lab_analysis.correlations(base_agent, obs)['h'], 'DR2: h': mats['h'], 'DR2: z': mats['z']}
fig, axes = correlation_heatmaps(mats)
print('mean |off-diagonal correlation|: ' + ', '.join(
    f'{k} {lab_analysis.mean_abs_offdiagonal(c):.3f}' for k, c in mats.items()))
"""),
    md("""
### RR decorrelates `z`; the mask weighs `h`

Two different 50-d spaces. The RR loss (Eq. 1) acts on the projector's output `z` (online and target
projectors, two views); the mask (Eq. 3) multiplies the encoder's output `h`, which is what the actor and
critic read. The paper's picture of "masking the decorrelated dimensions" would need `h` itself to be
decorrelated. The heatmaps above say whether it is: a projector can absorb the decorrelation and leave `h`
as correlated as the base's. The next cell reads that from the numbers.
"""),
    code("""
off = {k: lab_analysis.mean_abs_offdiagonal(c) for k, c in mats.items()}
print(f"DR2's z is {off['DR2: h'] / off['DR2: z']:.1f}x less correlated than its own h "
      f"({off['DR2: z']:.3f} vs {off['DR2: h']:.3f}).")
same = abs(off['DR2: h'] - off['base: h']) < 0.5 * off['base: h']
print(f"DR2's h ({off['DR2: h']:.3f}) is " + ("about as correlated as the base's" if same else
      ("less correlated than the base's" if off['DR2: h'] < off['base: h'] else "more correlated than the base's"))
      + f" ({off['base: h']:.3f}): " + ("the decorrelation stays in the projector, and the mask weighs dimensions "
      "that still move together." if same else "some of the decorrelation reaches what the mask weighs."))
print(f'One seed at budget {BUDGET!r}; data/results/lab_small/correlation.csv has five.')
"""),
    md("""
## Five seeds, all five methods (committed)

One seed per method cannot separate them. `data/results/lab_small/` holds the comparison the issue asks
for: base, DR2, DR2 w/o RR, DR2 w/o mask and the oracle, 5 seeds each at `small`, with rliable IQM and
95% stratified-bootstrap intervals, written by `python -m dr2_lite lab-report` (its README has the
commands).
"""),
    code("""
from pathlib import Path

COMMITTED = Path('../data/results/lab_small')
iqm = pd.read_csv(COMMITTED / 'iqm.csv')
iqm.pivot(index='method', columns='distribution', values='iqm').round(0)
"""),
    code("""
from IPython.display import Image

Image(filename=str(COMMITTED / 'lab_returns.png'))
"""),
    md("## Summary"),
    code("""
last = evals.sort_values('env_step').groupby('method').tail(1).set_index('method')
steps = int(last['env_step'].max())
print(f'This notebook, budget {BUDGET!r}, seed {SEED}, {steps} env steps:')
for m, row in last.iterrows():
    print(f'  {m}: training distribution {row.train_dist_return:.0f}, shifted evaluation {row.episode_return:.0f}')
kinds = summary['mask effective weight'].loc['dr2']
print(f"  DR2's mask, effective weight: " + ', '.join(f'{k} {v:.2f}' for k, v in kinds.items()))
if BUDGET == 'ci':
    print('At ci the agents have seen 2000 env steps: this checks the pipeline, not what DR2 does.')
print('Committed 5-seed comparison (small budget):')
print(lab_analysis.reading({'iqm': iqm, 'final': pd.read_csv(COMMITTED / 'final_returns.csv')}))
"""),
]

# --------------------------------------------------------------------------------------------- 06
NOTEBOOKS["06_ablations"] = [
    md(r"""
# 06 · Ablations (Fig. 4 in small): base, DR2, DR2 w/o RR, DR2 w/o mask

**You will learn** how to run the paper's ablation on a DMC task and how much a small budget can say.
The paper ablates on PlayVirtual (finger_spin, reacher_easy, ball_in_cup_catch, 5 seeds, 100k steps);
the same grid runs here on any agent through `dr2.experiments.run_grid`.

**How long:** `ci` about 3 minutes (4 sac runs of 1000 env steps: a pipeline check); `small`
playvirtual on cartpole_swingup, 4 variants x 2 seeds at 40k env steps: about 11 CPU-hours (73-91 min
per run on one core of an Intel Xeon, `data/results/ablations_small/wall_time.csv`; 5-6 hours with two
runs at a time on 2 cores), so train it in the background first with the sweep below (same folder; this
notebook then only reads the finished runs); `full` the paper's grid, a cluster job.

```
python -m dr2_lite sweep --out runs/ablations-small --agents playvirtual \
    --variants base,dr2,dr2_no_rr,dr2_no_mask --tasks cartpole_swingup --seeds 1-2 --budget small
```
"""),
    code("""
from dr2_lite.experiments import final_scores, run_grid

grid = {'ci': dict(agents=['sac'], tasks=['cartpole_swingup'], seeds=[1], env_steps=1000),
        'small': dict(agents=['playvirtual'], tasks=['cartpole_swingup'], seeds=[1, 2], env_steps=None),
        'full': dict(agents=['playvirtual'], tasks=['finger_spin', 'reacher_easy', 'ball_in_cup_catch'],
                     seeds=[1, 2, 3, 4, 5], env_steps=None)}[BUDGET]
variants = ['base', 'dr2', 'dr2_no_rr', 'dr2_no_mask']
out = '../runs/nb06-ci' if BUDGET == 'ci' else f'../runs/ablations-{BUDGET}'  # small/full: the sweep's folder
evals = run_grid(grid['agents'], variants, grid['tasks'], grid['seeds'], BUDGET, out, env_steps=grid['env_steps'])
table = final_scores(evals)
table
"""),
    code("""
from dr2_lite.plots import learning_curves_by_task

fig, axes = learning_curves_by_task(evals, title=f"ablations, budget {BUDGET}")
"""),
    md("""
## What the DR2 terms did to the representation

Each update logs the RR loss's mean |off-diagonal C| (0 is a fully decorrelated projector output) and the
mask's min/mean/max (`train.csv`). Their last logged values per run show how far each variant moved: the
variant without RR logs no C, the one without the mask no mask weights, the base neither.
"""),
    code("""
from dr2_lite.results import load_results

logs = load_results(out, kind='train')
dr2_cols = [c for c in ('rr_mean_abs_offdiag', 'mask_min', 'mask_mean', 'mask_max') if c in logs]
at_end = logs.groupby(['agent', 'variant', 'task', 'seed'])[dr2_cols].last().dropna(how='all')  # last logged
at_end
"""),
    md("## Summary"),
    code("""
print(f"budget {BUDGET!r}, {len(grid['seeds'])} seed(s), final env step {int(table['env_step'].max())}:")
for row in table.itertuples():
    std = '' if np.isnan(row.std) else f' ± {row.std:.1f}'
    print(f'  {row.agent}/{row.variant} on {row.task}: {row.mean:.1f}{std}')
if len(grid['seeds']) < 5:
    print('Fewer than 5 seeds: differences between variants here are not evidence of an effect.')
for (agent, variant), runs in at_end.groupby(level=['agent', 'variant']):
    parts = []
    logged = [c for c in dr2_cols if runs[c].notna().any()]
    if 'rr_mean_abs_offdiag' in logged:
        parts.append(f"mean |off-diagonal C| {runs['rr_mean_abs_offdiag'].mean():.2f}")
    if 'mask_mean' in logged:
        parts.append(f"mask weights in [{runs['mask_min'].min():.2f}, {runs['mask_max'].max():.2f}], "
                     f"mean {runs['mask_mean'].mean():.2f}")
    print(f'  {agent}/{variant} at the end ({len(runs)} run(s)): ' + '; '.join(parts))
"""),
]

# --------------------------------------------------------------------------------------------- 07
NOTEBOOKS["07_plug_and_play"] = [
    md(r"""
# 07 · Plug and play (Fig. 5 in small): CURL vs CURL+DR2, PlayVirtual vs PlayVirtual+DR2

**You will learn** that DR2 is one plug-in (`dr2_lite/plugin.py`) that any agent hands its
representation to, and how to compare each base with and without it.

**How long:** `ci` about 3 minutes (4 runs of 1000 env steps); `small` 2 bases × 2 variants × 1 seed on
cartpole_swingup at 40k env steps, about 8 CPU-hours; the playvirtual runs are those of notebook 06's
sweep (`runs/ablations-small`), so only CURL's two are trained here; `full` a cluster job.
"""),
    md("""
What each base hands to DR2 (see `docs/implementation-details.md`): the 50-d encoder output `h` that
its actor and critic read. `z^A` is the online projector of `h`, `z^B` the target projector of the
target encoder's second view; CURL's positive key and PlayVirtual's prediction targets keep reading
the unmasked features.
"""),
    code("""
from dr2_lite.agents import AGENTS

for name in ('curl', 'playvirtual'):
    print(f'{name:>12}: {AGENTS[name].description}')
"""),
    code("""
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
"""),
    code("""
from dr2_lite.plots import learning_curves

evals['method'] = evals['agent'] + '/' + evals['variant']
fig, ax = learning_curves(evals, hue='method', title=f'plug and play, cartpole_swingup, budget {BUDGET}')
"""),
    md("## Summary"),
    code("""
for agent, group in table.groupby('agent'):
    scores = group.set_index('variant')['mean']
    print(f"{agent}: base {scores['base']:.1f}, +DR2 {scores['dr2']:.1f} "
          f"(budget {BUDGET!r}, {len(seeds)} seed(s), {int(group['env_step'].max())} env steps)")
print('A single seed at a small budget shows the plug-in runs on every base; it cannot show an improvement.')
"""),
]

# --------------------------------------------------------------------------------------------- 09
NOTEBOOKS["09_what_the_mask_sees"] = [
    TRAIN,
    md(r"""
# 09 · What the mask sees: Grad-CAM (Fig. 6) and the dimensions DR2 keeps

**You will learn** how Grad-CAM turns gradients into a heat map over the input, how the baseline's and
DR2's attention over the same frames compare, and which representation dimensions DR2's mask keeps.

**How long:** at `small` (the default) the agents shipped in `data/agents/` (`sac` and `sac + DR2` on
`cartpole_swingup`, seed 1, 40k env steps; `data/agents/README.md` gives the command that trained each)
load in seconds, and the Grad-CAM maps and 9 evaluation episodes take under 2 minutes (95 s measured from a
fresh clone, `data/results/notebooks_small/timing.csv`). `TRAIN = True` trains them here
first (1-2 hours each, shared with notebooks 00, 01, 02 and 05). `ci` about a minute with the agents of
notebook 01 (trained for 2000 env steps, so the mask has barely moved); `full` trains at that budget first.
"""),
    md(r"""
## Grad-CAM, derived

For the last conv layer's activations $A \in \mathbb{R}^{C\times H\times W}$ and a scalar output $y$ (here
the size of the policy's mean action, $\lVert \mu(o) \rVert$: what drives the decision), channel $c$ gets weight $\alpha_c = \frac{1}{HW}\sum_{u,v}
\partial y / \partial A_{c,u,v}$, and the map is $\mathrm{ReLU}(\sum_c \alpha_c A_c)$, upsampled to 84×84.
"""),
    code("""
from dr2_lite import analysis
from dr2_lite.envs import make_env
from dr2_lite.experiments import trained_agents

agents = trained_agents(BUDGET, runs='../runs/trained', train=TRAIN)  # prints where each agent comes from
env = make_env('cartpole_swingup', seed=SEED)
frames = analysis.collect_observations(agents['dr2'], env, 60, seed=SEED)[[10, 30, 50]]

agent = agents['base']
x = torch.from_numpy(frames[:1])
A = agent.encoder.conv_maps(x).detach().requires_grad_(True)
h = agent.masked(agent.encoder.forward_head(A.flatten(1)))
a, _ = agent.actor(h, deterministic=True)
y = a.norm()
alpha = torch.autograd.grad(y, A)[0].mean(dim=(2, 3), keepdim=True)
cam = torch.relu((alpha * A).sum(1, keepdim=True))
cam = torch.nn.functional.interpolate(cam, size=(84, 84), mode='bilinear', align_corners=False)[0, 0]
cam = (cam / cam.max() if cam.max() > 0 else cam).detach().numpy()  # an all-zero map stays zero
np.testing.assert_allclose(cam, analysis.grad_cam(agent, frames[0]), atol=1e-5)
"""),
    code("""
from dr2_lite.plots import grad_cam_grid

maps = {f'sac/{v}': [analysis.grad_cam(a, f) for f in frames] for v, a in agents.items()}
fig, axes = grad_cam_grid(frames, maps)
"""),
    md("""
## Which dimensions the mask keeps

DR2's mask weights, sorted. Zeroing the dimensions it weights lowest should hurt the policy less than
zeroing those it weights highest, if the mask has learned which dimensions matter.
"""),
    code("""
from dr2_lite.evaluate import evaluate
from dr2_lite.plots import mask_weights_bar

omega = agents['dr2'].dr2.mask.weights().detach().numpy()
fig, ax = mask_weights_bar(omega, title='DR2 mask weights (sorted)')
order = np.argsort(omega)
k = {'ci': 10, 'small': 10, 'full': 10}[BUDGET]
episodes = {'ci': 1, 'small': 3, 'full': 5}[BUDGET]
returns = {}
for name, dims in {'none': [], f'lowest {k}': order[:k], f'highest {k}': order[-k:]}.items():
    keep = torch.ones(len(omega)); keep[list(dims)] = 0
    agents['dr2'].test_mask = keep
    returns[name] = float(evaluate(agents['dr2'], env, episodes, seed=SEED).mean())
agents['dr2'].test_mask = None
returns
"""),
    md("## Summary"),
    code("""
trained = agents['dr2'].train_config
source = 'shipped in data/agents' if agents['dr2'].shipped else 'trained here'
print(f"agents trained at budget {trained.budget!r} ({trained.env_steps} env steps; {source}); {episodes} episode(s) "
      "per setting")
print(f"mask weights span [{omega.min():.3f}, {omega.max():.3f}]")
for name, value in returns.items():
    print(f'  dims zeroed: {name:<12} return {value:.1f}')
spread = omega.max() - omega.min()
if spread < 0.05:
    print('The mask barely moved from 0.5 in this run: it cannot have selected dimensions yet.')
"""),
]

# --------------------------------------------------------------------------------------------- 08
NOTEBOOKS["08_atari_100k"] = [
    md(r"""
# 08 · Atari-100k in small: a data-efficient base vs base + DR2, human-normalised

**You will learn** the Atari-100k protocol (frame skip 4 with max-pooling, 84×84 grayscale, a 4-frame
stack, no sticky actions, up to 30 no-ops, life loss ends an episode and rewards are clipped *in
training only*), that "100k" means 100k **agent** steps = 400k frames, and how the human-normalised
score (HNS) of Table 1 is computed from the paper's own Human and Random rows.

**How long:** `ci` about 3 minutes (two runs of 1000 frames on Breakout: a pipeline check); `small`
100k frames (25k agent steps) per run, `der` and `der --dr2` on three of the paper's ablation games,
about 2.5 hours on 2 cores (measured: `data/results/atari_small/wall_time.csv`): train them in the
background first with the sweep below (same folder; this notebook then only reads them); `full` the
protocol (400k frames, 26 games): a cluster job.

```
python -m dr2_lite sweep --out runs/atari-small --agents der --variants base,dr2 \
    --tasks KungFuMaster,Frostbite,RoadRunner --seeds 1 --budget small
```
"""),
    md(r"""
## The human-normalised score, derived

$\mathrm{HNS} = (\text{score} - \text{Random}) / (\text{Human} - \text{Random})$ with Human and Random
from Table 1 (`data/paper/atari100k.csv`). 0 is a random policy, 1 a human tester.
"""),
    code("""
table1 = dr2.paper_table('atari100k')
ref = table1.pivot(index='game', columns='method', values='score')
alien = ref.loc['Alien']
by_hand = (alien['DR2'] - alien['Random']) / (alien['Human'] - alien['Random'])
assert abs(by_hand - dr2.human_normalized_score(alien['DR2'], 'Alien')) < 1e-12
print(f"Alien: DR2 {alien['DR2']}, Human {alien['Human']}, Random {alien['Random']} -> HNS {by_hand:.3f}")
""", check=True),
    code("""
from dr2_lite.experiments import run_grid

games = {'ci': ['Breakout'], 'small': ['KungFuMaster', 'Frostbite', 'RoadRunner'], 'full': list(ref.index)}[BUDGET]
seeds = {'ci': [1], 'small': [1], 'full': [1, 2, 3, 4, 5]}[BUDGET]
steps = {'ci': 1000, 'small': None, 'full': None}[BUDGET]
out = '../runs/nb08-ci' if BUDGET == 'ci' else f'../runs/atari-{BUDGET}'  # small/full: the sweep's folder
evals = run_grid(['der'], ['base', 'dr2'], games, seeds, BUDGET, out, env_steps=steps)
evals['hns'] = [dr2.human_normalized_score(r, g) for r, g in zip(evals['episode_return'], evals['task'])]
evals.groupby(['task', 'variant', 'env_step'])[['episode_return', 'hns']].mean()
"""),
    code("""
from dr2_lite.plots import learning_curves_by_task

fig, axes = learning_curves_by_task(evals, title=f"der vs der+DR2, budget {BUDGET} (env steps = frames)")
"""),
    md(r"""
## What the greedy policy did

A return says how well a policy scored, not what it did. `eval.csv` also logs, per evaluation, the mean
episode length in agent steps and how the greedy actions were spread: `top_action` (the most frequent
one), `top_action_share` (its share of all evaluation steps; 1.0 is one action held for the whole game)
and `action_entropy` (in nats; the log of the number of actions is a uniform spread). **Predict first:**
an agent whose Q-values do not depend on the state picks the same action everywhere. What would its
`top_action_share` be, and in a game such as RoadRunner where standing still scores nothing, its score?
"""),
    code("""
from dr2_lite.envs import make_env


def uniform_entropy(game):
    env = make_env(game, mode='eval')
    try:
        return np.log(env.num_actions)
    finally:
        env.close()


policy_cols = ['episode_length', 'top_action', 'top_action_share', 'action_entropy']
if not set(policy_cols) <= set(evals):
    raise RuntimeError(f'{out} holds runs from before eval.csv logged what the policy did: train them again')
policy = evals.groupby(['task', 'variant', 'env_step'])[policy_cols].mean()
policy['uniform_entropy'] = [uniform_entropy(t) for t in policy.index.get_level_values('task')]
policy
"""),
    md(r"""
## What training saw

Evaluation is the greedy policy; training acts with noisy nets and counts clipped rewards per life.
The training logs (`train.csv`) show whether an agent met rewards at all, and where DR2's mask ended.
"""),
    code("""
from dr2_lite import results

logs = results.load_results(out, kind='train')
late = logs[logs['agent_step'] >= 0.9 * logs.groupby(['task', 'variant'])['agent_step'].transform('max')]
training = late.groupby(['task', 'variant'])['episode_return'].mean()  # clipped reward per life
mask_cols = [c for c in ('mask_min', 'mask_mean', 'mask_max') if c in logs]
final_mask = logs[logs['variant'] == 'dr2'].groupby('task')[mask_cols].last()
display(training.to_frame('late training return'), final_mask)
"""),
    md("## Summary"),
    code("""
last = evals[evals['env_step'] == evals['env_step'].max()]
frames = int(last['env_step'].max())
print(f'budget {BUDGET!r}: {frames} frames = {frames // 4} agent steps per run (Atari-100k is 100k agent steps)')
for row in last.groupby(['task', 'variant'])[['episode_return', 'hns']].mean().itertuples():
    print(f'  {row.Index[0]} der/{row.Index[1]}: raw score {row.episode_return:.1f}, HNS {row.hns:.3f}')
for game in games:
    print(f"  paper, {game}: PlayVirtual {ref.loc[game, 'PlayVirtual']}, DR2 {ref.loc[game, 'DR2']} at 100k agent steps")
for (task, variant), r in training.items():
    print(f'  {task} der/{variant}: clipped training reward per life, last 10% of agent steps: {r:.2f}')
for task, m in final_mask.iterrows():
    print(f'  {task} der/dr2 mask at the end: ' + ', '.join(f'{c[5:]} {m[c]:.2f}' for c in mask_cols))
for (task, variant), row in policy.groupby(level=['task', 'variant']).tail(1).droplevel('env_step').iterrows():
    held = 'a held action' if row.top_action_share > 0.95 else 'more than one action'
    print(f'  {task} der/{variant}, last evaluation: {row.episode_length:.0f} agent steps per game, action '
          f'{row.top_action:.0f} on {row.top_action_share:.0%} of steps ({held}), entropy '
          f'{row.action_entropy:.2f} of {row.uniform_entropy:.2f} nats')
print('Our runs are far shorter than the paper\\'s and use the simpler der base: compare trends, not numbers.')
"""),
]

# --------------------------------------------------------------------------------------------- 10
NOTEBOOKS["10_reproduction_report"] = [
    md(r"""
# 10 · Reproduction report: our committed results beside the paper's Tables 1-2

**You will learn** how to put "paper" beside "here" honestly: every number of ours carries its budget
and env steps, every paper number comes from `data/paper/`, and nothing is typed into this notebook.

**How long:** under a minute at every budget: it reads the committed results in `data/results/` (their
`README.md` gives the command and budget of each). Point `RUNS` at your own runs or sweep to report
on those.
"""),
    code("""
from pathlib import Path

RUNS = Path('../data/results/cartpole_small/runs')
dmc = dr2.paper_table('dmc')
dmc[(dmc.task == 'cartpole_swingup')].pivot(index='method', columns='benchmark', values='mean')
"""),
    code("""
from dr2_lite import results

ours = results.load_results(RUNS)
table = results.final_score_table(ours)
table
"""),
    code("""
from dr2_lite.report import write_report

report = write_report(RUNS, f'../runs/report-{BUDGET}', reps={'ci': 200, 'small': 2000, 'full': 2000}[BUDGET])
print(Path(report).read_text()[:1500])
"""),
    code("""
from dr2_lite.plots import learning_curves

fig, ax = learning_curves(ours, title='committed: sac vs sac+DR2, cartpole_swingup (small budget)')
"""),
    md(r"""
## PlayVirtual and its DR2 ablations beside Table 2

The committed `small` ablation sweep (`playvirtual`: base, +DR2, DR2 w/o RR, DR2 w/o mask on
cartpole_swingup, the runs notebook 06 reads) is the paper's own base on a Table 2 task, so its base
and +DR2 rows stand beside Table 2's PlayVirtual and DR2 there. The paper's ablation figure (Fig. 4)
uses other tasks and is not tabulated in `data/paper/`, so nothing of it is set beside the ablations.
"""),
    code("""
ABLATION_RUNS = Path('../data/results/ablations_small/runs')
ablations = results.final_score_table(results.load_results(ABLATION_RUNS))
ablations
"""),
    md(r"""
## Atari beside Table 1

The committed `small` Atari runs (`der` and `der + DR2`, 25k agent steps = 100k frames, a quarter of
Atari-100k) in raw game score and human-normalised score, beside the paper's Table 1 rows for the
same games (PlayVirtual and DR2 at 100k agent steps, and the Human and Random references).
"""),
    code("""
ATARI_RUNS = Path('../data/results/atari_small/runs')
atari_ours = results.final_score_table(results.load_results(ATARI_RUNS))
games = sorted(atari_ours.task.unique())
table1 = dr2.paper_table('atari100k')
paper_rows = table1[table1.game.isin(games)].pivot(index='game', columns='method', values='score')
paper_rows[['Random', 'Human', 'PlayVirtual', 'DR2']]
"""),
    code("""
results.format_score_table(atari_ours, value='hns', digits=3)
"""),
    md("## Summary"),
    code("""
paper = dmc[(dmc.task == 'cartpole_swingup') & (dmc.benchmark == 'dmc100k')].set_index('method')['mean']
for row in table.itertuples():
    print(f'here: {row.agent}/{row.variant} on {row.task}: {row.mean:.1f} ± {row.std:.1f} over {row.seeds} seed(s) '
          f'at {int(row.env_step)} env steps (budget {row.budget!r})')
print(f"paper (Table 2, DMC-100k, 100k env steps, 5 seeds): PlayVirtual {paper['PlayVirtual']:.0f}, DR2 {paper['DR2']:.0f}")
print('Ours is SAC, not PlayVirtual, at under half the paper\\'s steps: a trend check, not a reproduction of Table 2.')
for row in ablations.itertuples():
    print(f'here: {row.agent}/{row.variant} on {row.task}: {row.mean:.1f} ± {row.std:.1f} over {row.seeds} seed(s) '
          f'at {int(row.env_step)} env steps (budget {row.budget!r})')
print(f'This is the paper\\'s base at {int(ablations.env_step.max()) / 100_000:.0%} of DMC-100k\\'s env steps with '
      f'{int(ablations.seeds.min())} seeds: it shows the variants train, not Table 2\\'s numbers or ordering.')
for row in atari_ours.itertuples():
    print(f'here: {row.agent}/{row.variant} on {row.task}: score {row.mean:.1f}, HNS {row.hns_mean:.3f} '
          f'({row.seeds} seed(s), {int(row.env_step)} frames = {int(row.env_step) // 4} agent steps, budget {row.budget!r})')
for game in games:
    print(f"paper (Table 1, 100k agent steps), {game}: PlayVirtual {paper_rows.loc[game, 'PlayVirtual']}, "
          f"DR2 {paper_rows.loc[game, 'DR2']}, HNS of DR2 {dr2.human_normalized_score(paper_rows.loc[game, 'DR2'], game):.3f}")
print('Ours is the simpler der base at a quarter of the paper\\'s agent steps, one seed: a pipeline and trend check.')
"""),
]


def main(names: list[str]) -> None:
    out = Path(__file__).resolve().parent.parent / "notebooks"
    for name in names or NOTEBOOKS:
        nb = notebook(NOTEBOOKS[name])
        for i, cell in enumerate(nb.cells):  # stable ids: regenerating a notebook changes only what changed
            cell["id"] = f"{name[:2]}-{i:02d}"
        nbf.write(nb, out / f"{name}.ipynb")  # outputs cleared, as committed
        print(f"wrote notebooks/{name}.ipynb")


if __name__ == "__main__":
    main(sys.argv[1:])
