# sipctl: make demo | make test | make derive [MODEL=name] | make bench | make lint
#
# PYTHON: the newest of python3.14 ... python3.11 on the PATH, else python3 if it is >= 3.11;
# `make demo PYTHON=/path/to/python` chooses. An existing .venv is kept as it is
# (`make clean` removes it).
PYTHON ?= $(shell for p in python3.14 python3.13 python3.12 python3.11 python3; do \
            command -v $$p >/dev/null 2>&1 && $$p -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
            2>/dev/null && { echo $$p; exit 0; }; done)
VENV   := .venv
PY     := $(VENV)/bin/python
# -qq: pip says nothing but errors (the project's own lines stay readable; a failed install
# still stops make with pip's error). pip byte-compiles what it installs (20 s of the set-up
# here): with PYTHONDONTWRITEBYTECODE set, as on CI machines, Python would otherwise compile
# SymPy, NumPy and CasADi from source in every process of the test suite (225 s of CPU
# instead of 145 s for `make test`, measured).
PIP    := $(PY) -m pip install -qq -c constraints.txt
RUNTIME_STAMP := $(VENV)/.installed-runtime
TEST_STAMP    := $(VENV)/.installed-test

.PHONY: venv derive test demo bench lint clean

venv: $(TEST_STAMP)

$(PY):
	@test -n "$(PYTHON)" || { echo "sipctl: no Python >= 3.11 on the PATH; run make with PYTHON=/path/to/python3.11 or newer" >&2; exit 2; }
	@echo "sipctl: creating $(VENV) with $(PYTHON) ($$($(PYTHON) -c 'import platform; print("Python", platform.python_version())'))"
	@$(PYTHON) -m venv $(VENV)

# What `make demo` and `make bench` need: sipctl and its runtime dependencies.
$(RUNTIME_STAMP): pyproject.toml constraints.txt | $(PY)
	@echo "sipctl: installing sipctl (editable) and its runtime dependencies into $(VENV)"
	@$(PIP) -e .
	@touch $@

# What `make test`, `make derive` and `make lint` need: the runtime and the test extras.
$(TEST_STAMP): pyproject.toml constraints.txt | $(PY)
	@echo "sipctl: installing sipctl (editable) with the test extras (SymPy, pytest, ruff, ...) into $(VENV)"
	@$(PIP) -e '.[test]'
	@touch $@ $(RUNTIME_STAMP)

# MODEL=name: one member of the family (issue 21) into generated/<name>/ (python -m derive --model name)
MODEL ?=
derive: $(TEST_STAMP)
	$(PY) -m derive $(if $(MODEL),--model $(MODEL))

# pytest-xdist, one worker per core (TEST_WORKERS=0: one process); --dist loadgroup keeps the
# tests of one xdist_group (an expensive shared fixture) on one worker. tests/conftest.py
# compiles the generated C once, before the workers start.
TEST_WORKERS ?= auto
test: $(TEST_STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

demo: $(RUNTIME_STAMP)
	$(VENV)/bin/sipctl reproduce --out results

bench: $(RUNTIME_STAMP)
	$(PY) -m benchmarks
	$(PY) -m benchmarks.laws
	$(PY) -m benchmarks.nmpc
	$(PY) -m benchmarks.early_stop
	$(PY) -m benchmarks.family

lint: $(TEST_STAMP)
	$(VENV)/bin/ruff check derive sipctl tests benchmarks

clean:
	rm -rf $(VENV) results
