PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean chromium

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	MUJOCO_GL=egl $(BIN)/contact-residuals demo --robot talos --out out/demo

# tests/test_view.py opens the 3-D view in the system's headless Chromium (Debian package,
# driven by playwright; no browser download)
chromium:
	@command -v chromium >/dev/null 2>&1 || \
		{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; }

test: $(STAMP) chromium
	MUJOCO_GL=egl $(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check contact_residuals tests benchmarks tools
	$(BIN)/ruff format --check contact_residuals tests benchmarks tools
	$(BIN)/mypy
	$(BIN)/lint-imports
	$(BIN)/python tools/check_architecture.py

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_dynamics.py
	$(BIN)/python benchmarks/bench_observers.py

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache
