# PoseGen developer commands. `make test` is the README's test command and what CI runs.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: install test test-fast bench demo addon eval clean

$(BIN)/python:
	$(PY) -m venv $(VENV)

install: $(BIN)/python tools/node/node_modules/.package-lock.json
	$(BIN)/pip install -q --upgrade pip
	# torch==2.13.0 is the CPU build on this machine's disk; numpy<2 keeps bpy usable.
	$(BIN)/pip install -q -e '.[train,test]' 'numpy<2'
	# Debian's Blender 3.4.1: the tests run the batch script through a real `blender -b`.
	command -v blender >/dev/null || (apt-get install -y -q blender python3-numpy >/dev/null || \
		(apt-get update -q >/dev/null && apt-get install -y -q blender python3-numpy >/dev/null))

# The Node tools the tests read files with: the Khronos glTF validator and three.js.
tools/node/node_modules/.package-lock.json: tools/node/package.json tools/node/package-lock.json
	cd tools/node && npm ci --no-audit --no-fund --silent

# Every test; shared-data tests fail instead of skipping when POSEGEN_REQUIRE_SHARED=1.
test: install
	$(BIN)/python -m pytest -n 2 --durations=15

# The quick subset for development.
test-fast: install
	$(BIN)/python -m pytest -n 2 -m "not slow"

bench: install
	$(BIN)/python -m benchmarks.run $(BENCH)

# The README's main command: generate with the bundled model.
demo: install
	$(BIN)/posegen generate --action walk --count 4 --frames 120 --seed 0 --out out/

# The paper's Table 1 on dataset-2 for every model in models/ -> reports/ (and each model card).
eval: install
	$(BIN)/posegen eval --models models --report reports --update-cards

# The Blender add-on zip, built and validated by Blender's own extension tool.
addon: install
	$(BIN)/python tools/build_addon.py --out dist

clean:
	rm -rf $(VENV) .pytest_cache out
