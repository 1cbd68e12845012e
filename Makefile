# The two commands of the README: `make demo` and `make test`.
# Each creates the virtual environment .venv on first use.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench fuzz clean

# After the install, the extraction kernels are compiled ahead of time (no numba at
# start-up; docs/performance.md); without a C compiler that prints one line and numba's
# JIT is used.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/python -m toolwatch._aot build || true
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/toolwatch demo

test: $(STAMP)
	bash scripts/test.sh

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

fuzz: $(STAMP)
	nice -n 10 $(BIN)/python benchmarks/fuzz_readers.py --files 100000

clean:
	rm -rf $(VENV) build dist src/*.egg-info
