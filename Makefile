# moim — the commands the README names. `make help` lists them.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.moim-installed
OUT ?= out/sample
# Debian packages for offscreen rendering (MUJOCO_GL=egl) of evaluation videos.
APT_PACKAGES := libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri
# Headless Chromium for the tests of report.html (they skip without it; opening a report
# needs any browser, not this one).
BROWSER_PACKAGES := chromium

.PHONY: help setup system-packages demo retarget train eval test test-fast lint assets-check bench generalisation ablations clean

help:
	@echo "make demo       set up (.venv) and run the main job on the bundled sample:"
	@echo "                retarget -> train (CPU default, <= 15 min) -> evaluate -> $(OUT)/"
	@echo "make test       run the test suite (CPU, no GPU needed; TEST_WORKERS=2 xdist workers)"
	@echo "make test-fast  the test suite without the tests marked slow"
	@echo "make setup      create .venv with moim, its pinned dependencies and the dev/video/deploy extras"
	@echo "make retarget   retarget the bundled sample to $(OUT)/reference.npz"
	@echo "make train      python -m moim.train (defaults: bundled sample, GPU if present)"
	@echo "make eval       python -m moim.eval (defaults: shipped policy, bundled sample)"
	@echo "make lint       ruff check + ruff format --check + pyright"
	@echo "make assets-check  the shipped MJCFs (iiwa, Panda, iiwa + gripper) match a fresh conversion"
	@echo "make bench      the CPU benchmarks (numbers go to BENCHMARKS.md)"
	@echo "make generalisation  train on 8 motions, evaluate on 6 unseen ones (BENCHMARKS.md)"
	@echo "make ablations  execute experiments/reward_ablations.ipynb"

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c requirements.lock -e ".[dev,video,deploy]"
	# mediapipe pulls opencv-contrib-python (a GUI build needing libGL); both wheels ship cv2/.
	# Re-install the headless build over it so `import cv2` needs no GUI libraries.
	$(BIN)/python -m pip install -q --no-deps --force-reinstall \
	    "opencv-python-headless==$$(grep -i '^opencv-python-headless==' requirements.lock | cut -d= -f3)"
	$(BIN)/python -m pip check
	touch $(STAMP)

setup: $(STAMP) system-packages

# Rendering needs EGL + Mesa, the report tests a Chromium; install them when we can (root with
# apt), else say how. $(call apt_or_note,CHECK,PACKAGES,PURPOSE,NOTE): nothing when the command
# CHECK succeeds (a variable: commas in it would split the call's arguments).
HAS_EGL = $(BIN)/python -c "import ctypes.util,sys; sys.exit(0 if ctypes.util.find_library('EGL') else 1)"
HAS_CHROMIUM = command -v chromium >/dev/null || command -v chromium-browser >/dev/null
define apt_or_note
	@if $(1); then \
	    true; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing $(2) $(3)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(2) >/dev/null; \
	else \
	    echo "note: $(4); install: sudo apt-get install $(2)"; \
	fi
endef

system-packages:
	$(call apt_or_note,$(HAS_EGL),$(APT_PACKAGES),for offscreen rendering,videos need EGL)
	$(call apt_or_note,$(HAS_CHROMIUM),$(BROWSER_PACKAGES),for the report tests (headless),the report tests need Chromium (they skip without it))

demo: setup
	$(BIN)/moim run data/samples/seed/sample_video_h36m17_3d.npz --out $(OUT)

retarget: setup
	$(BIN)/moim retarget data/samples/seed/sample_video_h36m17_3d.npz -o $(OUT)/reference.npz

train: setup
	$(BIN)/python -m moim.train $(ARGS)

eval: setup
	$(BIN)/python -m moim.eval $(ARGS)

# The README's test command. Slow tests (tiny PPO runs) are included. TEST_WORKERS pytest-xdist
# workers (default 2: most of a test's time is single-threaded tracing and compiling), handed
# one test at a time, slow ones first (tests/conftest.py): xdist's default chunks gave one
# worker every slow test; see BENCHMARKS.md, "Test suite". TEST_WORKERS=0 runs it in one process.
# The tests compile with LLVM's optimisation off (tests/conftest.py), the demo and training do not.
TEST_WORKERS ?= 2
XDIST = $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --maxschedchunk=1)
test: setup
	$(BIN)/python -m pytest $(XDIST)

test-fast: setup
	$(BIN)/python -m pytest $(XDIST) -m "not slow"

lint: setup
	$(BIN)/ruff check moim tests tools benchmarks experiments
	$(BIN)/ruff format --check moim tests tools benchmarks experiments
	$(BIN)/pyright

assets-check: setup
	$(BIN)/python tools/convert_iiwa_urdf.py --check
	$(BIN)/python tools/convert_panda_urdf.py --check
	$(BIN)/python tools/convert_iiwa_gripper.py --check

bench: setup
	$(BIN)/python benchmarks/bench_retarget.py
	$(BIN)/python benchmarks/bench_env.py
	$(BIN)/python benchmarks/bench_extract.py --speed-only
	MUJOCO_GL=egl $(BIN)/python benchmarks/bench_eval.py

# The generalisation protocol (BENCHMARKS.md): train on its eight motions (TRAIN_SET=three: the
# sample + dance_a + dance_b alone; TRAIN_SET=fourteen: six whole-body clips more), evaluate on
# the unseen motions beside PD replay and the study-configuration policy trained on the same
# motions.
TRAIN_SET ?= eight
generalisation: setup
	$(BIN)/python benchmarks/generalisation.py prepare
	$(BIN)/python -m moim.train --out runs/general_improved --reference \
	    $$($(BIN)/python benchmarks/generalisation.py references $(TRAIN_SET)) \
	    --set ppo.num_timesteps=2000000 $(ARGS)
	$(BIN)/python -m moim.train --out runs/general_study --config study --reference \
	    $$($(BIN)/python benchmarks/generalisation.py references $(TRAIN_SET)) \
	    --set env.reference.resample=true --set ppo.num_timesteps=1000000 $(ARGS)
	$(BIN)/python benchmarks/generalisation.py evaluate --run runs/general_improved \
	    --study-run runs/general_study --train-set $(TRAIN_SET)

# Execute the reward-ablation notebook in place (CPU, ~40 min).
ablations: setup
	$(BIN)/python experiments/build_reward_ablations.py
	$(BIN)/ruff format experiments/reward_ablations.ipynb
	cd experiments && ../$(BIN)/jupyter execute --inplace --timeout=7200 reward_ablations.ipynb

clean:
	rm -rf $(VENV) out runs .pytest_cache .ruff_cache
