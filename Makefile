# acoe — the two commands: `make demo` (install, then the main job) and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# A CPU build of torch where the machine has one on disk; a GPU user's installed torch is kept.
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.acoe-installed
DEMO_WORKERS ?= 2
DEMO_ARGS ?=
PYTEST_ARGS ?= --durations=20
# pytest-xdist processes (one torch thread each); 0 runs the tests in this process, one at a time
TEST_WORKERS ?= auto

.PHONY: install demo test lint bench clean

$(STAMP): pyproject.toml Makefile
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/python -m pip install -q "$(TORCH_SPEC)"
	$(BIN)/python -m pip install -q -e ".[test,ray]"
	@touch $(STAMP)

install: $(STAMP)

# The quick robustness benchmark: PPO, A2B-PPO, A3B-PPO on Hopper-v5 (300k steps, one seed;
# more with DEMO_ARGS="--seeds 3"), attacked by random, PGD, MAD and their worst; resumable.
demo: install
	$(BIN)/acoe bench quick --workers $(DEMO_WORKERS) $(DEMO_ARGS)

test: install lint
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist worksteal -v -o console_output_style=count $(PYTEST_ARGS)

# ruff (lint, and the format every file is kept in), then the type check of src/ (pyproject.toml)
lint: install
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/ruff format --check src tests benchmarks examples
	$(BIN)/mypy

bench: install
	$(BIN)/python benchmarks/train_overhead.py

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache
