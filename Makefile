# Two commands set everything up on a fresh machine (see README.md):
#   make demo   - install into .venv, then run the main job
#   make test   - install into .venv, then run the test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test install bench

install: $(VENV)/.installed

# constraints.txt pins the CPU build of PyTorch this machine holds; elsewhere pip resolves as usual.
$(VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt -e ".[dev]"
	touch $@

demo: install
	$(BIN)/swarm-demo run aac --controller exploration --seeds 1-10

test: install
	$(BIN)/python -m pytest

bench: install
	$(BIN)/python benchmarks/engine.py
