# The two commands of the README: `make demo` (the main job) and `make test`. Both create the
# virtual environment and install what is missing first.
VENV ?= .venv
PY := $(VENV)/bin/python
# The CPU build already on the project's machines; elsewhere `make TORCH=torch ...` takes any build.
TORCH ?= torch==2.13.0
export MUJOCO_GL ?= egl
export RAY_AUTH_MODE ?= token

.PHONY: install test lint demo clean-venv

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install -q "$(TORCH)"
	$(PY) -m pip install -q -e '.[dev]'
	touch $@

install: $(VENV)/.installed

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: lint
	$(VENV)/bin/pytest

demo: install
	$(VENV)/bin/dexray quickstart

clean-venv:
	rm -rf $(VENV)
