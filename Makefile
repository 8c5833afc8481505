# Everything a newcomer runs: `make demo` (install + main job) and `make test` (install + tests).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# the CPU build of torch this project is tested with; a newer or unpinned request pulls CUDA
TORCH_PIN := torch==2.13.0
export MUJOCO_GL ?= egl

.PHONY: install demo test test-slow bench lint clean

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

bench: install
	$(VENV)/bin/dexterity bench

lint: install
	$(VENV)/bin/ruff check src tests benchmarks

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache
