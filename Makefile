# Set-up and entry points. Every target creates .venv/ (if missing) from requirements.lock.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test reproduce clean perf

$(STAMP): requirements.lock pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip>=23"
	$(BIN)/python -m pip install --quiet -r requirements.lock -e .
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q tests

# The main job: the whole DVC pipeline (data → 14 training runs → results/) on the quick profile.
reproduce: pipeline

perf: $(STAMP)  ## performance suite → results/perf.{json,md}
	$(BIN)/python -m benchmarks.perf

clean:
	rm -rf $(VENV) data runs

# DVC pipeline (dvc.yaml). Its commands call `python`, so the venv goes first on PATH.
.PHONY: params pipeline report
params: $(STAMP)  ## regenerate params.yaml from conf/ (commit it with any change to conf/ defaults)
	$(BIN)/python -m benchmarks.stages.launch params
pipeline: $(STAMP)  ## dvc repro: data → train matrix → results/ (quick profile by default)
	PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/dvc repro
report: $(STAMP)  ## results/ from the existing runs/ (no training)
	$(BIN)/python -m benchmarks.report --runs runs --out results --data data --size $$($(BIN)/python -c "import yaml; print(yaml.safe_load(open('params.yaml'))['dataset']['size'])")
