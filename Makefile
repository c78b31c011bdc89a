# Two entry points (see README): `make run` and `make test`; both set up .venv first.
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.sphere-triax-setup
OUT ?= results/default
PYTEST_ARGS ?=

# The suite's fast part at 2 MPI processes (every collective code path; the tests assert on
# reduced data and a failure on one rank ends all: tests/conftest.py). The Hertz test (a
# 94k-dof verification, minutes at 2 ranks) and the tests that launch their own mpirun are
# left out. `timeout`: a rank left waiting at a collective call fails CI instead of stalling it.
MPI_TEST_TIMEOUT ?= 600
MPI_PYTEST = timeout --kill-after=30 $(MPI_TEST_TIMEOUT) $(BIN)/mpirun -n 2 $(BIN)/python -m \
	pytest -q -p no:cacheprovider -m "not mpi and not hard_cases and not slow" -k "not hertz"

.PHONY: setup run test test-mpi lint ctest docs container-check clean paper fig2

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	sh scripts/setup.sh $(VENV)
	touch $(STAMP)

run: setup
	$(BIN)/sphere-triax run demos/scenes/default.toml --out $(OUT) --resume

test: setup
	$(BIN)/ruff check python tests demos benchmarks
	$(BIN)/ruff format --check python tests demos benchmarks
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)
	$(MPI_PYTEST)

test-mpi: setup
	$(MPI_PYTEST)

ctest: setup
	cmake -S . -B build -DPython3_EXECUTABLE=$(abspath $(BIN)/python) && ctest --test-dir build --output-on-failure

# The documentation (docs/: Sphinx + MyST) as HTML in docs/_build/html; warnings are errors.
docs: setup
	$(BIN)/python -m sphinx -W --keep-going -b html docs docs/_build/html

# The Docker image (Debian trixie, DOLFINx 0.9) built and checked with a real engine: needs a
# running dockerd (and root for the base image when it is missing); see containers/check.sh.
container-check: setup
	sh containers/check.sh

clean:
	rm -rf build results docs/_build

# The Table 1 matrix at the paper-grade preset (10-13 min on 2 idle cores, table1_presets.md; resumable), then the fits.
paper: setup
	$(BIN)/mpirun -n 2 $(BIN)/sphere-triax study paper --out results/paper

# Fig. 2 of the paper at a fine mesh.
fig2: setup
	$(BIN)/mpirun -n 2 $(BIN)/python demos/demo_fig2.py --out results/fig2
