# Quick start: `make demo` and `make test`. Both create .venv on first use.
# `make results` regenerates every committed folder under results/ with the current code.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test results mutation venv docs clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/truckride demo --out results/default_study

test: $(STAMP)
	$(BIN)/python -m pytest -q

# docs/study-file.md is generated from the study-file schema (a test checks it is current).
docs: $(STAMP)
	$(BIN)/truckride study docs --out docs/study-file.md

# Every committed results folder, full runs (several minutes on 2 cores; the benchmarks run
# last, on a machine left otherwise idle). Grid chunks of earlier runs are removed first: a
# chunk holds the metric columns of the code that wrote it, so resuming one would keep stale
# columns.
STUDY_FILES := studies/default_study.toml studies/payload_eu_study.toml studies/robust_study.toml studies/eu_4x2_tri_study.toml
results: $(STAMP)
	rm -rf results/default_study/grid/chunks results/payload_eu_study/grid/chunks results/robust_study/grid/chunks results/eu_4x2_tri_study/grid/chunks
	for f in $(STUDY_FILES); do $(BIN)/truckride study run $$f --restart --yes --no-progress || exit 1; done
	$(BIN)/python studies/reproduce_paper.py
	$(BIN)/python studies/spivey_grid.py --restart --no-progress
	$(BIN)/python studies/placement_then_ride.py
	$(BIN)/python studies/optimise_casadi.py
	$(BIN)/python studies/benchmark_evaluator.py
	$(BIN)/python studies/benchmark_layouts.py
	$(BIN)/python studies/benchmark_scaling.py
	$(BIN)/python studies/benchmark_grid.py --dask
	$(BIN)/python studies/benchmark_timedomain.py
	$(BIN)/python studies/benchmark_uq.py

# Mutation testing (mutmut 3), not part of CI: 4-30 min per module on this shared 2-core machine
# (results/benchmarks/mutation.md gives each module's wall time and the set that fits in an hour);
# response, pareto, grid and nlp mutate the SUBSETS of studies/mutation.py. MODULES="road limits"
# runs some; the report goes to results/benchmarks/mutation.md.
mutation: $(STAMP)
	$(BIN)/python studies/mutation.py $(MODULES)

clean:
	rm -rf $(VENV) .pytest_cache build truckride-results
