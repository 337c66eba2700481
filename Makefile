# Two commands for a newcomer: `make demo` and `make test`. Both create or reuse .venv.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv demo test lint weights clean

venv: $(STAMP)

# torch is pinned here (a local CPU wheel); the package itself only asks for a range.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet pybullet==3.2.7
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The main job: fresh data, cache, gates, evaluation, Panda trials and a report in runs/demo.
demo: venv
	$(BIN)/ecnn demo --out runs/demo

lint: venv
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

test: lint
	$(BIN)/python -m pytest -q

# The bundled expert weights: simulator data of expert-train objects, then training (hours on
# a laptop CPU; resumable: run it again after an interruption).
weights: venv
	scripts/bundled-weights.sh

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info
