# forkfleet: `make demo` runs the demo, `make test` runs lint, type checks and tests.
# Both create .venv with the project and its dev tools on first use (needs only Python >= 3.11).

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.forkfleet-installed
DEMO_OUT ?= demo-out

.PHONY: demo test lint typecheck pytest bench paper clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "forkfleet needs Python >= 3.11")'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/forkfleet demo --out $(DEMO_OUT)

test: lint typecheck pytest

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

pytest: $(STAMP)
	$(BIN)/pytest

bench: $(STAMP)
	$(BIN)/forkfleet bench all

paper: $(STAMP)
	$(BIN)/forkfleet paper --out paper-out

clean:
	rm -rf $(VENV) $(DEMO_OUT) bench-results .mypy_cache .ruff_cache .pytest_cache
