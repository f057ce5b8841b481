# Two commands on a fresh machine: `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench results clean compose

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/dqpid run scenarios/husky.toml --out runs/husky
	$(BIN)/dqpid report runs/husky

test: $(STAMP)
	$(BIN)/pytest

lint: $(STAMP)
	$(BIN)/ruff check dqpid schemas services tests
	cd "$$(.ci/typecheck-tree.sh)" && $(CURDIR)/$(BIN)/mypy --config-file $(CURDIR)/pyproject.toml -p dqpid

# Side-by-side performance figures and the targets beside them (about two minutes; run it on an
# otherwise idle machine). CI runs `dqpid bench --quick` through the test suite instead.
BENCH_OUT ?= docs/benchmarks
bench: $(STAMP)
	$(BIN)/dqpid bench --json $(BENCH_OUT).json --markdown $(BENCH_OUT).md

# docker-compose.yml is generated from the scenarios (tests check it is current).
compose: $(STAMP)
	$(BIN)/python -m dqpid.services.supervisor.compose scenarios > docker-compose.yml

results: $(STAMP)
	$(BIN)/python -m dqpid.analysis.results_doc --seeds 10 --out docs/results.md

clean:
	rm -rf runs .pytest_cache .mypy_cache .ruff_cache
