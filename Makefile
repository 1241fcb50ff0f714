# Two commands a newcomer needs: `make demo` (the main job on a built-in default) and `make test`.
# Each creates its own virtual environment in .venv on first use.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint install clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# CPU build of torch first: a bare torch requirement would pull a multi-GB CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev]"
	# imitation pins SB3 2.2 / gymnasium 0.29, so it is never a dependency: interop tests use it --no-deps.
	$(PY) -m pip install -q --no-deps imitation
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	# a short comparison of PPO, GAIL, IADRL, RIRL (paper settings) and RIRL (tuned) on the small store;
	# prints the table and figure paths
	$(VENV)/bin/rirl compare --env RFIDStoreSmall-v0 --algos ppo gail iadrl rirl rirl_tuned --seeds 2 --timesteps 32768 \
		--eval-episodes 30 --out runs/demo

test: $(STAMP)
	$(PY) -m pytest -q -n 2

lint: $(STAMP)
	$(VENV)/bin/ruff check sb3_rirl tests benchmarks examples
	$(VENV)/bin/ruff format --check sb3_rirl tests benchmarks examples
	$(PY) -m mypy sb3_rirl

clean:
	rm -rf $(VENV)
