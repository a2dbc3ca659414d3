# One entry point for humans and CI. `make check` is the README's test command.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: install check test lint demo paper agents ablations train-speed default-model replay-speed clean

$(BIN)/rtp-battery: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# torch first, pinned: 2.13.0 is the CPU wheel on disk (a loose pin pulls a CUDA build)
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[sim,dev]'
	touch $@

install: $(BIN)/rtp-battery

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports

test: install
	$(BIN)/python -m pytest

check: lint test

demo: install
	$(BIN)/rtp-battery demo

paper: install
	$(BIN)/python benchmarks/paper_protocol.py

agents: install
	$(BIN)/python benchmarks/agents.py --seeds 3 --realism

ablations: install
	$(BIN)/python benchmarks/ablations.py

train-speed: install
	$(BIN)/python benchmarks/train_speed.py

# The bundled model: the day-ahead agent (profile da) of the real-time group of
# benchmarks/agents.py — trained on PJM-RTO real-time 2016 Jan–Aug, checkpoint chosen on Sep–Oct.
DATA ?= $(or $(RTP_BATTERY_DATA_DIR),../shared/data)/comed
default-model: install
	rm -rf models/default
	$(BIN)/rtp-battery train --profile da --seed 0 \
		--prices $(DATA)/pjm_rto_rt_hourly_2016.csv \
		--day-ahead $(DATA)/pjm_rto_dayahead_hourly_2016.csv \
		--validate-from 2016-09-01T05:00 --validate-until 2016-11-01T05:00 \
		--out models/default

replay-speed: install
	$(BIN)/python benchmarks/replay_speed.py

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache .hypothesis
