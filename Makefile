# Two entry points for a fresh machine (see README.md):
#   make run   - create .venv if missing, install, run the main job on the built-in default scene
#   make test  - create .venv if missing, install with test extras and plugins, run the test suite
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
PLUGINS := $(wildcard plugins/*/pyproject.toml)
STAMP := $(VENV)/.dofnerf-installed

.PHONY: run test tables bench clean-venv

$(STAMP): pyproject.toml $(PLUGINS)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip >/dev/null 2>&1 || true
	$(PIP) install -q -e ".[test,launchers,search]"
	@for p in $(dir $(PLUGINS)); do echo "installing plugin $$p"; $(PIP) install -q --no-deps -e $$p || exit 1; done
	@touch $(STAMP)

run: $(STAMP)
	$(PY) -m dofnerf.cli.main_job

test: $(STAMP)
	$(PY) -m pytest -q -n auto --dist worksteal tests $(wildcard plugins/*/tests)

tables: $(STAMP)
	$(PY) -m dofnerf.cli.tables

bench: $(STAMP)
	$(PY) -m benchmarks.scatter

clean-venv:
	rm -rf $(VENV)
