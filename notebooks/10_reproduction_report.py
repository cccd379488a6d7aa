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
# # 10 · Reproduction report: our committed results beside the paper's Tables 1-2
#
# **You will learn** how to put "paper" beside "here" honestly: every number of ours carries its budget
# and env steps, every paper number comes from `data/paper/`, and nothing is typed into this notebook.
#
# **How long:** under a minute at every budget (41 s measured at `small` from a fresh clone with two training runs sharing the cores, `data/results/notebooks_small/timing.csv`):
# it reads the committed results in `data/results/` (their
# `README.md` gives the command and budget of each). Point `RUNS` at your own runs or sweep to report
# on those.

# %%
from pathlib import Path

RUNS = Path('../data/results/cartpole_small/runs')
dmc = dr2.paper_table('dmc')
dmc[(dmc.task == 'cartpole_swingup')].pivot(index='method', columns='benchmark', values='mean')

# %%
from dr2_lite import results, tables

ours = results.load_results(RUNS)
table = tables.final_score_table(ours)
table

# %%
from dr2_lite.report import write_report

import re

from IPython.display import Image, Markdown, display

report = write_report(RUNS, f'../runs/report-{BUDGET}', reps={'ci': 200, 'small': 2000, 'full': 2000}[BUDGET])
text = Path(report).read_text()
figures = re.findall(r'!\[[^]]*\]\(([^)]+\.png)\)', text)
display(Markdown(re.sub(r'!\[[^]]*\]\([^)]+\.png\)', '', text)))  # the report's text and tables
for name in figures:  # and its figures, shown here rather than only saved beside report.md
    display(Image(filename=str(Path(report).parent / name)))
print(f'{report}: {len(text.splitlines())} lines, {len(figures)} figure(s)')

# %%
from dr2_lite.plots import learning_curves

fig, ax = learning_curves(ours, title='committed: sac vs sac+DR2, cartpole_swingup (small budget)')

# %% [markdown]
# ## PlayVirtual and its DR2 ablations beside Table 2
#
# The committed `small` ablation sweep (`playvirtual`: base, +DR2, DR2 w/o RR, DR2 w/o mask on
# cartpole_swingup, the runs notebook 06 reads) is the paper's own base on a Table 2 task, so its base
# and +DR2 rows stand beside Table 2's PlayVirtual and DR2 there. The paper's ablation figure (Fig. 4)
# uses other tasks and is not tabulated in `data/paper/`, so nothing of it is set beside the ablations.

# %%
ABLATION_RUNS = Path('../data/results/ablations_small/runs')
ablations = tables.final_score_table(results.load_results(ABLATION_RUNS))
ablations

# %% [markdown]
# ## Atari beside Table 1
#
# The committed `small` Atari runs of the base that learns here, `drq_eps` (and `drq_eps + DR2` where it has
# run; 25k agent steps = 100k frames, a quarter of Atari-100k; the `seeds` column counts them), in raw game score and
# human-normalised score, beside the paper's Table 1 rows for the same games (PlayVirtual and DR2 at 100k
# agent steps, and the Human and Random references). The first base, `der`, held one action and scored 0
# on two of these games (`data/results/atari_small`; notebook 08's last section keeps it as the example).

# %%
ATARI_RUNS = Path('../data/results/atari_base_choice/runs')
atari_ours = tables.final_score_table(results.load_results(ATARI_RUNS))
games = sorted(atari_ours.task.unique())
table1 = dr2.paper_table('atari100k')
paper_rows = table1[table1.game.isin(games)].pivot(index='game', columns='method', values='score')
paper_rows[['Random', 'Human', 'PlayVirtual', 'DR2']]

# %%
tables.format_score_table(atari_ours, value='hns', digits=3)

# %% [markdown]
# Over the five games, the report's rliable aggregates of the human-normalised score (IQM, mean, median,
# optimality gap, 95 % stratified-bootstrap intervals) for every method with at least 2 finished seeds on
# every game. Two seeds per game make an interval that reads narrower than the truth: it shows the spread of
# these runs, not a population claim.

# %%
import pandas as pd

