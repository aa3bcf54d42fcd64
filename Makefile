# `make demo` runs the main job on the built-in preset; `make test` runs the test suite.
# Both install what they need first (libllvm19 via apt, then .venv via pip).
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out/reproduce

.PHONY: setup demo test bench lint clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml tools/setup.sh
	VENV=$(VENV) bash tools/setup.sh
	touch $@

demo: setup
	$(BIN)/sunstrip reproduce feng1987 --out $(OUT)

test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python benchmarks/render_sweep.py
	$(BIN)/python benchmarks/expose.py
	$(BIN)/python benchmarks/centroid.py
	$(BIN)/python benchmarks/reproduce.py
	$(BIN)/python benchmarks/trade.py

lint: setup
	$(BIN)/ruff check .

clean:
	rm -rf out .pytest_cache .ruff_cache
