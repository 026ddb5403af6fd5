# oscar_kit: `make demo` and `make test` work on a fresh machine with Python 3.11 and pip.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint typecheck pytest bench constraints clean

# constraints.txt pins every installed distribution to the versions the shipped numbers were
# measured with (another numpy, cma, pin, fcl or numba can change a run's numbers).
$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[dev,bench,ray,planner]"
	touch $(STAMP)

# Re-pin to what is installed now (after a deliberate upgrade; re-measure the pinned numbers).
constraints: $(STAMP)
	{ sed -n '1,2p' constraints.txt; $(BIN)/python -m pip freeze --exclude-editable; } > constraints.tmp
	mv constraints.tmp constraints.txt

demo: $(STAMP)
	$(BIN)/oscar-kit demo

lint: $(STAMP)
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .

typecheck: $(STAMP)
	$(BIN)/mypy

pytest: $(STAMP)
	$(BIN)/python -m pytest -q

test: lint typecheck pytest

bench: $(STAMP)
	$(BIN)/oscar-kit bench

clean:
	rm -rf $(VENV) build dist .pytest_cache .mypy_cache .ruff_cache
