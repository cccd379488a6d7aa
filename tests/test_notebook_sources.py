"""The committed notebooks are what scripts/make_notebooks.py writes, with outputs cleared.

An edit made in a notebook alone would be lost the next time the notebooks are regenerated; this test
names the notebook and its first differing cell so the edit can be moved into the generator.
"""
import importlib.util
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("make_notebooks", ROOT / "scripts" / "make_notebooks.py")
make_notebooks = importlib.util.module_from_spec(spec)
spec.loader.exec_module(make_notebooks)


def test_every_notebook_has_a_source_and_every_source_a_notebook():
    committed = sorted(p.stem for p in (ROOT / "notebooks").glob("*.ipynb"))
    assert committed == sorted(make_notebooks.NOTEBOOKS)


@pytest.mark.parametrize("name", sorted(make_notebooks.NOTEBOOKS))
def test_committed_notebook_matches_its_source(name):
    nb = nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4)
    wanted = make_notebooks.notebook(make_notebooks.NOTEBOOKS[name]).cells
    have = [(c.cell_type, c.source) for c in nb.cells]
    want = [(c.cell_type, c.source) for c in wanted]
    first = next((i for i, (h, w) in enumerate(zip(have, want)) if h != w), min(len(have), len(want)))
    assert have == want, (f"notebooks/{name}.ipynb differs from scripts/make_notebooks.py from cell {first} on; "
                          f"edit the generator and run `.venv/bin/python scripts/make_notebooks.py {name}`")
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{name}: commit it with outputs cleared"
