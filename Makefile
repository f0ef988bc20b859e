# scenebench: every user-facing verb. Each target installs what it needs first.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
TORCH ?= torch==2.13.0
PROFILE ?= quick
DATA ?= synthetic
SCANNET_ROOT ?=
SEEDS ?=
EXTRA_ROWS ?=
DRYRUN ?=
DEVICES ?=
JOBS ?= 2
LAUNCHER ?= local
SLURM_ARGS ?=
UNTIL ?=
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
RUN_ARGS = --profile $(PROFILE) --data $(DATA) $(if $(SCANNET_ROOT),--scannet-root $(SCANNET_ROOT)) \
           $(if $(SEEDS),--seeds $(SEEDS)) $(if $(DEVICES),--devices $(DEVICES)) \
           $(if $(EXTRA_ROWS),--extra-rows $(EXTRA_ROWS)) $(if $(DRYRUN),--dry-run)
LAUNCH_ARGS = $(if $(filter slurm,$(LAUNCHER)),--launcher slurm $(SLURM_ARGS)) $(if $(UNTIL),--until $(UNTIL))
# A dry run measures each row's cost: one runner, so no two rows share the cores.
JOBS_ARG = $(if $(DRYRUN),,$(if $(filter-out 1,$(JOBS)),--jobs $(JOBS)))

.PHONY: help install test test-fast data import server table1 table1-by-scan convergence table2 sparsity-curve crop-curve class-removal class-histograms-128 figures \
        reproduce compare all-results bench ui lint clean

help:  ## list every target
	@grep -E '^[a-zA-Z0-9_-]+:.*## ' $(MAKEFILE_LIST) | sed -E 's/:.*## /\t/' | awk -F'\t' '{printf "  make %-16s %s\n", $$1, $$2}'
	@echo "  variables: PROFILE=smoke|quick|paper (default quick) DATA=synthetic|scannet SCANNET_ROOT=... SEEDS=0,1,2 DEVICES=1 JOBS=2 (runners side by side) EXTRA_ROWS=my_rows.yaml DRYRUN=1 LAUNCHER=local|slurm SLURM_ARGS=\"--partition gpu --gpus 1\" UNTIL=HH:MM (start no run that would end later) TORCH=torch==2.13.0"

install: $(STAMP)  ## create .venv with torch (TORCH=..., default the CPU wheel), the package and the system library open3d needs

$(STAMP): pyproject.toml
	@bash .ci/ensure-libusb.sh
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@# TORCH is pip arguments (a requirement and its options, e.g. --index-url): not one quoted word
	$(PY) -m pip install -q $(TORCH)
	@# uv installs the rest in about half the time pip takes (the same versions); pip where uv cannot be had.
	@# Bytecode is compiled at install: with PYTHONDONTWRITEBYTECODE set, every process would compile it again.
	($(PY) -m pip install -q "uv>=0.4" && $(VENV)/bin/uv pip install -q --compile-bytecode --python $(PY) -e ".[dev]") \
	  || $(PY) -m pip install -q -e ".[dev]"
	@touch $(STAMP)

# Three workers on two cores: with two, the suite kept the cores only half busy (it waits on
# subprocesses, servers and polls), and a third worker took make test from 23 to 16 minutes.
TEST_WORKERS ?= 3

test: install  ## run the test suite (fast tests and the slow smoke-profile end-to-end tests)
	@bash .ci/ensure-test-system.sh
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder --durations=25

test-fast: install  ## the suite without the slow end-to-end tests (minutes)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder -m "not slow"

data: install  ## write the embedded synthetic ScanNet-format dataset and its cache for PROFILE
	$(VENV)/bin/scenebench data $(RUN_ARGS)

table1: install  ## Table 1 on the held-out test rooms (trained room-disjoint), findings, learning curves (DRYRUN=1: a few batches per row and the projected cost)
	$(VENV)/bin/scenebench run table1 $(RUN_ARGS) $(LAUNCH_ARGS) $(JOBS_ARG)
	$(VENV)/bin/scenebench report table1 $(RUN_ARGS)

table1-by-scan: install  ## Table 1 under the paper's by-scan protocol (all 12 rows), then Table 1's report with both protocols' findings
	$(VENV)/bin/scenebench run table1-by-scan $(RUN_ARGS) $(LAUNCH_ARGS) $(JOBS_ARG)
	$(VENV)/bin/scenebench report table1 $(RUN_ARGS)

convergence: install  ## the doubling test: every trained Table 1 row at twice its epochs (seed 0; both seeds where its seeds spread by more than 1 pp), then Table 1's report with doubling_gain and converged
	$(VENV)/bin/scenebench run convergence $(RUN_ARGS) $(LAUNCH_ARGS) $(JOBS_ARG)
	$(VENV)/bin/scenebench report convergence $(RUN_ARGS)

