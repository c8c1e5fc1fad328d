# The README's two commands: `make demo` (set up, then run the main job on a small
# default) and `make test` (set up, then run the test suite). Both create .venv first.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	# The CPU wheel of torch on this machine's disk; a newer torch would be a CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev,render]"
	touch $(STAMP)

# The comparison, small: PPO on hammering with each of the four controllers, one seed,
# each until the criterion (the study's protocol) or 500k steps, the study's headline
# profile (released), four runs at once, then the
# table, the curves, and the same cells of the committed study beside them. Running it
# again skips the runs already complete.
DEMO_ROOT ?= runs/demo
DEMO_ARGS ?= --tasks hammer --algorithms ppo --seeds 0 --total-frames 500000 --jobs 4 profile=released stop_at_criterion=true
STUDY ?= docs/results/study

demo: $(STAMP)
	$(PY) -m torchrl_actionspaces.sweep --root $(DEMO_ROOT) $(DEMO_ARGS)
	$(PY) -m torchrl_actionspaces.analysis $(DEMO_ROOT) --out $(DEMO_ROOT)/analysis --compare $(STUDY)
	@echo "The full comparison (every cell, 5 seeds): docs/results/README.md, runs in $(STUDY)"

# pytest exits 5 when it collects no test: treat that as a failure, not a pass. The
# suite runs on TEST_WORKERS processes (pytest-xdist): most of its time is subprocesses
# importing torch, which a second core halves.
TEST_WORKERS ?= 2
test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing"; exit 1; fi; \
	exit $$rc

lint: $(STAMP)
	$(VENV)/bin/ruff check .
