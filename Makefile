# valve2d: `make demo` runs the demo on the default valve, `make test` the tests.
# Both create the virtual environment and install valve2d (building its C plugin)
# on first use.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= demo_output

.PHONY: install demo test lint bench clean

$(BIN)/valve2d: pyproject.toml setup.py $(wildcard sim/native/*.c sim/native/*.h)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,ray]'
	@touch $@

install: $(BIN)/valve2d

demo: install
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/valve2d demo --out $(OUT)

test: install
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m pytest -q

lint: install
	$(BIN)/ruff check .

bench: install
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) build *.egg-info sim/_valve_native*.so
