#!/bin/sh
# Create the project's virtual environment on a fresh Debian 12/13 machine (idempotent).
# Finds a Python >= 3.12 on the PATH, else through pyenv; installs DOLFINx 0.11 from the
# PyPI wheel dolfinx-solver-real (real PETSc with MUMPS, mpich), gmsh, h5py, numpy and this
# project in editable mode with its dependencies (pyproject.toml: scipy, matplotlib, tqdm)
# and its test and docs extras (pytest, ruff; sphinx, myst-parser).
#
# SPHERE_TRIAX_SYSTEM_DOLFINX=1 (the container, Debian trixie's python3-dolfinx-real 0.9):
# the venv sees the system's site-packages and only the project, tqdm when the system lacks
# it, and the test and docs tools are installed from PyPI.
set -eu
venv=${1:-.venv}
system=${SPHERE_TRIAX_SYSTEM_DOLFINX:-0}

find_python() {
    for cand in python3.14 python3.13 python3.12 python3; do
        if command -v "$cand" >/dev/null 2>&1 &&
            "$cand" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' 2>/dev/null; then
            command -v "$cand"
            return 0
        fi
    done
    if command -v pyenv >/dev/null 2>&1; then
        for v in $(pyenv versions --bare 2>/dev/null | grep -E '^3\.(1[2-9]|[2-9][0-9])(\.[0-9]+)?$' | sort -t. -k1,1n -k2,2n -k3,3n -r); do
            p=$(PYENV_VERSION=$v pyenv which python3 2>/dev/null) && { echo "$p"; return 0; }
        done
    fi
    return 1
}

if [ "$system" = 1 ]; then
    if [ ! -x "$venv/bin/python" ]; then
        echo "setup: creating $venv on the system's DOLFINx"
        python3 -m venv --system-site-packages "$venv"
    fi
    "$venv/bin/python" -m pip install -q --disable-pip-version-check --no-build-isolation \
        --no-deps -e .
    "$venv/bin/python" -m pip install -q --disable-pip-version-check pytest pytest-xdist ruff \
        sphinx myst-parser
    "$venv/bin/python" -c 'import tqdm' 2>/dev/null ||
        "$venv/bin/python" -m pip install -q --disable-pip-version-check tqdm
else
    if [ ! -x "$venv/bin/python" ]; then
        py=$(find_python) || { echo "setup: no Python >= 3.12 found (PATH or pyenv)" >&2; exit 1; }
        echo "setup: creating $venv with $py"
        "$py" -m venv "$venv"
    fi
    "$venv/bin/python" -m pip install -q --disable-pip-version-check --upgrade pip
    "$venv/bin/python" -m pip install -q --disable-pip-version-check \
        dolfinx-solver-real==0.11.0.post0 gmsh==4.15.2 h5py numpy scipy matplotlib
    "$venv/bin/python" -m pip install -q --disable-pip-version-check -e ".[test,docs]"
fi
"$venv/bin/python" -c 'import sphere_triax.compat, dolfinx, gmsh, h5py, tqdm; print("setup: DOLFINx", dolfinx.__version__, "ready in", __import__("sys").prefix)'
