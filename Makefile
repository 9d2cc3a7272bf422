# The README's two commands. Both create the virtual environment on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

## demo: the main job on the bundled defaults; writes out/report/index.html
demo: $(STAMP)
	$(BIN)/evertcal demo --out out/report

## test: ruff lint and format checks, then the whole test suite (slow tests included), on
## every CPU (pytest-xdist; tests/conftest.py keeps each file's tests on one worker)
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -n auto --dist loadgroup --durations=20

## bench: every benchmark, ratios against baselines measured in the same run
bench: $(STAMP)
	$(BIN)/evertcal bench forward --out out/bench
	$(BIN)/evertcal bench sweep --out out/bench

clean:
	rm -rf out build *.egg-info
