# Two commands on a fresh machine:  make demo  (whole job on sample data)  and  make test.
# The venv is created once and reused; `make setup` is idempotent.
PYTHON_312 := $(shell PYENV_VERSION=3.12.1 pyenv which python 2>/dev/null || command -v python3.12 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint bench clean

$(STAMP): pyproject.toml
	@$(PYTHON_312) -c 'import sys; assert sys.version_info >= (3, 12), f"Python >= 3.12 needed, found {sys.version.split()[0]} at {sys.executable}"'
	test -x $(PY) || $(PYTHON_312) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,ray,lerobot-train]'
	$(PY) -m pip install --quiet --no-deps 'projectaria-tools>=2.3,<3'  # ingest aria; see pyproject.toml
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(PY) -m activescale.demo

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports --no-cache
	$(VENV)/bin/mypy
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) bench/ingest_amp.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports --no-cache
	$(VENV)/bin/mypy

clean:
	rm -rf demo_output .pytest_cache
