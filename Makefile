# One entry point for humans and CI. `make check` is the README's test command.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: install check test lint demo paper agents ablations train-speed default-model da5-fit-model hourly-model home-model hourly-home-model replay-speed clean

$(BIN)/rtp-battery: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# torch first, pinned: 2.13.0 is the CPU wheel on disk (a loose pin pulls a CUDA build)
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[sim,dev,powerwall]'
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

# The bundled model (models/default): the 5-minute da5-model agent — a DQN with no plan hint,
# trained on 60 days of prints the deviation model (fitted on ComEd's real prints of Jun 1–20
# 2024, with PJM's COMED day-ahead prices) simulates, checkpoint chosen on the real Jun 21–30;
# the bundle `choose_default` in benchmarks/model_agents.py picked (the highest validation
# profit, a rule fixed before any test score). July stays the test period. Its predecessor,
# the da5-fit agent, is models/da5-fit (make da5-fit-model).
DATA ?= $(or $(RTP_BATTERY_DATA_DIR),../shared/data)/comed
BUILD ?= build/default-model
default-model: install
	rm -rf models/default $(BUILD)
	$(BIN)/rtp-battery prices import --comed-raw $(DATA)/raw/comed_5minute_2024_may_jul.txt \
		--out $(BUILD)
	OPENBLAS_NUM_THREADS=1 $(BIN)/rtp-battery train --profile da5-model --seed 0 --steps 300000 \
		--simulated-days 60 --train-from 2024-06-01T05:00:00Z \
		--prices $(BUILD)/comed_5min_20240501_20240731.csv \
		--day-ahead $(DATA)/pjm_comed_dayahead_hourly_2024_jun_jul.csv \
		--validate-from 2024-06-21T05:00:00Z --validate-until 2024-07-01T05:00:00Z \
		--name default --out models/default

da5-fit-model: install
	rm -rf models/da5-fit $(BUILD)
	$(BIN)/rtp-battery prices import --comed-raw $(DATA)/raw/comed_5minute_2024_may_jul.txt \
		--out $(BUILD)
	$(BIN)/rtp-battery train --profile da5-fit --seed 0 --steps 300000 \
		--prices $(BUILD)/comed_5min_20240501_20240731.csv \
		--day-ahead $(DATA)/pjm_comed_dayahead_hourly_2024_jun_jul.csv \
		--validate-from 2024-06-21T05:00:00Z --validate-until 2024-07-01T05:00:00Z \
		--name da5-fit --out models/da5-fit

# the agent behind the meter: three seeds on the synthetic household, the best validation one
home-model: install
	OPENBLAS_NUM_THREADS=1 $(BIN)/python benchmarks/home_agents.py
	$(BIN)/python benchmarks/home_agents.py --promote models/da5-home

# The hourly home bundle (models/da-home) for `rtp-battery savings` on hourly prices: da5-home's
# rows at the hourly step on ComEd's hourly means of Jun 1–20 2024 with the synthetic household
# (hourly reads), checkpoint on Jun 21–30; scored out of sample on July 2024 and PJM-RTO 2016.
hourly-home-model: install
	rm -rf models/da-home $(BUILD)
	mkdir -p $(BUILD)
	$(BIN)/rtp-battery home synthesize --start 2024-05-20 --end 2024-07-31 --interval hour \
		--out $(BUILD)/household_hourly_2024.csv
	OPENBLAS_NUM_THREADS=1 $(BIN)/rtp-battery train --profile da-home --seed 0 \
		--steps 20000 --eval-every 1000 \
		--prices $(DATA)/comed_rt_hourly_2024_may_jul.csv \
		--day-ahead $(DATA)/pjm_comed_dayahead_hourly_2024_jun_jul.csv \
		--validate-from 2024-06-21T05:00:00Z --validate-until 2024-07-01T05:00:00Z \
		--load $(BUILD)/household_hourly_2024.csv --name da-home --out models/da-home

# The hourly bundle (models/da-hourly): the day-ahead agent (profile da) of the real-time group
# of benchmarks/agents.py — trained on PJM-RTO real-time 2016 Jan–Aug, checkpoint on Sep–Oct.
hourly-model: install
	rm -rf models/da-hourly
	$(BIN)/rtp-battery train --profile da --seed 0 \
		--prices $(DATA)/pjm_rto_rt_hourly_2016.csv \
		--day-ahead $(DATA)/pjm_rto_dayahead_hourly_2016.csv \
		--validate-from 2016-09-01T05:00:00Z --validate-until 2016-11-01T05:00:00Z \
		--name da-hourly --out models/da-hourly

replay-speed: install
	$(BIN)/python benchmarks/replay_speed.py

clean:
	rm -rf $(VENV) build .mypy_cache .ruff_cache .pytest_cache .hypothesis