atari_report = write_report(ATARI_RUNS, f'../runs/report-atari-{BUDGET}', reps={'ci': 200}.get(BUDGET, 2000))
agg_csv = atari_report.parent / 'aggregates.csv'  # written only when some method qualifies
columns = ['method', 'metric', 'value', 'ci_low', 'ci_high', 'runs', 'tasks']
atari_agg = pd.read_csv(agg_csv)[columns] if agg_csv.exists() else pd.DataFrame(columns=columns)
for name in re.findall(r'!\[aggregates[^]]*\]\(([^)]+\.png)\)', atari_report.read_text()):
    display(Image(filename=str(atari_report.parent / name)))
atari_agg

# %% [markdown]
# The paper's own Atari base, `playvirtual_atari_cpu` (PlayVirtual on SPR at CPU sizes), has run on one
# game only, KungFuMaster, one seed of each variant (5-6 hours a run here, `data/results/atari_pv`):

# %%
PV_RUNS = Path('../data/results/atari_pv/runs')
pv_ours = tables.final_score_table(results.load_results(PV_RUNS))
tables.format_score_table(pv_ours, value='hns', digits=3)

# %% [markdown]
# ## Table 3: generalisation (DMC-GB)
#
# Table 3 trains SVEA and SVEA + DR2 on clean DMC frames and evaluates them on DMC-GB's `video_easy` and
# `video_hard` settings, where the background is replaced by natural videos. Those videos are a download
# this package may not make at run time; `svea` is an agent here and `python -m dr2_lite evaluate
# --distraction` scores a trained run under colour shifts and local video-like proxies. Two seeds of the
# `svea` pair at `small` are committed (`data/results/svea_small/`) and read beside Table 3 in notebook 11;
# the paper's cells:

# %%
gb = dr2.paper_table('dmcgb')
gb.pivot_table(index=['setting', 'task'], columns='method', values='mean')

# %% [markdown]
# ## DR2 against its base, seed by seed: every committed comparison
#
# Every table above sets means side by side. A method is judged against its base by the per-seed
# difference of their final returns, with a 95 % t interval over the seeds (`dr2.compare`; for every
# committed comparison, `dr2.committed`: the README's results table is this one). **Predict first:** of the
# committed comparisons (1 to 10 paired seeds or game x seed pairs each), how many intervals do you expect
# to exclude 0?

# %%
from IPython.display import Markdown

display(Markdown(dr2.committed.results_table()))
comparisons = dr2.committed.committed_comparisons()
rows = comparisons[comparisons['n'] >= 2]  # one seed has no interval
apart = rows[(rows['t_low'] > 0) | (rows['t_high'] < 0)]
print(f'{len(apart)} of the {len(rows)} intervals exclude 0; {len(comparisons) - len(rows)} comparison(s) rest on one seed')

# %% [markdown]
# How many seeds would it take? The paper ran five seeds per task; at its own stated standard deviations,
# its DMC-100k gaps over PlayVirtual would need far more (`python -m dr2_lite power --paper`):

# %%
power = dr2.power.paper_power_table()
display(power.pivot_table(index='task', columns='setting', values='seeds_per_arm'))
for setting, g in power.groupby('setting', sort=False):
    print(f"{setting}: {int((g['seeds_per_arm'] <= dr2.power.PAPER_SEEDS).sum())} of {len(g)} gaps detectable at "
          f"80 % power with {dr2.power.PAPER_SEEDS} seeds per arm; median seeds needed {g['seeds_per_arm'].median():.0f}")

# %% [markdown]
# That is why this package runs one comparison designed to answer: `data/results/preregistered_cartpole_small/plan.json`
# fixed, before its runs, the agents, task, budget, 12 seeds (from the power calculation on the spread of
# seeds 1-3), the metric and the analysis (`python -m dr2_lite compare --plan ...`). Until every pair is in,
# the analysis refuses and says what is missing, so nobody reads a partial result as an answer; once they
# are, it prints what the plan said it would, whatever the outcome (its decision is the primary metric's
# t interval; the secondary metric and the one-CPU-kind sensitivity are read beside it, never used to
# overturn it):

# %%
from dr2_lite.plans import PlanMismatch, analyse_plan

try:
    print(analyse_plan('../data/results/preregistered_cartpole_small/plan.json'))
except PlanMismatch as err:
    print(f'not yet: {err}')

# %% [markdown]
# **Look before you read the interval.** Each dot is one seed: that seed's DR2 run minus its base run
# (`paired.csv`, written by the analysis). The bar is the mean with its 95 % t interval. **Predict first:**
# with a mean difference of a few points and single seeds spread over tens of points, how many of the 12
# dots would you expect on each side of 0?

