# Two commands set everything up on a fresh machine (see README.md):
#   make demo   - install into .venv, then run the main job
#   make test   - install into .venv, then run the test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test lint install bench

install: $(VENV)/.installed

# constraints.txt pins the CPU build of PyTorch this machine holds; elsewhere pip resolves as usual.
$(VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt -e ".[dev]"
	touch $@

# The main job: design a Homing controller from the shipped demonstrations alone (Demo-Cho),
# small enough to finish in a few minutes on 2 cores; the results land in runs/demo/.
demo: install
	$(BIN)/swarm-demo design homing --demos --designer chocolate --iterations 4 --budget 1000 \
		--seed 1 --out runs/demo --resume

test: install
	$(BIN)/python -m pytest

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: install
	$(BIN)/python benchmarks/engine.py
