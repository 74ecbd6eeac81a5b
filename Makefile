# The two commands of the README. Both set everything up first (idempotent, see scripts/bootstrap.sh).
VENV ?= .venv
PY := $(VENV)/bin/python
RUN_DIR ?= runs/main

.PHONY: setup run test bench clean

setup:
	bash scripts/bootstrap.sh

# The main job: the most complete pipeline that exists so far (see README).
run: setup
	$(VENV)/bin/rcgrasp run --out $(RUN_DIR)

# All tests, slow end-to-end ones included. pytest's exit code 5 (nothing collected) is a failure
# here on purpose: this suite always has tests.
test: setup
	$(PY) -m pytest -ra tests

bench: setup
	$(VENV)/bin/rcgrasp bench env

clean:
	rm -rf $(VENV) runs .pytest_cache build *.egg-info
