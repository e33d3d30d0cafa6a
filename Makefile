# Quick start:  make run   (set up, then run the reaching experiment on defaults)
#               make test  (set up, then run the test suite)
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test setup clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,video]'
	touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(BIN)/spikeosc reach --controller analytical --reaches 10 --seed 0 --out out/reach

test: $(STAMP)
	$(BIN)/python -m pytest

clean:
	rm -rf $(VENV) out
