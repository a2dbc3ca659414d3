# One entry point for humans and CI. `make check` is the README's test command.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: install check test lint demo paper replay-speed clean

$(BIN)/rtp-battery: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# torch first, pinned: 2.13.0 is the CPU wheel on disk (a loose pin pulls a CUDA build)
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $@

install: $(BIN)/rtp-battery

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

test: install
	$(BIN)/python -m pytest

check: lint test

demo: install
	$(BIN)/rtp-battery demo

paper: install
	$(BIN)/python benchmarks/paper_protocol.py

replay-speed: install
	$(BIN)/python benchmarks/replay_speed.py

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache .hypothesis
