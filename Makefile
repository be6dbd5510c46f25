# Quickstart: `make demo` (sets up .venv on first use, runs the quickstart) and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.ttczoo-installed
# The torch/torchvision builds served from this machine's disk (see DEVELOPERS.md).
TORCH_PINS ?= torch==2.14.1 torchvision==0.29.1

export WANDB_MODE ?= offline
export WANDB_SILENT ?= true

.PHONY: demo test lint setup clean-runs

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --no-cache-dir --upgrade pip
	$(PY) -m pip install --quiet --no-cache-dir $(TORCH_PINS)
	$(PY) -m pip install --quiet --no-cache-dir -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m ttczoo fit --config configs/quickstart.yaml --test_after_fit true

test: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check ttczoo tests benchmarks

clean-runs:
	rm -rf runs
