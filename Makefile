# Two entry points (see README): `make run` and `make test`; both set up .venv first.
# `make check` is the fast loop on a set-up checkout.
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.sphere-triax-setup
OUT ?= results/default
PYTEST_ARGS ?=

LINT_PATHS := python tests demos benchmarks docs
PYTEST := $(BIN)/python -m pytest -q -p no:cacheprovider

# The test tiers (docs/testing.md):
#   tests/unit         no mesh, or a few cells: `make check`, at most a minute
#   tests/integration  small scenes end to end: runs, restarts, signals, batches, sweeps, MPI
#   tests/regression   Table 1 at the ci preset (in make test); the hard cases' budgets and
#                      the Hertz verification (markers hard_cases, slow: make test-slow)
# The 2-rank part: the integration tests of one run's collective code paths at 2 MPI
# processes (the tests assert on reduced data and a failure on one rank ends all:
# tests/conftest.py); the tests marked mpi launch their own mpirun and run serially.
# `timeout`: a rank left waiting at a collective call fails the job instead of stalling it.
MPI_TEST_TIMEOUT ?= 600
MPI_TESTS := $(addprefix tests/integration/,test_elastic.py test_plasticity.py test_mesh.py \
	test_step_control.py test_midpoint_return.py test_newton_tolerance.py \
	test_symmetric_tangent.py test_linear_solvers.py test_step_accuracy.py) tests/unit/test_outputs.py
MPI_PYTEST = timeout --kill-after=30 $(MPI_TEST_TIMEOUT) $(BIN)/mpirun -n 2 $(PYTEST) \
	-m "not mpi and not hard_cases and not slow" $(MPI_TESTS)

.PHONY: setup run check lint test test-mpi test-slow ctest docs container-check clean paper fig2

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	sh scripts/setup.sh $(VENV)
	touch $(STAMP)

run: setup
	$(BIN)/sphere-triax run demos/scenes/default.toml --out $(OUT) --resume

lint: setup
	$(BIN)/ruff check $(LINT_PATHS)
	$(BIN)/ruff format --check $(LINT_PATHS)

# The fast loop: lint and the unit tier.
check: lint
	$(PYTEST) tests/unit

# What CI runs: lint, the unit and integration tiers, Table 1 at the ci preset, and the
# 2-rank part; the hard cases and the Hertz verification are in test-slow. The serial part
# runs in two pytest workers (pytest-xdist, one test file to a worker: a file's fixtures
# are shared by its tests), since most of its tests use one core.
XDIST ?= -n 2 --dist loadfile
test: lint
	$(PYTEST) $(XDIST) -m "not hard_cases and not slow" $(PYTEST_ARGS) tests
	$(MPI_PYTEST)

test-mpi: setup
	$(MPI_PYTEST)

# The slower tier: the hard cases' budgets (tests/regression/test_hard_cases.py) and the
# Hertz verification (a 94k-dof run); CI runs it after make test.
test-slow: setup
	$(PYTEST) -m "hard_cases or slow" tests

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
