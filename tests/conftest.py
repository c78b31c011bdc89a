"""Shared test set-up: the DOLFINx habits (collect garbage and synchronise after each test,
temporary folders made on rank 0 and broadcast) and small scene builders.

Under ``mpirun -n N`` a test that fails on one rank only would leave the other ranks in
its next collective call for ever; so a failure prints its report and ends every rank
(MPI_Abort). Assert on reduced data (:func:`on_every_rank`, ``comm.allreduce``), never on
one rank's arrays."""

from __future__ import annotations

import gc
import os
import sys
import tempfile
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from mpi4py import MPI  # noqa: E402

from sphere_triax import compat  # noqa: E402,F401  (loads dolfinx_solver before petsc4py)

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent


def on_every_rank(flag) -> bool:
    """True when ``flag`` holds on every rank (what a rank-safe assertion asserts)."""
    return MPI.COMM_WORLD.allreduce(bool(flag), op=MPI.LAND)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    comm = MPI.COMM_WORLD
    if comm.size > 1 and report.failed:
        os.write(
            2,
            f"\n[rank {comm.rank} of {comm.size}] {item.nodeid} failed in {report.when}; "
            f"ending every rank:\n{report.longreprtext}\n".encode(errors="replace"),
        )
        comm.Abort(1)


@pytest.fixture(autouse=True)
def _collective_cleanup():
    yield
    gc.collect()
    MPI.COMM_WORLD.barrier()


def make_shared_tmp() -> Path:
    """A temporary folder made on rank 0 and broadcast, so that collective writers (XDMF)
    see one path on every rank."""
    comm = MPI.COMM_WORLD
    path = tempfile.mkdtemp(prefix="sphere-triax-") if comm.rank == 0 else None
    return Path(comm.bcast(path, root=0))


@pytest.fixture
def shared_tmp():
    return make_shared_tmp()


def mpirun() -> list[str]:
    """The venv's mpirun (mpich from the dolfinx-solver-real wheel), else the system's."""
    for cand in (VENV_BIN / "mpirun", VENV_BIN / "mpiexec"):
        if cand.exists():
            return [str(cand)]
    return ["mpirun"]