# %%
import matplotlib.pyplot as plt

PREREG = Path('../data/results/preregistered_cartpole_small')
if (PREREG / 'paired.csv').is_file():
    paired = pd.read_csv(PREREG / 'paired.csv')
    primary = pd.read_csv(PREREG / 'analysis.csv').query("metric == 'final' and pairs == 'all'").iloc[0]
    fig, ax = plt.subplots(figsize=(7, 2.4))
    heights = np.linspace(-0.2, 0.2, len(paired))  # spread the dots up and down so that close ones stay apart
    ax.scatter(paired['diff'], heights, color='tab:blue')
    for row, y in zip(paired.itertuples(), heights):
        ax.annotate(f'seed {row.seed}', (row.diff, y), textcoords='offset points', xytext=(0, 6), ha='center', fontsize=7)
    ax.errorbar(primary['mean'], -0.5, xerr=[[primary['mean'] - primary['t_low']], [primary['t_high'] - primary['mean']]],
                fmt='D', color='black', capsize=4, label=f"mean {primary['mean']:+.1f}, 95 % t interval")
    ax.axvline(0, color='grey', lw=0.8)
    ax.set(yticks=[], ylim=(-0.9, 0.5), xlabel='DR2 - base, final evaluation return (one dot per seed)')
    ax.legend(loc='lower right', fontsize=8)
    plt.show()
    print(f"{int((paired['diff'] > 0).sum())} of {len(paired)} seeds above 0; interval "
          f"[{primary['t_low']:+.1f}, {primary['t_high']:+.1f}] over {int(primary['n'])} seeds")
else:
    print('the analysis has not run yet: no paired.csv')

# %% [markdown]
# ## Summary

# %%
paper = dmc[(dmc.task == 'cartpole_swingup') & (dmc.benchmark == 'dmc100k')].set_index('method')['mean']
for row in table.itertuples():
    print(f'here: {row.agent}/{row.variant} on {row.task}: {row.mean:.1f} ± {row.std:.1f} over {row.seeds} seed(s) '
          f'at {int(row.env_step)} env steps (budget {row.budget!r})')
print(f"paper (Table 2, DMC-100k, 100k env steps, 5 seeds): PlayVirtual {paper['PlayVirtual']:.0f}, DR2 {paper['DR2']:.0f}")
print('Ours is SAC, not PlayVirtual, at under half the paper\'s steps: a trend check, not a reproduction of Table 2.')
for row in ablations.itertuples():
    print(f'here: {row.agent}/{row.variant} on {row.task}: {row.mean:.1f} ± {row.std:.1f} over {row.seeds} seed(s) '
          f'at {int(row.env_step)} env steps (budget {row.budget!r})')
print(f'This is the paper\'s base at {int(ablations.env_step.max()) / 100_000:.0%} of DMC-100k\'s env steps with '
      f'{int(ablations.seeds.min())} seeds: it shows the variants train, not Table 2\'s numbers or ordering.')
for row in atari_ours.itertuples():
    print(f'here: {row.agent}/{row.variant} on {row.task}: score {row.mean:.1f}, HNS {row.hns_mean:.3f} '
          f'({row.seeds} seed(s), {int(row.env_step)} frames = {int(row.env_step) // 4} agent steps, budget {row.budget!r})')
for game in games:
    print(f"paper (Table 1, 100k agent steps), {game}: PlayVirtual {paper_rows.loc[game, 'PlayVirtual']}, "
          f"DR2 {paper_rows.loc[game, 'DR2']}, HNS of DR2 {dr2.human_normalized_score(paper_rows.loc[game, 'DR2'], game):.3f}")
for row in atari_agg[atari_agg['metric'] == 'IQM'].itertuples():
    print(f'here: {row.method} over {row.tasks} games x {row.runs} seeds: HNS IQM {row.value:.3f} '
          f'[{row.ci_low:.3f}, {row.ci_high:.3f}] (95 % stratified bootstrap)')
table1_scores = table1.set_index(['game', 'method'])['score']
for row in pv_ours.itertuples():
    paper_method = 'PlayVirtual' if row.variant == 'base' else 'DR2'
    print(f'here: {row.agent}/{row.variant} on {row.task}: score {row.mean:.1f}, HNS {row.hns_mean:.3f} '
          f'({row.seeds} seed(s), {int(row.env_step)} frames); Table 1\'s {paper_method}: '
          f'{table1_scores[(row.task, paper_method)]}')
