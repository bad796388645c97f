# One command to set up and run the main job (make demo), one to set up and test (make test).
# Both create .venv when missing and install with the pinned constraints (torch 2.13.0 CPU).

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PACKAGES := envs algos perception ugrl
PYTEST_WORKERS ?= 2

.PHONY: setup browser demo test lint typecheck fast unit integration package fuzz report mutation clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

# Debian's chromium for the live page's end-to-end test (skipped, with a reason, without it).
# A system package: installed only by this target (.ci/run calls it), never by make test.
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq chromium >/dev/null; \
	  else echo "chromium is missing and this is not root: the browser test will be skipped"; fi; }

demo: setup
	$(BIN)/ugrl demo --out results --force

lint: setup
	$(BIN)/ruff check $(PACKAGES) tests scripts
	$(BIN)/lint-imports --no-cache
	$(BIN)/ruff format --check $(PACKAGES) tests scripts

typecheck: setup
	$(BIN)/mypy

# The fast suite, and its two groups (tests/conftest.py marks each test unit or
# integration from what it imports: envs, algos and perception alone, or through ugrl).
fast: setup
	$(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) -m "not slow"

unit: setup
	$(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) -m "unit and not slow"

integration: setup
	$(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) -m "integration and not slow"

test: lint typecheck fast

# The wheel, built offline, installed into a fresh venv that borrows .venv's dependencies,
# then `ugrl guarantee` and `ugrl reproduce subgoal` from another folder (about a minute).
package: setup
	$(BIN)/python -m pytest -q -m slow tests/test_package.py

# The fuzz and fault suites with ten times the examples of make test: every reader of
# outside input, checkpoints, pinned logs, Ctrl-C at random moments, resume = uninterrupted.
FUZZ_EXAMPLES ?= 600
fuzz: setup
	UGRL_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) \
	  tests/test_fuzz.py tests/test_fuzz_inputs.py tests/test_fuzz_smdp.py

# Mutants of the bounds, the user reward and the bias against the guarantee's tests, in a
# copy of the tree (minutes; not part of make test). Survivors: docs/theory.md.
mutation: setup
	$(BIN)/python scripts/mutation.py --out results/mutation.json

# Every measured number of docs/results/ and the README, regenerated under results/
# (a few hours on 2 cores).
report: demo
	$(BIN)/python scripts/bench_tabular.py --seeds 10 --episodes 1500 --out results/bench/tabular.json
	$(BIN)/python scripts/bench_harmonic.py --sizes 50 200 1000 --out results/bench/harmonic.json
	$(BIN)/ugrl evaluate configs/eval_peers.yaml --out results/eval --force
	$(BIN)/python scripts/retrieval_success.py --seeds 20 --out results/retrieval_success.json
	$(BIN)/python scripts/retrieval_success.py --seeds 20 --learner deep --out results/retrieval_success_deep.json
	$(BIN)/python scripts/compare_learners.py --experiments subgoal loop astro --learners tabular deep --seeds 0 1 2 3 4 5 6 7 8 9 --out results/learners
	$(BIN)/python scripts/make_basket_dataset.py results/basket128 --n 300 --size 128x128 --seed 0
	$(BIN)/python scripts/make_basket_dataset.py results/basket320 --n 200 --size 320x240 --seed 1
	$(BIN)/python scripts/eval_detector.py results/basket128 results/basket320 --json results/detector.json
	$(BIN)/ugrl evaluate-deep configs/deep_eval.yaml --out results/deep --force
	$(BIN)/ugrl evaluate-deep configs/deep_generalise.yaml --out results/deep_generalise --force
	$(BIN)/python scripts/bench_deep_world.py configs/deep_world.yaml --out results/deep_world
	$(BIN)/python scripts/deep_ablation.py configs/deep_generalise.yaml --held-out-per-style 5 --out results/deep_ablation
	$(BIN)/ugrl train configs/deep_generalise.yaml --resume
	$(BIN)/ugrl evaluate configs/eval_deep_peers.yaml --out results/eval_deep_peers --force
	$(BIN)/ugrl evaluate-deep --checkpoint runs/deep_generalise/seed0 --maps envs/maps/handmade/*.txt --out results/deep_checkpoint --force
	$(BIN)/python scripts/bench_deep.py configs/deep_generalise.yaml --out results/bench/deep.json
	$(BIN)/ugrl benchmark --out results/bench --force
	$(BIN)/ugrl benchmark --scale --out results/bench_scale --force

clean:
	rm -rf $(VENV) results build dist .pytest_cache .mypy_cache .ruff_cache .hypothesis
