# Two entry points for a fresh machine: `make run` and `make test`.
# Both create (or refresh, when pyproject.toml changes) the local virtualenv.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test test-realtime lint bench mutation validate docs clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/mmlab validate --out out/validation
	$(VENV)/bin/mmlab serve

# the suite on TEST_WORKERS processes (pytest-xdist), whole files to a worker: a module's fixtures (a server,
# the emulators' child process) are built once; the numba kernel is compiled once, before the workers start
TEST_WORKERS ?= 2

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

test-realtime: $(STAMP)
	$(PY) -m pytest -q -m realtime

# planted bugs in sim/metrics.py, robot/model, sim/kernel, sim/build.py, app/api (auth, freeze), app/lab/budget.py,
# the identification's regressor, each run against its tests (a few minutes)
mutation: $(STAMP)
	$(PY) bench/mutation_check.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .

validate: $(STAMP)
	$(VENV)/bin/mmlab validate

bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench]'
	$(VENV)/bin/mmlab bench

# the documentation site from docs/ (mkdocs.yml): site/index.html, offline, every warning an error
docs: $(STAMP)
	$(VENV)/bin/mkdocs build --strict

clean:
	rm -rf $(VENV) build site *.egg-info
