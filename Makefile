# Two entry points: `make train` (the main job) and `make test` (the whole suite).
# Both create or reuse the virtual environment at $(VENV).
VENV   ?= .venv
PY     := $(VENV)/bin/python
# The CPU build of torch by default. A CUDA user overrides both, for example
#   make train TORCH=torch==2.13.0 TORCH_FLAGS="--index-url <a CUDA wheel index>"
TORCH       ?= torch==2.13.0
TORCH_FLAGS ?=
PYTEST_ARGS ?=
# Test workers (pytest-xdist): "auto" is one per core.
PYTEST_WORKERS ?= auto
TRAIN_ARGS  ?=

STAMP := $(VENV)/.installed

.PHONY: train demo test bench bench-inner lint clean-venv

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(TORCH_FLAGS) "$(TORCH)"
	$(PY) -m pip install -q -e ".[dev,ray]"
	touch $(STAMP)

train: $(STAMP)
	$(PY) scripts/train_bilevel.py $(TRAIN_ARGS)

demo: $(STAMP)
	$(PY) scripts/bilevel_vi.py

test: $(STAMP)
	$(PY) -m pytest -q -n $(PYTEST_WORKERS) $(PYTEST_ARGS)

bench: $(STAMP)
	$(PY) scripts/bench_tabular.py
	$(PY) scripts/bench_envs.py

bench-inner: $(STAMP)
	$(PY) -m pip install -q -e ".[bench]"
	$(PY) scripts/bench_inner.py

lint: $(STAMP)
	$(VENV)/bin/ruff check bilevel_torchrl scripts tests
	$(VENV)/bin/lint-imports

clean-venv:
	rm -rf $(VENV)
