# Two commands on a fresh machine: `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench results clean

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

clean:
	rm -rf runs .pytest_cache .mypy_cache .ruff_cache
