# Each target sets up .venv itself, so a fresh clone needs only `make demo` / `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Small matrices: BLAS threads only contend; parallelism comes from --jobs.
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: demo test test-fast bench figures samples training section5-docs clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/estimate-tension sample_signals/M12x260/step_05.wav --bolt M12x260

# Two pytest-xdist workers, one per core (the suite is CPU-bound); whole files per worker, so
# module-scoped fixtures (a Dask cluster, a server) are built once.
test: $(STAMP)
	$(BIN)/ruff check estimator calibration tests benchmarks scripts
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

# Everything but the tests marked slow (Monte Carlo coverage, Table 1, packaging): under 60 s.
test-fast: $(STAMP)
	$(BIN)/ruff check estimator calibration tests benchmarks scripts
	$(BIN)/python -m pytest -q -m "not slow"

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

figures: $(STAMP)
	$(BIN)/bolt-model figures --out figures

# Regenerate the SYNTHETIC data sets (seeded, deterministic).
samples: $(STAMP)
	$(BIN)/python scripts/make_sample_signals.py

training: $(STAMP)
	$(BIN)/python scripts/make_training_data.py

clean:
	rm -rf $(VENV) build *.egg-info

# Regenerate docs/section5.md from the Section 5 measurements (several minutes).
section5-docs: $(STAMP)
	$(BIN)/python scripts/make_section5_docs.py
