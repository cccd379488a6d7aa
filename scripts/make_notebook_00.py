"""Writes notebooks/00_quickstart.ipynb (kept as a script so the notebook's source is reviewable)."""
import nbformat as nbf

cells = [
    nbf.v4.new_code_cell(
        "import numpy as np\nimport torch\n\nimport dr2_lite as dr2\n\n"
        "SEED = 1\nBUDGET = dr2.budget()  # DR2_BUDGET=ci|small|full; default small\n"
        "torch.manual_seed(SEED)\nnp.random.seed(SEED)\nprint(f'dr2_lite {dr2.__version__}, budget {BUDGET!r}')",
        metadata={"tags": ["parameters"]}),
    nbf.v4.new_markdown_cell(
        "# 00 · Quickstart: DR2 in five minutes\n\n"
        "**You will learn** what the two parts of DR2 are and how to train a pixel SAC agent with and without "
        "them from Python.\n\n"
        "**How long:** `ci` about 3 minutes on 2 CPU cores (a pipeline check, not a result); `small` "
        "(40k environment steps per run, two runs) roughly 2-3 hours; `full` (the paper's 100k) longer still.\n\n"
        "DR2 adds two things to any pixel agent whose encoder produces a representation $h$:\n\n"
        "1. a **redundancy-reduction loss** (Eq. 1): the cross-correlation $C$ (Eq. 2) between the online "
        "projector's output $z^A$ and the target projector's output $z^B$ of two augmented views is pushed "
        "to the identity, $\\sum_i (1-C_{ii})^2 + \\lambda \\sum_{i\\neq j} C_{ij}^2$;\n"
        "2. a **dimensional mask** $\\omega$, one weight per dimension, $\\tilde h = h \\odot \\omega$ (Eq. 3), "
        "learned from the RL loss alone through a trial step $\\theta' = \\theta - \\ell\\,\\nabla_\\theta "
        "L_{RL}$ (Eq. 6) and $\\omega \\leftarrow \\arg\\min_\\omega L_{RL}(\\theta', \\omega)$ (Eq. 5)."),
    nbf.v4.new_markdown_cell("## The RR loss on two toy embeddings\n\nA batch whose 8 dimensions are copies of "
                             "one signal is maximally redundant; an orthogonal batch is not redundant at all."),
    nbf.v4.new_code_cell(
        "signal = torch.randn(256, 1)\nredundant = signal.repeat(1, 8)\n"
        "decorrelated, _ = torch.linalg.qr(torch.randn(256, 8))\n"
        "for name, z in [('redundant', redundant), ('decorrelated', decorrelated)]:\n"
        "    inv, red = dr2.rr_terms(z, z)\n"
        "    print(f'{name:>12}: invariance {inv.item():.3f}, off-diagonal sum {red.item():.3f}')\n"
        "inv, red = dr2.rr_terms(redundant, redundant)\n"
        "assert abs(red.item() - 8 * 7) < 1e-3  # every off-diagonal C_ij is 1\n"
        "assert dr2.rr_loss(decorrelated, decorrelated, lambda_offdiag=1.0).item() < 1e-6"),
    nbf.v4.new_markdown_cell(
        "## Train `sac` and `sac + DR2`\n\n`dr2.experiments.demo` runs the same training loop as "
        "`python -m dr2_lite train`, once without and once with DR2, on `cartpole_swingup`. Step counts are "
        "**environment steps** (agent steps × action repeat 8). Runs are resumable: rerunning this cell "
        "skips finished runs."),
    nbf.v4.new_code_cell(
        "from dr2_lite.experiments import demo\n\n"
        "table = demo(budget=BUDGET, seeds=1, out=f'../runs/quickstart-{BUDGET}', progress=False)"),
    nbf.v4.new_code_cell(
        "from dr2_lite.plots import learning_curves\nfrom dr2_lite.results import load_runs\n\n"
        "evals = load_runs(f'../runs/quickstart-{BUDGET}')\n"
        "fig, ax = learning_curves(evals, title=f'cartpole_swingup, budget {BUDGET}')"),
    nbf.v4.new_markdown_cell("## Summary"),
    nbf.v4.new_code_cell(
        "final = table.set_index('variant')['mean']\n"
        "steps = int(table['env_step'].max())\n"
        "print(f'After {steps} environment steps (budget {BUDGET!r}, one seed):')\n"
        "for variant, value in final.items():\n"
        "    print(f'  sac/{variant}: final evaluation return {value:.1f}')\n"
        "if BUDGET == 'ci':\n"
        "    print('At the ci budget this only shows that the pipeline runs end to end.')\n"
        "else:\n"
        "    print('One seed: a difference between the two is not evidence either way; see notebook 06.')"),
]
nb = nbf.v4.new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3",
                                                                "language": "python"}})
nbf.write(nb, "notebooks/00_quickstart.ipynb")
