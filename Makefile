# kappamap quickstart: `make sweep` runs the default sweep, `make test` the test suite
# (`make test-fast`: the unit tests alone, no LAMMPS, Snakemake DAG, SLURM or browser).
# All create .venv (Python >= 3.11) when it is missing.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.kappamap-installed

.PHONY: sweep test test-fast venv bench clean-venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,slurm]"
	touch $(STAMP)

sweep: $(STAMP)
	$(BIN)/snakemake --profile profiles/local

test: $(STAMP)
	$(BIN)/python -m pytest -ra

test-fast: $(STAMP)
	$(BIN)/python -m pytest -ra -m "not lammps and not workflow and not slurm and not browser"

bench: $(STAMP)
	$(BIN)/python bench/bench_simulation.py
	$(BIN)/python bench/bench_near_jamming.py
	$(BIN)/python bench/bench_near_jamming.py --n 2000 --phi 0.60 0.615 0.62 0.625 --seeds 1 2 3 --resume
	$(BIN)/python bench/bench_analysis.py
	$(BIN)/python bench/bench_workflow.py
	$(BIN)/python bench/bench_parallel.py

clean-venv:
	rm -rf $(VENV)
