# PoseGen developer commands. `make test` is the README's test command and what CI runs.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: install install-run lint test test-fast bench demo addon eval train-bundled clean

$(BIN)/python:
	$(PY) -m venv $(VENV)

# What generation needs (numpy, pillow, trimesh): the main job installs only this.
$(VENV)/.run-installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e . 'numpy<2'
	touch $@

# Training, tests and lint on top: torch (the CPU build on this machine's disk), Ray (posegen batch), bpy (needs
# numpy<2), the Node tools, and Debian's Blender 3.4.1 (with Xvfb for its GUI) for the tests' Blender runs.
$(VENV)/.dev-installed: pyproject.toml tools/node/package-lock.json | $(VENV)/.run-installed
	$(BIN)/pip install -q -e '.[train,video,test,lint,batch]' 'numpy<2'
	$(BIN)/pip install -q --no-deps controlnet-aux==0.0.10
	cd tools/node && npm ci --no-audit --no-fund --silent
	(command -v blender && command -v xvfb-run) >/dev/null || \
		(apt-get install -y -q blender python3-numpy xvfb xauth >/dev/null || \
		(apt-get update -q >/dev/null && apt-get install -y -q blender python3-numpy xvfb xauth >/dev/null))
	touch $@

install-run: $(VENV)/.run-installed

install: $(VENV)/.dev-installed

# Every test; shared-data tests fail instead of skipping when POSEGEN_REQUIRE_SHARED=1.
test: install lint
	$(BIN)/python -m pytest -n 2 --durations=15

# ruff and mypy, configured in pyproject.toml; part of `make test`.
lint: install
	$(BIN)/ruff check .
	$(BIN)/mypy

# The quick subset for development.
test-fast: install
	$(BIN)/python -m pytest -n 2 -m "not slow"

bench: install
	$(BIN)/python -m benchmarks.run $(BENCH)

# The README's main command: generate with the bundled model.
demo: install-run
	$(BIN)/posegen generate --action walk --count 4 --frames 120 --seed 0 --out out/

# The bundled recipe from scratch (docs/training.md, "Reproducing the models"): seven runs, each from
# the last one's checkpoint (the seventh from the sixth's monitor pick), into $(BUNDLED_RUNS)/ (a
# folder of its own: the committed runs/recipe/stance/checkpoint.pt would otherwise be resumed at its
# last iteration, and nothing trained). The bundled weights are this recipe's (runs/recipe, 1 h 42 min
# of training from scratch on 2026-12-25). Flags of the stage lines come after $(TRAIN_FLAGS) and win
# over it. Then `posegen export $(BUNDLED_RUNS)/stance --out posegen_core/models/default` (the
# monitor's pick) and `make eval`.
BUNDLED_RUNS ?= runs/bundled
# Data-parallel over processes of one thread each (torchrun, gloo): 1.9 it/s on the two cores, where one
# process on two threads makes 1.44.
PROCS ?= 2
# Flags added to every stage, to try a change of the recipe on the whole chain (TRAIN_FLAGS=--lambda-take 3e-3).
TRAIN_FLAGS ?=
BUNDLED_RUN := $(BIN)/torchrun --nproc_per_node $(PROCS) -m posegen.cli train --data bandai --variant ipg --min-clips 5 \
	--balance 0.5 --take-latent 8 --pose-skip --lambda-contact 10 --lambda-free 0.06 --free-split --lambda-heading 0.1 \
	--threads 1 $(TRAIN_FLAGS)
FEET := --lambda-ground 0.05 --lambda-slide 0.05
train-bundled: install
	$(BUNDLED_RUN) --iterations 6000 --lr 1e-3 --lr-final 1e-5 --pose-skip-lr-scale 10 --monitor-every 500 --out $(BUNDLED_RUNS)/scratch-split
	$(BUNDLED_RUN) --init-from $(BUNDLED_RUNS)/scratch-split/checkpoint.pt --iterations 1500 --lr 2e-4 --lr-final 1e-5 \
		--lambda-ground 0.05 --out $(BUNDLED_RUNS)/ground
	$(BUNDLED_RUN) --init-from $(BUNDLED_RUNS)/ground/checkpoint.pt --iterations 1000 --lr 1e-4 --lr-final 1e-5 \
		$(FEET) --out $(BUNDLED_RUNS)/ground2
	$(BUNDLED_RUN) --init-from $(BUNDLED_RUNS)/ground2/checkpoint.pt --iterations 1000 --lr 1e-4 --lr-final 1e-5 \
		$(FEET) --lambda-clearance 1.0 --out $(BUNDLED_RUNS)/clear10
	$(BUNDLED_RUN) --init-from $(BUNDLED_RUNS)/clear10/checkpoint.pt --iterations 1000 --lr 1e-4 --lr-final 1e-5 \
		$(FEET) --lambda-clearance 1.0 --lambda-drag 0.3 --out $(BUNDLED_RUNS)/drag03
	$(BUNDLED_RUN) --init-from $(BUNDLED_RUNS)/drag03/checkpoint.pt --iterations 1000 --lr 1e-4 --lr-final 1e-5 \
		$(FEET) --lambda-clearance 1.0 --lambda-drag 0.3 --lambda-lean 30 --out $(BUNDLED_RUNS)/lean30
	$(BUNDLED_RUN) --init-from $(BUNDLED_RUNS)/lean30/best.pt --iterations 750 --lr 1e-4 --lr-final 1e-5 \
		$(FEET) --lambda-clearance 1.0 --lambda-drag 0.3 --lambda-lean 30 --lambda-stance 0.2 --out $(BUNDLED_RUNS)/stance

# The paper's Table 1 on dataset-2 for every model in models/ (the ablation), and on both datasets
# for the bundled model -> reports/ (and each model card); the bundled model's directed motion; the
# README's per-action table from the report.
eval: install
	$(BIN)/posegen eval --models models --report reports --update-cards
	$(BIN)/posegen eval --models models --report reports --update-cards --labels data
	$(BIN)/posegen eval --data bandai --models posegen_core/models --report reports --update-cards
	$(BIN)/posegen eval --data bandai --models posegen_core/models --report reports --update-cards --labels data
	$(BIN)/posegen eval --protocol directed --report reports
	$(BIN)/python tools/readme_tables.py

# The Blender add-on zip, built and validated by Blender's own extension tool.
addon: install
	$(BIN)/python tools/build_addon.py --out dist

clean:
	rm -rf $(VENV) .pytest_cache out
