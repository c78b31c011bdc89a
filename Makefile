# Two entry points (see README): `make run` and `make test`; both set up .venv first.
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.sphere-triax-setup
OUT ?= results/default
PYTEST_ARGS ?=

.PHONY: setup run test test-mpi lint ctest clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	sh scripts/setup.sh $(VENV)
	touch $(STAMP)

run: setup
	$(BIN)/sphere-triax run demos/scenes/default.toml --out $(OUT)

test: setup
	$(BIN)/ruff check python tests demos benchmarks
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

ctest: setup
	cmake -S . -B build -DPython3_EXECUTABLE=$(abspath $(BIN)/python) && ctest --test-dir build --output-on-failure

clean:
	rm -rf build results
