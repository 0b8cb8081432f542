# Set-up and entry points. Every target creates .venv/ (if missing) from requirements.lock.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test reproduce clean

$(STAMP): requirements.lock pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip>=23"
	$(BIN)/python -m pip install --quiet -r requirements.lock -e .
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q tests

reproduce: $(STAMP)
	$(BIN)/python -m data_pipelines.prepare dataset=synth_face
	$(BIN)/python -m data_pipelines.prepare dataset=synth_body

clean:
	rm -rf $(VENV) data/prepared
