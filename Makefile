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

# DVC pipeline (dvc.yaml), through benchmarks/stages/dvc: the venv's dvc with its bin/ first on
# PATH (DVC starts queue workers as `dvc` from PATH), whether or not the venv is activated.
DVC := sh benchmarks/stages/dvc
.PHONY: params pipeline report queue exp-show study
params: $(STAMP)  ## regenerate params.yaml from conf/ (commit it with any change to conf/ defaults)
	$(BIN)/python -m benchmarks.stages.launch params
pipeline: $(STAMP)  ## dvc repro: data → train matrix → results/ (quick profile by default)
	$(DVC) repro
report: $(STAMP)  ## results/ from the quick profile's runs (runs/quick/, every run found there; no training)
	$(BIN)/python -m benchmarks.report --runs runs/quick --out results --data data
study: $(STAMP)  ## the converged study: profile=study, variant=paper (all methods) + reference (SIS family, BCI) → results/study/
	sh benchmarks/studies/study.sh all
queue: $(STAMP)  ## run the queued experiments (dvc queue start --wait: returns when they end, exit 1 if one failed)
	$(DVC) queue start --wait
# `dvc exp show` lists every composed param (over a thousand columns): this prints one line per
# experiment × run with profile, seed, epochs, the main metrics and the overrides it was run with.
exp-show: $(STAMP)  ## readable `dvc exp show` (EXP_SHOW_ARGS='--metrics l2_mm_mean,dense_l2_mm --all')
	PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/python -m benchmarks.stages.exps $(EXP_SHOW_ARGS)
