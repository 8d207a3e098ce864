# Two commands on a fresh machine with Python 3.11 and make: `make demo`, `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-unit bench install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Reinstall only when the project metadata changed (editable install: code changes need none).
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/epsrig demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports --no-cache
	$(BIN)/python -m pytest -n 2 --dist worksteal  # both tiers, two workers (pytest-xdist); simulated logs are shared

# The fast tier alone: no procedure on the simulated rig (tests/unit; the rest is tests/sim).
test-unit: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist worksteal tests/unit

bench: $(STAMP)
	$(BIN)/python -m benchmarks --write-docs

clean:
	rm -rf $(VENV)
