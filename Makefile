# Two commands on a fresh machine: `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# Exact versions of everything installed into .venv (see `make lock`).
LOCK   := constraints.txt

.PHONY: demo test lint bench results clean compose protocol lock lock-check

# .venv is rebuilt from scratch whenever pyproject.toml or the lock changes, so it holds the
# lock's packages and nothing else. pip, setuptools and wheel come first, at their pins, and
# build the package (no build isolation: the build backend is the pinned one too).
$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv --clear $(VENV)
	$(BIN)/python -m pip install -q -c $(LOCK) --upgrade pip setuptools wheel
	$(BIN)/python -m pip install -q -c $(LOCK) --no-build-isolation -e ".[dev]"
	touch $(STAMP)

# Re-resolve the lock after changing pyproject.toml's requirements: pins that still fit are
# kept. `make lock UPGRADE=all` takes the newest versions the ranges allow, `UPGRADE="numpy
# msgspec"` only those (name the packages a release pins exactly too: mujoco needs mujoco-core,
# mujoco-studio and mujoco-studio-wasm). Then measure again (make bench, make results).
lock:
	$(PYTHON) .ci/lock.py write $(if $(UPGRADE),--upgrade $(UPGRADE))

# CI: pyproject.toml's requirements are all pinned in the lock, .venv is the lock exactly, and
# the benchmark pages name the pinned versions. No network.
lock-check: $(STAMP)
	$(BIN)/python .ci/lock.py check

# Learning that shows (scenarios/husky-demo.toml), with the same run's IAE at its initial gains
# held fixed beside it; scenarios/husky.toml is the paper's run.
demo: $(STAMP)
	$(BIN)/dqpid run scenarios/husky-demo.toml --out runs/husky-demo --against fixed-initial
	$(BIN)/dqpid report runs/husky-demo

test: $(STAMP)
	$(BIN)/pytest

lint: $(STAMP)
	$(BIN)/ruff check dqpid schemas services tests examples
	cd "$$(.ci/typecheck-tree.sh)" && $(CURDIR)/$(BIN)/mypy --config-file $(CURDIR)/pyproject.toml -p dqpid

# Side-by-side performance figures and the targets beside them (about two minutes; run it on an
# otherwise idle machine). CI runs `dqpid bench --quick` through the test suite instead.
BENCH_OUT ?= docs/benchmarks
bench: $(STAMP)
	$(BIN)/dqpid bench --json $(BENCH_OUT).json --markdown $(BENCH_OUT).md

# docker-compose.yml is generated from the scenarios (tests check it is current).
compose: $(STAMP)
	$(BIN)/python -m dqpid.services.supervisor.compose scenarios > docker-compose.yml

# docs/plant-protocol.md and docs/schemas/*.json are generated from the topic table and the
# wire Structs (tests check they are current).
protocol: $(STAMP)
	$(BIN)/python -m dqpid.plant_protocol docs

# `make results DASK=tcp://HOST:8786` runs its runs on that Dask scheduler (DASK=local: a
# LocalCluster here); the figures are the same.
results: $(STAMP)
	$(BIN)/python -m dqpid.analysis.results_doc --seeds 10 --out docs/results.md \
		$(if $(DASK),--dask $(DASK))

clean:
	rm -rf runs .pytest_cache .mypy_cache .ruff_cache
