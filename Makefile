# Two entry points (see README): `make run` and `make test`; both set up .venv first.
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.sphere-triax-setup
OUT ?= results/default
PYTEST_ARGS ?=

.PHONY: setup run test lint ctest clean paper fig2

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	sh scripts/setup.sh $(VENV)
	touch $(STAMP)

run: setup
	$(BIN)/sphere-triax run demos/scenes/default.toml --out $(OUT)

test: setup
	$(BIN)/ruff check python tests demos benchmarks
	$(BIN)/ruff format --check python tests demos benchmarks
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

ctest: setup
	cmake -S . -B build -DPython3_EXECUTABLE=$(abspath $(BIN)/python) && ctest --test-dir build --output-on-failure

clean:
	rm -rf build results

# The Table 1 matrix at the paper-grade preset (hours on 2 cores; resumable), then the fits.
paper: setup
	$(BIN)/mpirun -n 2 $(BIN)/sphere-triax study paper --out results/paper

# Fig. 2 of the paper at a fine mesh.
fig2: setup
	$(BIN)/mpirun -n 2 $(BIN)/python demos/demo_fig2.py --out results/fig2
