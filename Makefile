# Two commands a newcomer needs: `make demo` (the main job on a built-in default) and `make test`.
# Each creates its own virtual environment in .venv on first use.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo demo-train test lint install clean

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
	# the shipped agents (trained-agents/, each with its provenance.json) side by side on the small store:
	# a compact table, Fig 8 and GIFs of RIRL and of the expert, in runs/demo (no training)
	$(VENV)/bin/rirl demo --env RFIDStoreSmall-v0 --episodes 30 --out runs/demo

demo-train: $(STAMP)
	# a short training comparison of PPO, GAIL, IADRL, RIRL (paper settings) and RIRL (tuned) on the small
	# store (32k steps: far too short to learn the task, see docs/results.md for the real budgets)
	$(VENV)/bin/rirl compare --env RFIDStoreSmall-v0 --algos ppo gail iadrl rirl rirl_tuned --seeds 2 --timesteps 32768 \
		--eval-episodes 30 --out runs/demo-train

test: $(STAMP)
	$(PY) -m pytest -q -n 2

lint: $(STAMP)
	$(VENV)/bin/ruff check sb3_rirl tests benchmarks examples tools
	$(VENV)/bin/ruff format --check sb3_rirl tests benchmarks examples tools
	$(PY) -m mypy sb3_rirl

clean:
	rm -rf $(VENV)
