# The README's two commands: `make demo` (set up, then run the main job on a small
# default) and `make test` (set up, then run the test suite). Both create .venv first.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint

# torch's build, installed first: TORCH_BUILD=cpu (the default) is the CPU wheel from
# PyTorch's CPU index, as the PyTorch install page gives it; where that index cannot be
# reached, torch==2.13.0+cpu from pip's own sources (a local index or wheel directory:
# never a CUDA wheel by mistake). TORCH_BUILD=cuda is PyPI's default Linux wheel, a CUDA
# build (several GB with its NVIDIA libraries); cu126, cu128, ...: that CUDA version's
# PyTorch index. The project's own dependencies then come from pip's usual index.
TORCH_VERSION := 2.13.0
TORCH_BUILD ?= cpu
TORCH_INDEX := https://download.pytorch.org/whl/$(TORCH_BUILD)
TORCH_PROBE := import sys, urllib.request; urllib.request.urlopen(sys.argv[1], timeout=20)

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
ifeq ($(TORCH_BUILD),cuda)
	$(PY) -m pip install --quiet torch==$(TORCH_VERSION)
else
	if $(PY) -c '$(TORCH_PROBE)' $(TORCH_INDEX)/torch/ 2>/dev/null; then \
	  $(PY) -m pip install --quiet torch==$(TORCH_VERSION) --index-url $(TORCH_INDEX); \
	else \
	  echo "$(TORCH_INDEX) cannot be reached: torch $(TORCH_VERSION)+$(TORCH_BUILD) from pip's own sources"; \
	  $(PY) -m pip install --quiet torch==$(TORCH_VERSION)+$(TORCH_BUILD); \
	fi
endif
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
	$(PY) -m torchrl_actionspaces.study.sweep --root $(DEMO_ROOT) $(DEMO_ARGS)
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