table2: install  ## Table 2: per-class recall and IoU of the best model
	$(VENV)/bin/scenebench run table2 $(RUN_ARGS) $(LAUNCH_ARGS) $(JOBS_ARG)
	$(VENV)/bin/scenebench report table2 $(RUN_ARGS)

sparsity-curve: install  ## accuracy vs number of input points (PointNet++, ResNet14)
	$(VENV)/bin/scenebench run sparsity-curve $(RUN_ARGS) $(LAUNCH_ARGS) $(JOBS_ARG)
	$(VENV)/bin/scenebench report sparsity-curve $(RUN_ARGS)

crop-curve: install  ## accuracy vs crop ratio of the evaluation scenes
	$(VENV)/bin/scenebench run crop-curve $(RUN_ARGS) $(LAUNCH_ARGS) $(JOBS_ARG)
	$(VENV)/bin/scenebench report crop-curve $(RUN_ARGS)

class-removal: install  ## change of recall when one object class is removed
	$(VENV)/bin/scenebench run class-removal $(RUN_ARGS) $(LAUNCH_ARGS) $(JOBS_ARG)
	$(VENV)/bin/scenebench report class-removal $(RUN_ARGS)

class-histograms-128: install  ## geometry or semantics: oracle vs predicted class histograms of 128 points
	$(VENV)/bin/scenebench run class-histograms-128 $(RUN_ARGS) $(LAUNCH_ARGS) $(JOBS_ARG)
	$(VENV)/bin/scenebench report class-histograms-128 $(RUN_ARGS)

figures: install  ## the paper's figures (confusion matrix, hard samples, distributions, examples)
	$(VENV)/bin/scenebench run figures $(RUN_ARGS) $(LAUNCH_ARGS) $(JOBS_ARG)
	$(VENV)/bin/scenebench report figures $(RUN_ARGS)

reproduce: install  ## retrain one committed row from a fresh store, compare its predictions with results/ byte for byte (ROW=resnet14_xyz SEED=0 [EXPERIMENT=table1] [PROFILE=quick])
	@test -n "$(ROW)" || { echo "make reproduce: set ROW= (a row of results/$(PROFILE)/table1.csv) and SEED=" >&2; exit 2; }
	$(VENV)/bin/scenebench reproduce $(ROW) --seed $(or $(SEED),0) --profile $(PROFILE) --experiment $(or $(EXPERIMENT),table1) --jobs $(JOBS)

compare: install  ## two Table 1 rows against each other: d with its seed-aware interval, P(a > b), the verdict and the seeds a difference needs (A=pointnet2_xyz B=resnet14_xyz [PROTOCOL=rooms|by_scan] [PROFILE=quick])
	@test -n "$(A)" -a -n "$(B)" || { echo "make compare: set A= and B= (rows of results/$(PROFILE)/table1.csv)" >&2; exit 2; }
	$(VENV)/bin/scenebench compare $(A) $(B) --profile $(PROFILE) --protocol $(or $(PROTOCOL),rooms) \
	  $(if $(EXTRA_ROWS),--extra-rows $(EXTRA_ROWS))

all-results: table1 table1-by-scan convergence table2 sparsity-curve crop-curve class-removal class-histograms-128 figures  ## every table and figure

bench: install  ## performance benchmarks -> results/bench/ (the first run makes ocnn's scratch venv; BENCH_ARGS="--sections compile --out results/bench/compile": one section)
	$(PY) -m perf.bench $(BENCH_ARGS)

import: install  ## load the committed run records (results/PROFILE/records/) into the store: the reports and `make ui` then need no training
	$(VENV)/bin/scenebench import --profile $(PROFILE)

server: install  ## a team's MLflow server on PostgreSQL (SERVER_DIR=server, PORT=5000, 127.0.0.1; runners: MLFLOW_TRACKING_URI=http://127.0.0.1:5000)
	$(VENV)/bin/scenebench server --dir $${SERVER_DIR:-server} --port $${PORT:-5000} --pg-port $${PG_PORT:-5433}

ui: install  ## MLflow UI for the store (127.0.0.1 only); prints each experiment's runs-table link first
	@MLFLOW_TRACKING_URI=$${MLFLOW_TRACKING_URI:-sqlite:///mlflow.db} $(VENV)/bin/scenebench links --url http://127.0.0.1:$${PORT:-5000}
	$(VENV)/bin/mlflow ui --host 127.0.0.1 --port $${PORT:-5000} \
	  --backend-store-uri $${MLFLOW_TRACKING_URI:-sqlite:///mlflow.db}

lint: install  ## ruff
	$(VENV)/bin/ruff check benchmark models datamodules perf tests

clean:  ## remove the virtual environment and caches (keeps mlflow.db and results/)
	rm -rf $(VENV) .pytest_cache
