# Every target sets up .venv itself: a fresh clone needs only python3.11 and make.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv demo test lint bench bench-quick clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test,dask,las,dicom]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/ellipca run sample_data/hand -o out/hand --plots --force
	$(BIN)/ellipca slice sample_data/cloud/torus_scan.csv -o out/cloud_slices --axis x --spacing 3 --force
	$(BIN)/ellipca run out/cloud_slices -o out/cloud --force

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check ellipca_cli tests bench
	$(BIN)/ruff format --check ellipca_cli tests bench

bench: $(STAMP)
	$(BIN)/python bench/run_all.py --out BENCHMARKS.md

bench-quick: $(STAMP)
	$(BIN)/python bench/run_all.py --quick --out BENCHMARKS.quick.md

clean:
	rm -rf $(VENV) out build *.egg-info .pytest_cache
