"""The evaluations that notebooks 02, 09 and 11 run on the shipped agents at ``small``, committed so that
each notebook reads them in seconds (``TRAIN = True`` in a notebook computes them there instead):

- ``masked_evaluation.csv``: notebook 02's Fig. 2 sweep (``analysis.masked_evaluations`` with
  ``MASKED_EVALUATION_SETTINGS['small']``);
- ``mask_ranking.csv``: notebook 09's DR2 agent with its lowest-, highest-weighted and random dims zeroed
  (``analysis.mask_ranking_evaluation`` with ``MASK_RANKING_SETTINGS['small']``);
- ``representation_shift.csv``: how far each representation dimension of notebook 11's agents moves under
  each distraction (``generalization.representation_shifts``, ``SHIFT_STEPS['small']`` paired states);
- ``distracted_evaluation.csv``: notebook 11's agents under each distraction
  (``generalization.distracted_evaluation``, ``DISTRACTED_EPISODES['small']`` episodes per cell);
- ``computed_on.json``: the settings, the seconds each took, the CPU and the commit.

Both on the shipped ``sac`` and ``sac + DR2`` (cartpole_swingup, seed ``SHIPPED_SEED`` = 10, ``data/agents``),
with that seed for the episodes too:

    OMP_NUM_THREADS=1 python scripts/notebook_tables_small.py [masked_evaluation] [mask_ranking] [representation_shift]
        [distracted_evaluation]
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pandas as pd
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dr2_lite import analysis, generalization  # noqa: E402
from dr2_lite.catalogue import SHIPPED_SEED  # noqa: E402
from dr2_lite.experiments import NOTEBOOK_TABLES, trained_agents  # noqa: E402
from dr2_lite.runfolder import provenance  # noqa: E402
from dr2_lite.version import __version__  # noqa: E402

OUT = NOTEBOOK_TABLES
SEED = SHIPPED_SEED


def masked_evaluation(agents) -> tuple[pd.DataFrame, dict]:
    settings = analysis.MASKED_EVALUATION_SETTINGS["small"]
    return analysis.masked_evaluations(agents, "small", seed=SEED), {k: list(v) if isinstance(v, tuple) else v
                                                                      for k, v in settings.items()}


def distracted_evaluation(agents) -> tuple[pd.DataFrame, dict]:
    episodes = generalization.DISTRACTED_EPISODES["small"]
    rows = pd.concat([generalization.distracted_evaluation(a, a.train_config.resolved(), episodes=episodes,
                                                           seed=SEED, progress=False) for a in agents.values()],
                     ignore_index=True)
    return rows, {"episodes": episodes}


def mask_ranking(agents) -> tuple[pd.DataFrame, dict]:
    from dr2_lite.envs import make_env

    settings = analysis.MASK_RANKING_SETTINGS["small"]
    env = make_env("cartpole_swingup", seed=SEED)
    try:
        return analysis.mask_ranking_evaluation(agents["dr2"], env, seed=SEED, **settings), dict(settings)
    finally:
        env.close()


def representation_shift(agents) -> tuple[pd.DataFrame, dict]:
    steps = generalization.SHIFT_STEPS["small"]
    return generalization.representation_shifts(agents, steps, seed=SEED), {"steps": steps}


TABLES = {"masked_evaluation": masked_evaluation, "mask_ranking": mask_ranking,
          "representation_shift": representation_shift, "distracted_evaluation": distracted_evaluation}


def main(names) -> None:
    torch.set_num_threads(1)
    OUT.mkdir(parents=True, exist_ok=True)
    agents = trained_agents("small", seed=SEED, runs=ROOT / "runs" / "trained")
    if not all(getattr(a, "shipped", False) for a in agents.values()):
        raise SystemExit("the shipped agents of data/agents were not found: these files are their evaluations")
    record_path = OUT / "computed_on.json"
    record = json.loads(record_path.read_text()) if record_path.is_file() else {}
    for name in names:
        start = time.time()
        table, settings = TABLES[name](agents)
        table.to_csv(OUT / f"{name}.csv", index=False)
        record[name] = {"settings": settings, "seconds": round(time.time() - start, 1), "seed": SEED,
                        "provenance": provenance(__version__)}
        print(f"wrote {OUT / (name + '.csv')} ({len(table)} rows, {record[name]['seconds']} s)")
        record_path.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    unknown = set(sys.argv[1:]) - set(TABLES)
    if unknown:
        raise SystemExit(f"unknown table(s) {', '.join(sorted(unknown))}; choose from {', '.join(TABLES)}")
    main(sys.argv[1:] or list(TABLES))
