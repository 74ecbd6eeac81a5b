# The two commands of the README. Both set everything up first (idempotent, see scripts/bootstrap.sh).
VENV ?= .venv
PY := $(VENV)/bin/python
RUN_DIR ?= runs/main

.PHONY: setup run test bench clean

setup:
	bash scripts/bootstrap.sh

# The main job: the paper's curriculum on the quick preset (see README). An existing run directory
# is resumed from its last checkpoint (a finished one just prints its report again).
run: setup
	@if [ -f $(RUN_DIR)/checkpoint.pt ]; then \
		$(VENV)/bin/rcgrasp train --resume $(RUN_DIR); \
	else \
		$(VENV)/bin/rcgrasp train --preset quick --run-dir $(RUN_DIR); \
	fi

# All tests, slow end-to-end ones included. pytest's exit code 5 (nothing collected) is a failure
# here on purpose: this suite always has tests.
test: setup
	$(PY) -m pytest -ra tests

bench: setup
	$(VENV)/bin/rcgrasp bench env

clean:
	rm -rf $(VENV) runs .pytest_cache build *.egg-info
