# Each target sets up .venv itself, so a fresh clone needs only `make demo` / `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint figures samples clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/bolt-model predict --bolt M12x260 --tension-kN 1 5 10 20 40 --modes 3

test: $(STAMP)
	$(BIN)/ruff check estimator calibration tests benchmarks scripts
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

figures: $(STAMP)
	$(BIN)/bolt-model figures --out figures

clean:
	rm -rf $(VENV) build *.egg-info
