"""Progress output (progress.py): on a terminal a tqdm bar (a run: strain, forces, Newton
iterations, ETA; a batch or study: jobs finished of those to run), otherwise plain lines
without a carriage return; `-q` prints neither, and only rank 0 prints.

A terminal is faked by a stream whose isatty() is True; the forces the bar must show are
read back from the run's curves.csv. The in-process tests give every rank such a stream,
so under `mpirun -n 2` they check that rank 1 prints nothing (rank-safe: reduced asserts).
"""

from __future__ import annotations

import io
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from conftest import VENV_BIN, make_shared_tmp, mpirun, on_every_rank, small_scene_toml
from sphere_triax import batch
from sphere_triax.cli import main
from sphere_triax.progress import force_text
from sphere_triax.scene import Scene

# Uniaxial plastic P1 at 0.25 mm: two reported steps of one sub-step each (seconds).
SCENE = small_scene_toml(
    0.1,
    2,
    {"size": 0.25, "pole_size": 0.25, "degree": 1},
    stepping={"max_strain_increment": 0.05},
    output={"field_interval": 0},
)
SUBSTEP_LINE = re.compile(r"^step \d+ strain [0-9.]+: converged \(reason -?\d+\) in \d+ Newton")
ETA = re.compile(r"\d\d:\d\d<(\d\d:\d\d|\?)")  # tqdm's elapsed<remaining


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def _run(monkeypatch, stream, *extra):
    """`sphere-triax run` of SCENE with ``stream`` as stderr; (status, text, folder)."""
    root = make_shared_tmp()
    if MPI.COMM_WORLD.rank == 0:
        (root / "s.toml").write_text(SCENE)
    MPI.COMM_WORLD.barrier()
    monkeypatch.setattr(sys, "stderr", stream)
    status = main(["run", str(root / "s.toml"), "--out", str(root / "out"), *extra])
    monkeypatch.undo()
    return status, stream.getvalue(), root / "out"


def _last_forces(folder: Path):
    curves = np.genfromtxt(folder / "curves.csv", delimiter=",", names=True)
    return [curves[c][-1] for c in ("F_x", "F_y", "F_z")], curves["strain"][-1]


def test_run_on_a_terminal_shows_a_bar_with_strain_forces_newton_and_eta(monkeypatch):
    status, text, out = _run(monkeypatch, FakeTerminal())
    assert on_every_rank(status == 0)
    forces, strain = _last_forces(out)
    if MPI.COMM_WORLD.rank == 0:
        states = [s for s in text.split("\r") if "%|" in s]
        bar = states[-1].splitlines()[0] if states else ""  # its last state, as it closed
        ok = (
            "\r" in text
            and f"strain {strain:.4f} step 2/2" in bar
            and f"F {force_text(forces)} N" in bar
            and re.search(r"Newton \d+", bar) is not None
            and ETA.search(bar) is not None
            and bar.lstrip().startswith("100%")
            and not any(SUBSTEP_LINE.match(ln) for ln in text.splitlines())  # the bar's job
            and "octant:" in text  # other log lines are written above the bar
        )
    else:
        ok = text == ""
    assert on_every_rank(ok), text
    assert on_every_rank(forces[2] > 0)  # the bar showed a real force, not an empty row


def test_run_without_a_terminal_prints_plain_lines(monkeypatch):
    status, text, _ = _run(monkeypatch, io.StringIO())
    assert on_every_rank(status == 0)
    if MPI.COMM_WORLD.rank == 0:
        lines = text.splitlines()
        substeps = [ln for ln in lines if SUBSTEP_LINE.match(ln)]
        ok = (
            [ln.split(":")[0] for ln in substeps]
            == ["step 1 strain 0.050000", "step 2 strain 0.100000"]
            and "\r" not in text
            and "%|" not in text
        )
    else:
        ok = text == ""
    assert on_every_rank(ok), text


def test_quiet_prints_neither_bar_nor_lines(monkeypatch):
    status, text, _ = _run(monkeypatch, FakeTerminal(), "-q")
    assert on_every_rank(status == 0)
    assert on_every_rank(text == ""), text


def _coordinate(monkeypatch, stderr):
    """Two jobs run by hand through rank 0's Coordinator (no FEM): started, done,
    started, failed; returns (stdout, stderr, manifest entries)."""
    out = Path(tempfile.mkdtemp(prefix="sphere-triax-progress-"))  # this rank's own
    jobs = batch.batch_of_scenes({"a": Scene(), "b": Scene()})
    plan = batch.plan_batch(jobs, out, 1)
    stdout = io.StringIO()
    monkeypatch.setattr(sys, "stdout", stdout)
    monkeypatch.setattr(sys, "stderr", stderr)
    try:
        coordinator = batch.Coordinator(plan, MPI.COMM_SELF, label="study")
        result = dict(status="completed", reason=None, wall_time_s=1.0, resumed=False, signal=0)
        first = coordinator.handle(0, None)
        second = coordinator.handle(0, {**result, "index": 0})
        last = coordinator.handle(0, {**result, "index": 1, "status": "failed", "reason": "boom"})
        text, status = coordinator.summary()
        coordinator.progress.summary(text)
    finally:
        monkeypatch.undo()
        batch.release_run_lock(plan.out)
    assert (first, second, last, status) == (0, 1, None, 1)
    return stdout.getvalue(), stderr.getvalue(), batch.read_manifest(plan.out)


def test_jobs_progress_on_a_terminal_counts_finished_jobs(monkeypatch):
    stdout, stderr, entries = _coordinate(monkeypatch, FakeTerminal())
    states = [s.strip() for s in stderr.split("\r") if s.strip()]
    assert states[0].endswith("study: 0/2 jobs")
    assert any(s.endswith("study: 1/2 jobs (1 running, 1 completed)") for s in states), states
    assert states[-1].endswith("study: 2/2 jobs (1 completed, 1 failed)") and "100%" in states[-1]
    lines = stdout.splitlines()
    assert lines[0] == "study: [1/2] a: started (rank 0)"
    assert "study: a: completed in 1.0 s (1 of 2 finished)" in lines
    assert "study: b: failed in 1.0 s: boom (2 of 2 finished)" in lines
    assert lines[-1].startswith("study: 2 jobs: 1 completed, 1 failed (not completed: b;")
    assert entries["a"]["world_ranks"] == [0] and entries["b"]["status"] == "failed"


def test_jobs_progress_without_a_terminal_is_plain_lines(monkeypatch):
    stdout, stderr, _ = _coordinate(monkeypatch, io.StringIO())
    assert stderr == "" and "\r" not in stdout
    assert stdout.count(": started (rank 0)") == 2 and "(2 of 2 finished)" in stdout


@pytest.mark.mpi
@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="launches its own mpirun")
def test_only_rank_0_prints_under_mpirun(tmp_path):
    (tmp_path / "s.toml").write_text(SCENE)
    proc = subprocess.run(
        [*mpirun(), "-n", "2", str(VENV_BIN / "sphere-triax"), "run", "s.toml", "--out", "o"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,  # a hang, not a speed limit
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    assert [ln.split(":")[0] for ln in lines if SUBSTEP_LINE.match(ln)] == [
        "step 1 strain 0.050000",
        "step 2 strain 0.100000",
    ], proc.stderr
    assert sum(ln.startswith("octant:") for ln in lines) == 1
    assert proc.stdout.count("completed: strain 0.1 reached; results in o") == 1
