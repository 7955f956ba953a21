# The two Quick start commands: `make demo` and `make test`. Each bootstraps .venv if missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint types unit bench clean

$(STAMP): requirements.txt requirements-dev.txt setup.py package.xml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements-dev.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $@

demo: $(STAMP)
	$(BIN)/python -m dc_servo_friction.cli.main simulate --compare none,inverse_model --out out/demo-offline

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check dc_servo_friction test benchmarks

types: $(STAMP)
	$(BIN)/mypy

unit: $(STAMP)
	$(BIN)/pytest

test: lint types unit

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) build install log out .mypy_cache .ruff_cache .pytest_cache