print(f'{len(apart)} of the {len(rows)} committed DR2-vs-base intervals over seeds exclude 0 (the table above).')
if (PREREG / 'analysis.csv').is_file():
    print(f"pre-registered (sac, cartpole_swingup, small, {int(primary['n'])} seeds, planned before its runs): "
          f"DR2 - base {primary['mean']:+.1f}, 95 % t interval [{primary['t_low']:+.1f}, {primary['t_high']:+.1f}]: "
          f"{primary['verdict']}")
most = int(atari_ours['seeds'].max())
print(f'Ours is the simpler drq_eps base at a quarter of the paper\'s agent steps, at most {most} seed(s) per game: '
      'a pipeline and trend check.')

# %% [markdown]
# ## Exercises
#
# Try each before opening its solution (the collapsed cell below it; the test suite runs every solution).
#
# 1. **How often does the paper itself show a DR2 gain?** With `dr2.paper.dr2_gap`, count the DMC-100k and
#    DMC-500k tasks of Table 2 on which DR2's gap over PlayVirtual is larger than one seed std. *Predict
#    first:* most, half, or few?
# 2. **Ours against our spread.** In the committed ablation runs, compute `dr2 - base` seed by seed and its
#    95 % t interval by hand (`mean ± t_{n-1, 0.975} · sd / sqrt(n)`, `scipy.stats.t.ppf`), check it against
#    `dr2_lite.stats.paired_comparison`, and say how many seeds that spread would need to detect the mean seen.
# 3. **What a budget can show.** The committed `small` Atari runs have one or two seeds per game. Using
#    Table 1's DR2 and PlayVirtual scores on the same games, compute the paper's HNS gap per game and say why
#    so few seeds of ours cannot confirm or refute a gap of that size.

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 1
tasks = sorted(dmc['task'].unique())
for bench in ('dmc100k', 'dmc500k'):
    g = dr2.paper.dr2_gap(tasks, benchmark=bench)
    print(f'{bench}: DR2 ahead by more than one std on {int((~g.within_std & (g.gap > 0)).sum())} of {len(g)} '
          f'tasks; inside one std on {int(g.within_std.sum())}')
    for row in g.itertuples():  # by hand from Table 2's rows
        r = dmc[(dmc.benchmark == bench) & (dmc.task == row.task)].set_index('method')
        gap = r.loc['DR2', 'mean'] - r.loc['PlayVirtual', 'mean']
        assert abs(row.gap - gap) < 1e-9
        assert row.within_std == (abs(gap) <= max(r.loc['DR2', 'std'], r.loc['PlayVirtual', 'std']))

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 2
from scipy import stats as sps

from dr2_lite import stats

abl_runs = dr2.compare.run_scores('../data/results/ablations_small/runs')
per_seed = abl_runs.pivot_table(index='seed', columns='variant', values='score')
d = (per_seed['dr2'] - per_seed['base']).to_numpy()
half = sps.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
c = stats.paired_comparison(per_seed['base'].to_dict(), per_seed['dr2'].to_dict())
assert abs(c.t_low - (d.mean() - half)) < 1e-9 and abs(c.t_high - (d.mean() + half)) < 1e-9
print(f'ours: dr2 - base per seed {np.round(d, 1).tolist()}, mean {d.mean():+.1f}, 95 % t interval '
      f'[{d.mean() - half:+.1f}, {d.mean() + half:+.1f}] over {len(d)} seeds; '
      f'{stats.seeds_needed(abs(d.mean()), d.std(ddof=1))} seeds would detect {abs(d.mean()):.1f} at this spread '
      f'(a spread from {len(d)} seeds is itself a rough number)')

# %% tags=["solution"] jupyter={"source_hidden": true}
# Solution 3: with one seed we have no between-seed spread at all, and with two a spread from two numbers,
# so no gap of ours can be set against noise of the kind Table 1 averages over (the mean of many runs per game).
for game in games:
    hns_gap = (dr2.human_normalized_score(paper_rows.loc[game, 'DR2'], game)
               - dr2.human_normalized_score(paper_rows.loc[game, 'PlayVirtual'], game))
    print(f'{game}: Table 1 HNS gap DR2 - PlayVirtual {hns_gap:+.3f}')
print(f"our Atari runs: {int(atari_ours['seeds'].max())} seed(s) per (method, game)")
