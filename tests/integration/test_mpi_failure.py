"""A failure on one rank ends every rank: under mpirun -n 2 a write failure on rank 0 (disk
full at step 1), a MemoryError on rank 1 alone (in a Newton solve) and an unwritable --out
each end the job with a non-zero status and one line of ours, instead of leaving the other
rank waiting in a collective call. The subprocess timeout (30 s; a run of this scene takes
~5 s) is the hang detector, not a speed measurement."""

from __future__ import annotations

import subprocess
import sys

import pytest
from mpi4py import MPI

from conftest import mpirun, ours
from sphere_triax.scene import load_scene
from sphere_triax.simulation import simulate

pytestmark = [
    pytest.mark.mpi,
    pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="launches its own mpirun"),
]

SCENE = """
[loading]
final_strain = 0.03
steps = 3
[mesh]
size = 0.25
pole_size = 0.25
degree = 1
[output]
field_interval = 1
"""

# Runs the real command line with one fault injected on one rank.
WRAPPER = """
import errno, sys
from mpi4py import MPI
import sphere_triax.output as output
import sphere_triax.solver as solver

calls = {"write": 0, "solve": 0}
write, solve = output.atomic_write_text, solver.ParticleProblem.solve
fault = sys.argv.pop(1)

def failing_write(path, text):
    calls["write"] += 1
    if fault == "disk_full_rank0" and MPI.COMM_WORLD.rank == 0 and calls["write"] == 3:
        raise OSError(errno.ENOSPC, "No space left on device", str(path))
    return write(path, text)

def failing_solve(self):
    calls["solve"] += 1
    if fault == "memory_rank1" and MPI.COMM_WORLD.rank == 1 and calls["solve"] == 2:
        raise MemoryError("cannot allocate the factor")
    return solve(self)

output.atomic_write_text = failing_write
solver.ParticleProblem.solve = failing_solve
from sphere_triax.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    root = tmp_path_factory.mktemp("mpi_failure")
    (root / "s.toml").write_text(SCENE)
    (root / "wrapper.py").write_text(WRAPPER)
    (root / "afile").write_text("a file, not a folder\n")
    simulate(load_scene(root / "s.toml"))  # compiles the forms: the timed runs load them
    return root


def _mpirun2(root, *args):
    try:
        return subprocess.run(
            [*mpirun(), "-n", "2", sys.executable, *args],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=30,
        )
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"still running after 30 s (a rank hangs): {e.stderr!r}")


def _our_lines(proc):
    return [ln for ln in proc.stderr.splitlines() if ln.startswith("sphere-triax: error")]


@pytest.mark.parametrize(
    "fault,words",
    [
        ("disk_full_rank0", ("curves.csv", "No space left on device")),
        ("memory_rank1", ("rank 1 of 2", "MemoryError", "cannot allocate the factor")),
    ],
)
def test_failure_on_one_rank_ends_every_rank(workspace, fault, words):
    proc = _mpirun2(workspace, "wrapper.py", fault, "run", "s.toml", "--out", fault, "-q")
    assert proc.returncode != 0
    lines = _our_lines(proc)
    assert len(lines) == 1 and all(w in lines[0] for w in words), proc.stderr
    assert "Traceback" not in proc.stderr


def test_unwritable_out_is_refused_on_every_rank_before_meshing(workspace):
    proc = _mpirun2(workspace, "-m", "sphere_triax.cli", "run", "s.toml", "--out", "afile/out")
    assert proc.returncode == 2
    assert ours(proc.stderr) == [
        "sphere-triax: error: --out afile/out: cannot write there (Not a directory)"
    ]
    assert proc.stdout == ""  # no step table: nothing was meshed or solved
