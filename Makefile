# Two commands: `make run` (set up, run the paper's Case 1) and `make test` (set up, run the tests).
PYTHON ?= python3.11
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed

.PHONY: run test setup bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,rotorpy,zenoh]"
	@echo "compiling the numba kernels (once; cached next to the sources)..."
	$(BIN)/python -c "from swarmpc.bench import warm_up; print(f'  {warm_up():.1f} s')"
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/swarmpc run case1

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/swarmpc bench

clean:
	rm -rf $(VENV) runs build *.egg-info src/*.egg-info

.PHONY: mutate
mutate: $(STAMP)  # semantic mutants in a temporary copy, one at a time (12-25 min): docs/mutation.md
	$(BIN)/python tools/mutate/run.py
