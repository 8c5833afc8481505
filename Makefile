# Everything a newcomer runs: `make demo` (install + main job) and `make test` (install + tests).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# the CPU build of torch this project is tested with; a newer or unpinned request pulls CUDA
TORCH_PIN := torch==2.13.0
export MUJOCO_GL ?= egl

.PHONY: install demo test test-slow bench lint clean paper

$(VENV)/.installed: pyproject.toml scripts/install-system-deps.sh
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "$(TORCH_PIN)"
	$(PY) -m pip install -q -e ".[dev,video,plot,datasets,rl,cluster]" "$(TORCH_PIN)"
	PYTHON=$(PY) bash scripts/install-system-deps.sh
	touch $@

install: $(VENV)/.installed

demo: install
	$(PY) -m dexterity.cli demo

test: install
	$(PY) -m pytest -q

test-slow: install
	$(PY) -m pytest -q -m slow

# The paper's experiments at small budgets that fit a 2-core machine (3.2 h for all six, measured here), each resumable (the same command
# finishes an interrupted run). `dexterity experiment NAME ... --estimate` prints what each costs;
# BUDGET=1 RL_BUDGET=1 PENSPIN_BUDGET=1 is the paper's own (PenSpin's planners cost 80x the others').
BUDGET ?= 0.003
RL_BUDGET ?= 0.001
PENSPIN_BUDGET ?= 0.0005
SEEDS ?= 3
SHARED ?= ../shared
EXPERIMENT = $(VENV)/bin/dexterity experiment
FIGURES = --budget $(BUDGET) --runs results/paper-episodes
# --ray goes last: it takes an optional address
EACH = --seeds $(SEEDS) --ray

paper: install
	$(EXPERIMENT) gym-tasks $(FIGURES) --rl-budget $(RL_BUDGET) --out results/gym-tasks $(EACH)
	$(EXPERIMENT) two-hand-tasks $(FIGURES) --rl-budget $(RL_BUDGET) --out results/two-hand-tasks $(EACH)
	$(EXPERIMENT) ablation $(FIGURES) --out results/ablation $(EACH)
	$(EXPERIMENT) humanoid $(FIGURES) --out results/humanoid-figure $(EACH)
	$(EXPERIMENT) penspin --budget $(PENSPIN_BUDGET) --rl-budget $(RL_BUDGET) --out results/penspin-figure $(EACH)
	$(EXPERIMENT) action-coupling --rl-budget $(RL_BUDGET) --demos $(SHARED)/data/scdm/penspin_demos \
		--out results/action-coupling $(EACH)

bench: install
	$(VENV)/bin/dexterity bench

lint: install
	$(VENV)/bin/ruff check src tests benchmarks

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache
