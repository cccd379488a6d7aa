"""Every notebook has a readable source: ``notebooks/NAME.py`` in Jupytext's percent format, paired with
the committed ``notebooks/NAME.ipynb`` (cleared of outputs).

Edit either side: in JupyterLab with jupytext installed (it is, in ``.venv``) the pair is kept in step
through ``notebooks/jupytext.toml``; from an editor, change the ``.py`` and run ``make notebooks``
(``jupytext --update --to ipynb``, which keeps the cell ids). This test names the first cell where a
pair disagrees, so that an edit made on one side only cannot be committed.
"""
import ast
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
    first_cell = have.cells[0]
    assert first_cell.metadata.get("tags") == ["parameters"] and "BUDGET = dr2.budget()" in first_cell.source
    for cell in have.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, \
                f"{name}: commit it with outputs cleared (`make clean-notebooks`)"

