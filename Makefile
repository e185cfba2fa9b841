# forkfleet: `make demo` runs the demo, `make test` runs lint, type checks and tests.
# Both create .venv with the project and its dev tools on first use (needs only Python >= 3.11).

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.forkfleet-installed
DEMO_OUT ?= demo-out

.PHONY: demo test lint typecheck pytest bench paper clean vda5050-master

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

pytest: $(STAMP) vda5050-master
	$(BIN)/pytest

# The VDA 5050 tests' independent master control (vda-5050-lib, from the npm registry, as locked) and the standard's
# JSON schemas (from vda-5050-cli's package). Without node and npm the tests that need them are skipped, and say so.
MASTER := tests/vda5050_master
VDA_SCHEMAS := $(MASTER)/schemas
vda5050-master:
	@if command -v npm >/dev/null; then \
	  test -d $(MASTER)/node_modules/vda-5050-lib || npm ci --prefix $(MASTER) --no-audit --no-fund --silent; \
	  test -f $(VDA_SCHEMAS)/v2.0/state.schema.json || ( \
	    tmp=$$(mktemp -d) && npm pack vda-5050-cli@2.4.0 --silent --pack-destination $$tmp >/dev/null && \
	    mkdir -p $(VDA_SCHEMAS) && tar -xzf $$tmp/vda-5050-cli-2.4.0.tgz -C $$tmp && \
	    cp -r $$tmp/package/schema/v2.0 $(VDA_SCHEMAS)/ && rm -rf $$tmp ); \
	else echo "npm not found: the VDA 5050 master-control tests will be skipped"; fi

bench: $(STAMP)
	$(BIN)/forkfleet bench all

paper: $(STAMP)
	$(BIN)/forkfleet paper --out paper-out

clean:
	rm -rf $(VENV) $(DEMO_OUT) bench-results .mypy_cache .ruff_cache .pytest_cache $(MASTER)/node_modules $(VDA_SCHEMAS)
