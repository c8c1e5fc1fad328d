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
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

# PPO with the impedance controller learns hammering in about 120k steps (a few minutes).
DEMO_ARGS ?= task=hammer controller=impedance seed=0 total_frames=150000 output_dir=runs/demo_ppo_hammer_impedance

demo: $(STAMP)
	$(PY) recipes/ppo.py $(DEMO_ARGS)

# pytest exits 5 when it collects no test: treat that as a failure, not a pass.
test: $(STAMP)
	$(PY) -m pytest -q; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing"; exit 1; fi; \
	exit $$rc

lint: $(STAMP)
	$(VENV)/bin/ruff check .
