# Quick start:  make demo   (sets up and runs the main job)
#               make test   (sets up and runs every test)
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out

.PHONY: demo test bench experiments lint venv sysdeps clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

# Debian tools some tests need (virtual screen + software renderer for the Rerun viewer,
# iproute2 for network namespaces). Installed only when missing and when we are root.
sysdeps:
	@sh scripts/sysdeps.sh

demo: $(STAMP)
	$(VENV)/bin/bht demo --out $(OUT)/demo

# in-process tests spread over the cores, then the live (multi-process) ones alone: tests/conftest.py
test: $(STAMP) sysdeps
	$(VENV)/bin/pytest -q -n auto --dist loadgroup --no-loadscope-reorder -m 'not live'
	$(VENV)/bin/pytest -q -m live

bench: $(STAMP)
	mkdir -p $(OUT)
	$(VENV)/bin/bht bench --out $(OUT)/bench.json --docs docs/benchmarks.md

experiments: $(STAMP)
	for s in table1 table2 slave-sluggish master-soft dfr; do $(VENV)/bin/bht experiment $$s --out $(OUT)/$$s; done

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
