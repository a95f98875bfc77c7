# `make demo` and `make test` are the whole set-up on a fresh machine: they create .venv and
# install what drystack needs (Debian packages included) the first time, then run.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.drystack-installed
DEMO_OUT ?= out/demo
DEMO_SEED ?= 2
DEMO_WORKERS ?= 2

.PHONY: setup demo test test-all lint bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt scripts/system-deps.sh scripts/vendor-three.sh
	./scripts/system-deps.sh
	./scripts/vendor-three.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e '.[dev,perception,ray,compas,rerun]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/drystack wall --generate shale:24 --seed $(DEMO_SEED) --workers $(DEMO_WORKERS) --out $(DEMO_OUT)
	$(BIN)/drystack verify $(DEMO_OUT)/plan.json
	$(BIN)/drystack view $(DEMO_OUT)/plan.json --out $(DEMO_OUT)/wall.html
	@echo "shake test (reported; its failure does not fail the demo):"
	-@$(BIN)/drystack verify $(DEMO_OUT)/plan.json --shake-mm 2 --shake-hz 2 | tail -1


test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

test-all: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/feasible.py

clean:
	rm -rf $(VENV) out build dist src/*.egg-info
