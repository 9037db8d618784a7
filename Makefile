# Set-up and the main jobs. `make demo` and `make test` work on a fresh clone.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO_OUT ?= demo_out
# The bounds-checked tier compiles the kernels anew, into a cache of its own: numba's cache
# key does not hold NUMBA_BOUNDSCHECK, so the package's cache would give unchecked code.
BOUNDSCHECK_CACHE := $(abspath $(VENV))/numba-boundscheck

.PHONY: demo test test-fast test-bounds lint typecheck bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/auv-marl reproduce --out $(DEMO_OUT) --overwrite

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q
	$(MAKE) --no-print-directory test-bounds

# The kernel tests (marked `kernels`) with numba's bounds checks: an index past an array's
# end raises IndexError there instead of corrupting memory (tests/test_kernel_bounds.py).
test-bounds: $(STAMP)
	NUMBA_BOUNDSCHECK=1 NUMBA_CACHE_DIR=$(BOUNDSCHECK_CACHE) $(BIN)/python -m pytest -q -m kernels

# A quick tier for development: the kernel tests alone, unchecked.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m kernels -x

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/step_throughput.py
	$(BIN)/python benchmarks/shield_speed.py
	$(BIN)/python benchmarks/training_throughput.py

clean:
	rm -rf $(VENV) $(DEMO_OUT) .pytest_cache .mypy_cache .ruff_cache
