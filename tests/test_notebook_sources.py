"""Every notebook has a readable source: ``notebooks/NAME.py`` in Jupytext's percent format, paired with
the committed ``notebooks/NAME.ipynb`` (cleared of outputs).

Edit either side: in JupyterLab with jupytext installed (it is, in ``.venv``) the pair is kept in step
through ``notebooks/jupytext.toml``; from an editor, change the ``.py`` and run ``make notebooks``
(``jupytext --update --to ipynb``, which keeps the cell ids). This test names the first cell where a
pair disagrees, so that an edit made on one side only cannot be committed.
"""
import ast
import re
import tomllib
from pathlib import Path

import jupytext
import nbformat
import pytest

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
NAMES = sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb"))


def cells(nb) -> list[tuple[str, str]]:
    return [(c.cell_type, c.source) for c in nb.cells]


def test_every_notebook_has_a_source_and_every_source_a_notebook():
    assert NAMES, "no notebook found"
    assert NAMES == sorted(p.stem for p in NOTEBOOKS.glob("*.py"))


@pytest.mark.parametrize("name", NAMES)
def test_notebook_and_its_source_agree(name):
    source = (NOTEBOOKS / f"{name}.py").read_text()
    ast.parse(source)  # the source is plain Python: markdown cells are comments
    have = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    want = jupytext.reads(source, fmt="py:percent")
    first = next((i for i, (h, w) in enumerate(zip(cells(have), cells(want))) if h != w),
                 min(len(have.cells), len(want.cells)))
    assert cells(have) == cells(want), (
        f"notebooks/{name}.ipynb and notebooks/{name}.py differ from cell {first} on; edit the .py and run "
        "`make notebooks`")
    filters = {k: v for k, v in tomllib.loads((NOTEBOOKS / "jupytext.toml").read_text()).items() if k != "formats"}
    assert have.metadata.get("jupytext") == filters, (
        f"{name}.ipynb records other jupytext filters than notebooks/jupytext.toml: delete its 'jupytext' "
        "metadata and run `make notebooks`")
    first_cell = have.cells[0]
    assert first_cell.metadata.get("tags") == ["parameters"] and "BUDGET = dr2.budget()" in first_cell.source
    for cell in have.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, \
                f"{name}: commit it with outputs cleared (`make clean-notebooks`)"



def exercises(nb) -> tuple[int, list]:
    """How many exercises the notebook's "## Exercises" cell lists, and the solution cells after it."""
    heads = [i for i, c in enumerate(nb.cells) if c.cell_type == "markdown" and c.source.startswith("## Exercises")]
    if not heads:
        return 0, []
    listed = len(re.findall(r"^\d+\. ", nb.cells[heads[0]].source, flags=re.M))
    return listed, [c for c in nb.cells[heads[0] + 1:] if "solution" in c.metadata.get("tags", [])]


@pytest.mark.parametrize("name", NAMES)
def test_exercises_end_the_notebook_with_a_hidden_solution_each(name):
    """3-5 exercises from notebook 01 on, each with a solution cell collapsed out of the student's view;
    nbval runs the solutions with the rest, so a solution that stops working fails the suite."""
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    listed, solutions = exercises(nb)
    if name.startswith("00"):  # the quickstart is a tour, not a lesson
        return
    assert 3 <= listed <= 5, f"{name}: {listed} exercises"
    assert len(solutions) == listed, f"{name}: {listed} exercises, {len(solutions)} solution cells"
    for cell in solutions:
        assert cell.cell_type == "code" and cell.metadata.get("jupyter", {}).get("source_hidden") is True
        assert cell.source.startswith("# Solution"), cell.source[:40]


TIMING = NOTEBOOKS.parent / "data" / "results" / "notebooks_small" / "timing.csv"
#: How far a header's measured seconds may sit from the latest ``timing.csv`` row of its notebook.
HEADER_TIME_MARGIN = 0.25


def header_seconds(source: str) -> list[int]:
    """The ``N s measured`` figures of a notebook source's **How long:** paragraph."""
    lines = source.splitlines()
    start = next((i for i, line in enumerate(lines) if "**How long:**" in line), None)
    if start is None:
        return []
    paragraph = []
    for line in lines[start:]:
        if line.strip() in ("#", "") or not line.startswith("#"):
            break
        paragraph.append(line.lstrip("# "))
    return [int(n) for n in re.findall(r"\((\d+) s measured", " ".join(paragraph))]


def latest_small_seconds() -> dict[str, int]:
    """Per notebook, the seconds of the last ``timing.csv`` row at ``small`` that finished (status 0)."""
    import csv

    out = {}
    with TIMING.open() as f:
        for row in csv.DictReader(f):
            if row["budget"] == "small" and row["status"] == "0":
                out[row["notebook"]] = int(row["seconds"])
    return out


@pytest.mark.parametrize("name", NAMES)
def test_each_header_states_the_time_its_latest_timing_row_measured(name):
    """Every header's **How long:** says ``(N s measured`` at ``small``, and N is within 25 % of the latest
    finished row of ``data/results/notebooks_small/timing.csv`` for that notebook: re-timing a notebook
    (``scripts/run_notebooks.sh small NAME``) and not its header, or the reverse, fails here."""
    claimed = header_seconds((NOTEBOOKS / f"{name}.py").read_text())
    assert claimed, f"{name}: its **How long:** paragraph states no '(N s measured' figure at small"
    measured = latest_small_seconds().get(name)
    assert measured is not None, f"{name}: no finished small row in {TIMING}"
    assert abs(claimed[0] - measured) <= HEADER_TIME_MARGIN * measured, (
        f"{name}: its header says {claimed[0]} s, the latest timing.csv row {measured} s")


def test_the_header_time_check_can_fail():
    assert header_seconds("# **How long:** about a minute (65 s measured, here).\n#\n# (9 s measured") == [65]
    assert header_seconds("# no paragraph") == []


def test_the_timing_table_reads_as_one_table():
    """``timing.csv`` is read by people with pandas: every row has the header's six fields (an ``alongside``
    note with a comma in it is quoted), so ``pd.read_csv`` gives one column per field, none spilled over."""
    import csv

    import pandas as pd

    with TIMING.open() as f:
        header, *rows = list(csv.reader(f))
    assert header == ["notebook", "budget", "status", "seconds", "commit", "alongside"]
    assert [i for i, row in enumerate(rows, 2) if len(row) != len(header)] == []
    table = pd.read_csv(TIMING)
    assert list(table.columns) == header and len(table) == len(rows)
    assert pd.to_numeric(table["seconds"]).notna().all()


#: The notebooks that load the shipped agents (data/agents) at ``small``.
SHIPPED_USERS = [n for n in NAMES if re.search(r"\b(use_shipped|shipped_agent|trained_agents|notebook_table)\(",
                                               (NOTEBOOKS / f"{n}.py").read_text())]


def test_some_notebooks_load_the_shipped_agents():
    assert {"00_quickstart", "05_dr2_on_dmc"} <= set(SHIPPED_USERS)


@pytest.mark.parametrize("name", SHIPPED_USERS)
def test_a_notebook_that_loads_the_shipped_agents_reads_their_seed_from_the_library(name):
    # The shipped agents' seed lives once, in dr2_lite.catalogue.SHIPPED_SEED; a notebook typing the number
    # beside it would load another seed's agents (or train them) silently once the agents are re-shipped.
    source = (NOTEBOOKS / f"{name}.py").read_text()
    assert re.search(r"^SEED = SHIPPED_SEED\b", source, re.M), f"{name}: say SEED = SHIPPED_SEED (from dr2_lite.catalogue)"
