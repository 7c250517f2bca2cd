# Two entry points: `make train` (the main job) and `make test` (the whole suite).
# Both create or reuse the virtual environment at $(VENV), installed from the lock files:
# every package at the exact version and hash that the figures in docs/ name. `make lock`
# updates them (the newest releases inside pyproject.toml's ranges).
VENV   ?= .venv
PY     := $(VENV)/bin/python
LOCK       := requirements.lock
TORCH_LOCK := requirements-torch.lock
# The CPU build of torch comes from $(TORCH_LOCK). A CUDA user names another build, e.g.
#   make train TORCH=torch==2.13.0 TORCH_FLAGS="--index-url <a CUDA wheel index>"
TORCH       ?=
TORCH_FLAGS ?=
# The torch release that `make lock` locks (its CPU build where the index has one).
TORCH_VERSION := 2.13.0
PIP_VERSION   := 26.3.1
PIP_TOOLS     := pip-tools==7.7.0
LOCK_VENV     := .venv-lock
PYTEST_ARGS ?=
# Test workers (pytest-xdist): "auto" is one per core.
PYTEST_WORKERS ?= auto
TRAIN_ARGS  ?=

STAMP := $(VENV)/.installed

.PHONY: train demo test bench bench-inner lint lock clean-venv

$(STAMP): pyproject.toml $(LOCK) $(TORCH_LOCK)
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q "pip==$(PIP_VERSION)"
ifeq ($(strip $(TORCH)),)
	$(PY) -m pip install -q --require-hashes --no-deps -r $(TORCH_LOCK)
else
	$(PY) -m pip install -q $(TORCH_FLAGS) "$(TORCH)"
endif
	$(PY) -m pip install -q --require-hashes --no-deps -r $(LOCK)
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	$(PY) -m pip check
	touch $(STAMP)

# The lock files, anew: pip-compile (pip-tools, in a venv of its own) resolves pyproject.toml
# with every extra and the build requirements to exact versions with their hashes; torch is
# locked apart so that a CUDA build can replace it.
lock:
	test -x $(LOCK_VENV)/bin/pip-compile || { python3 -m venv $(LOCK_VENV) && \
	  $(LOCK_VENV)/bin/pip install -q "pip==$(PIP_VERSION)" "$(PIP_TOOLS)"; }
	rm -rf $(LOCK_VENV)/torch && mkdir -p $(LOCK_VENV)/torch
	echo "torch==$(TORCH_VERSION)" > $(LOCK_VENV)/torch.txt
	$(LOCK_VENV)/bin/pip-compile -q --upgrade --generate-hashes --all-extras --all-build-deps \
	  --strip-extras --unsafe-package torch --no-emit-index-url --no-emit-find-links \
	  --constraint $(LOCK_VENV)/torch.txt -o $(LOCK) pyproject.toml
	$(LOCK_VENV)/bin/pip download -q --no-deps -d $(LOCK_VENV)/torch "torch==$(TORCH_VERSION)"
	cd $(LOCK_VENV)/torch && f=$$(ls torch-*.whl) && v=$${f#torch-} && v=$${v%%-*} && \
	  { echo "# torch, locked apart from $(LOCK) (make lock); TORCH= installs another build"; \
	    echo "torch==$$v \\"; echo "    $$(../bin/pip hash $$f | tail -1)"; } > ../../$(TORCH_LOCK)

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
	$(PY) scripts/bench_inner.py

lint: $(STAMP)
	$(VENV)/bin/ruff check bilevel_torchrl scripts tests
	$(VENV)/bin/lint-imports

clean-venv:
	rm -rf $(VENV)
