# `make demo` runs the main job on the built-in preset; `make test` runs the test suite.
# Both install what they need first (libllvm19 via apt, then .venv via pip).
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out/feng1987

.PHONY: setup demo test bench lint clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml tools/setup.sh
	VENV=$(VENV) bash tools/setup.sh
	touch $@

demo: setup
	$(BIN)/sunstrip render feng1987 --out $(OUT)
	$(BIN)/sunstrip inspect $(OUT)

test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python benchmarks/render_sweep.py

lint: setup
	$(BIN)/ruff check .

clean:
	rm -rf out .pytest_cache .ruff_cache
