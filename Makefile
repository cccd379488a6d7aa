# Two commands set everything up on a fresh machine (see README):
#   make demo   install (.venv + Debian GL libraries if missing), then the quick DR2-vs-baseline run
#   make test   install, then pytest over tests/ and nbval over every notebook at the ci budget
PY := .venv/bin/python

.PHONY: setup demo test notebooks clean-notebooks

setup:
	@bash scripts/setup.sh

demo: setup
	$(PY) -m dr2_lite demo

# one pytest-xdist worker per CPU (at most 4), one torch thread each; --dist loadfile keeps each test module
# (its module fixtures) and each notebook (its cells, in order, in one kernel) on one worker
test: setup
	DR2_BUDGET=ci MPLBACKEND=Agg OMP_NUM_THREADS=1 $(PY) -m pytest -q -n logical --maxprocesses 4 --dist loadfile \
		--durations 25 tests notebooks --nbval-lax --nbval-sanitize-with notebooks/sanitize.cfg --nbval-current-env

# the notebooks' sources are notebooks/NN_*.py (Jupytext percent format): rewrite each .ipynb from its .py,
# keeping its cell ids (tests/test_notebook_sources.py checks that every pair agrees)
notebooks:
	$(PY) -m jupytext --update --to ipynb notebooks/[0-9]*.py

clean-notebooks:
	$(PY) -m jupyter nbconvert --clear-output --inplace notebooks/*.ipynb
