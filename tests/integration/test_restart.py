"""Checkpoint and restart, and SIGINT/SIGTERM.

A run is killed (SIGKILL) in the middle of a Newton solve, resumed with ``--resume``, and
its curves compared with those of an uninterrupted run of the same scene: equal to 1e-10
(relative to each column's largest value) at the same process count, and to 1e-8 when the
resume runs on 2 processes instead of 1 (a different partition changes the sums by
round-off only; measured ~1e-13). The scene has two load sub-steps per reported step and a
checkpoint every second one; the kill lands inside the second sub-step of reported step 4,
so the resume starts from a checkpoint older than the curves (which were ahead of it).
SIGTERM and SIGINT stop the run in a Newton solve, on every rank, with exit status 143 /
130, run.json 'interrupted' and no traceback; the resumed run again ends on the
uninterrupted curve, this time from a checkpoint taken in the middle of a reported interval.

Where a run stops is made deterministic by a wrapper of the command line that slows the
residual assembly down (or stalls it) in the sub-step that ends at a given strain, and
touches a marker file then: the signal is sent when the marker exists. The subprocess
timeouts only catch a hang; nothing is timed. The checkpoint's keying is checked on its
own against values known from the coordinates (written on 2 processes, read on 1).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from conftest import (
    coarse_uniaxial,
    mpirun,
    mpirun_is_openmpi,
    signal_ranks,
    small_scene_toml,
    stop_halfway_and_resume,
)
from sphere_triax.cli import main
from sphere_triax.run_folder import can_resume, existing_results
from sphere_triax.scene import MOVED_KEYS, RUN_FORMAT, load_scene

pytestmark = [
    pytest.mark.mpi,
    pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="launches its own processes"),
]

# Uniaxial and plastic (first yield at step 1), two sub-steps of 0.005 per reported step.
SCENE = small_scene_toml(
    0.05,
    5,
    {"size": 0.15, "degree": 2},
    stepping={"max_strain_increment": 0.005},
    output={"field_interval": 2, "checkpoint_interval": 2},
)
#: The sub-step to 0.04 (from 0.035: the second of reported step 4) is the slow one.
SLOW_AT = 0.04

# The real command line, with the residual slowed down (or stalled) in the sub-step that
# ends at the strain SLOW_AT.
WRAPPER = """
import os, sys, time
from sphere_triax import compat  # noqa: F401  (dolfinx_solver first)
import sphere_triax.newton as newton
import sphere_triax.solver as solver

slow_at = float(os.environ["SLOW_AT_STRAIN"])
pause = float(os.environ["SLOW_PAUSE"])
marker = os.environ["SLOW_MARKER"]
residual, solve = newton.NewtonSolver._assemble_residual, solver.ParticleProblem.solve
solving = []  # the problem whose Newton solve is running (its time says the sub-step)

def slow_residual(self, snes, x, b):
    problem = solving[-1]
    strain = problem.scene.loading.strain_at(problem.time / problem.scene.time_scale())
    if abs(strain - slow_at) < 1e-9:
        open(marker, "a").close()
        time.sleep(pause)
    return residual(self, snes, x, b)

def reporting_solve(self):
    solving.append(self)
    try:
        result = solve(self)
    finally:
        solving.pop()
    if result.interrupted:
        print(f"wrapper: Newton stopped by signal {result.interrupted}", file=sys.stderr)
    return result

# before any problem is built: SNES keeps the residual callback bound at construction
newton.NewtonSolver._assemble_residual = slow_residual
solver.ParticleProblem.solve = reporting_solve
from sphere_triax.cli import main
sys.exit(main(sys.argv[1:]))
"""

TIMEOUT = 600  # s: a hang detector only (a run of this scene takes a few seconds)


def _cli(*args, ranks=1, cwd=None):
    launcher = [*mpirun(), "-n", str(ranks)] if ranks > 1 else []
    return subprocess.run(
        [*launcher, sys.executable, "-m", "sphere_triax.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        cwd=cwd,
    )


def _start_slow(
    root: Path, out: Path, pause: float, scene: str = "s.toml", at: float = SLOW_AT, ranks=1
) -> tuple[subprocess.Popen, Path]:
    marker = root / f"{out.name}.slow"
    env = {
        **os.environ,
        "SLOW_AT_STRAIN": repr(at),
        "SLOW_PAUSE": str(pause),
        "SLOW_MARKER": str(marker),
    }
    launcher = [*mpirun(), "-n", str(ranks)] if ranks > 1 else []
    proc = subprocess.Popen(
        [*launcher, sys.executable, str(root / "wrapper.py")]
        + ["run", str(root / scene), "--out", str(out)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    return proc, marker


def _wait_for(marker: Path, proc: subprocess.Popen) -> None:
    """Until the run is inside the slow Newton solve (bounded: a hang fails the test)."""
    deadline = time.monotonic() + TIMEOUT
    while not marker.exists():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the run ended (status {proc.returncode}) before the slow step:\n{err}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("the run never reached the slow step")
        time.sleep(0.02)


def _curves(folder: Path) -> dict[str, np.ndarray]:
    with h5py.File(folder / "curves.h5") as f:
        return {k: f[k][()] for k in f if k != "wall_time"}


def _csv(folder: Path) -> np.ndarray:
    return np.genfromtxt(folder / "curves.csv", delimiter=",", names=True)


#: Integer counters of the solver: equal at the same process count; across counts a Newton
#: solve may end one iteration earlier or later, when its last residual lands within
#: round-off of the tolerance (the sums of a 2-rank assembly differ by ~1e-13).
COUNTERS = ("newton_its", "cutbacks", "failed_its")


def _largest_difference(a: dict, b: dict, across_counts: bool = False) -> float:
    """Largest difference of two curve sets, relative to each column's largest value; with
    ``across_counts`` the solver's counters are held to one iteration per row instead."""
    assert a.keys() == b.keys()
    worst = 0.0
    for k in a:
        assert a[k].shape == b[k].shape, k
        if across_counts and k in COUNTERS:
            assert np.abs(a[k] - b[k]).max() <= 1, (k, a[k], b[k])
            continue
        scale = max(float(np.max(np.abs(a[k]))), 1e-300)
        worst = max(worst, float(np.max(np.abs(a[k] - b[k]))) / scale)
    return worst


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """The scene, the wrapper, the uninterrupted run, and a run killed by SIGKILL inside
    the slow Newton solve (copied by the tests that resume it)."""
    root = tmp_path_factory.mktemp("restart")
    (root / "s.toml").write_text(SCENE)
    (root / "wrapper.py").write_text(WRAPPER)
    ref = _cli("run", root / "s.toml", "--out", root / "reference", "-q")
    assert ref.returncode == 0, ref.stderr
    proc, marker = _start_slow(root, root / "killed", pause=TIMEOUT)
    _wait_for(marker, proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == -signal.SIGKILL
    return root


def _killed_copy(root: Path, name: str) -> Path:
    out = root / name
    shutil.copytree(root / "killed", out)
    return out


def test_the_killed_run_left_consistent_files(workspace):
    killed = workspace / "killed"
    assert not (killed / "run.json").exists()  # killed: no summary
    assert (killed / "checkpoint.h5").is_file()
    rows_csv = _csv(killed).size
    with h5py.File(killed / "curves.h5") as f:
        rows_h5, status = f["step"].size, f.attrs["status"]
    assert status == "running"
    # steps 0-3 in both (the kill came inside step 4): curves.csv is never ahead of curves.h5
    assert rows_csv == rows_h5 == 4
    with h5py.File(killed / "checkpoint.h5") as f:
        checkpoint_step = json.loads(f["records"][()].tobytes())[-1]["step"]
    assert checkpoint_step in (0, 2)  # every 2nd step (0 if the cost budget skipped 2)


def test_resume_after_sigkill_ends_on_the_uninterrupted_curve(workspace):
    out = _killed_copy(workspace, "resumed")
    # stale temporaries of a kill during a write: removed by the resume
    stale = [out / "curves.h5.tmp", out / "checkpoint.h5.tmp", out / ".curves.csv.x1y2.tmp"]
    for p in stale:
        p.write_bytes(b"half written")
    run = _cli("run", workspace / "s.toml", "--out", out, "--resume", "-q")
    assert run.returncode == 0, run.stderr
    assert "Traceback" not in run.stderr
    reference = workspace / "reference"
    difference = _largest_difference(_curves(out), _curves(reference))
    assert difference <= 1e-10, difference
    assert _csv(out).size == _csv(reference).size == 6
    assert json.loads((out / "stages.json").read_text()) == json.loads(
        (reference / "stages.json").read_text()
    )
    summary = json.loads((out / "run.json").read_text())
    assert summary["status"] == "completed" and summary["reported_steps"] == 5
    assert [r["mpi_size"] for r in summary["resumes"]] == [1]
    assert not any(p.exists() for p in stale)
    assert not (out / "checkpoint.h5").exists()  # a completed run keeps no restart file
    # the fields: the killed run's file, and the resumed run's own segment
    fields = sorted(p.name for p in (out / "fields").iterdir())
    assert fields == ["fields.h5", "fields.xdmf", "fields_resume1.h5", "fields_resume1.xdmf"]
    assert not (out / "fields.partial").exists()
    # a second --resume: nothing to do, nothing touched
    before = (out / "curves.h5").read_bytes()
    again = _cli("run", workspace / "s.toml", "--out", out, "--resume", "-q")
    assert again.returncode == 0 and "nothing to resume" in again.stdout, again.stderr
    assert (out / "curves.h5").read_bytes() == before


def test_resume_on_two_processes_after_a_kill_on_one(workspace):
    out = _killed_copy(workspace, "resumed_2")
    run = _cli("run", workspace / "s.toml", "--out", out, "--resume", "-q", ranks=2)
    assert run.returncode == 0, run.stderr
    difference = _largest_difference(
        _curves(out), _curves(workspace / "reference"), across_counts=True
    )
    assert difference <= 1e-8, difference
    summary = json.loads((out / "run.json").read_text())
    assert summary["mpi_size"] == 2 and summary["resumes"][0]["mpi_size"] == 2


def test_resume_with_another_scene_is_refused_and_touches_nothing(workspace, capsys):
    out = _killed_copy(workspace, "other_scene")
    other = workspace / "other.toml"
    other.write_text(SCENE.replace("yield_stress = 100.0", "yield_stress = 150.0"))
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    status = main(["run", str(other), "--out", str(out), "--resume", "-q"])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and "differs" in err and "material.yield_stress" in err, err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_study_resumes_a_run_with_a_checkpoint_of_its_scene(workspace):
    killed = workspace / "killed"
    scene = load_scene(workspace / "s.toml")
    assert can_resume(killed, scene)
    other = dataclasses.replace(
        scene, material=dataclasses.replace(scene.material, yield_stress=150.0)
    )
    assert not can_resume(killed, other)
    assert not can_resume(workspace / "reference", scene)  # completed


@pytest.mark.parametrize("sig,status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_stops_newton_writes_the_state_and_the_resume_continues(workspace, sig, status):
    out = workspace / f"signal_{sig.name}"
    proc, marker = _start_slow(workspace, out, pause=0.2)
    _wait_for(marker, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == status, err
    assert "Traceback" not in err
    assert f"wrapper: Newton stopped by signal {sig.value}" in err  # inside the solve
    ours = [line for line in err.splitlines() if line.startswith("sphere-triax:")]
    assert len(ours) == 1 and f"interrupted by {sig.name}" in ours[0], err
    summary = json.loads((out / "run.json").read_text())
    assert summary["status"] == "interrupted" and summary["signal"] == sig.name
    assert summary["last_converged_step"] == 3 == _csv(out)["step"][-1]
    # the checkpoint holds the converged state inside step 4 (strain 0.035)
    assert summary["checkpoint"]["strain"] == pytest.approx(SLOW_AT - 0.005, rel=1e-12)
    with h5py.File(out / "curves.h5") as f:
        assert f.attrs["status"] == "interrupted" and f["step"].size == 4
    with h5py.File(out / "checkpoint.h5") as f:
        assert bool(f.attrs["started"]) and int(f.attrs["substeps"]) == 1
    assert (out / "fields" / "fields.xdmf").is_file() and (out / "stages.json").is_file()
    run = _cli("run", workspace / "s.toml", "--out", out, "--resume", "-q")
    assert run.returncode == 0, run.stderr
    difference = _largest_difference(_curves(out), _curves(workspace / "reference"))
    assert difference <= 1e-10, difference


@pytest.mark.parametrize("sig,status", [(signal.SIGTERM, 143), (signal.SIGUSR1, 138)])
def test_a_signal_to_the_job_stops_newton_on_both_ranks(workspace, sig, status):
    """The signal reaches both ranks; each stops its Newton solve at the same iteration (the
    allreduce in the SNES monitor) and the job ends with 128 + the signal. SIGUSR1 goes to
    mpirun, which forwards it (both launchers); SIGTERM too under mpich, whose mpirun
    forwards it, but to the ranks under Open MPI, whose mpirun answers SIGTERM with SIGKILL
    to the ranks about 0.2 s after a SIGTERM (interrupt.py): srun's way of sending it."""
    out = workspace / f"signal_2_ranks_{sig.name}"
    proc, marker = _start_slow(workspace, out, pause=0.2, ranks=2)
    _wait_for(marker, proc)
    if sig == signal.SIGTERM and mpirun_is_openmpi():
        signal_ranks(proc, sig)
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == status, err
    assert err.count(f"wrapper: Newton stopped by signal {sig.value}") == 2, err
    assert "Traceback" not in err
    summary = json.loads((out / "run.json").read_text())
    assert summary["status"] == "interrupted" and summary["mpi_size"] == 2
    run = _cli("run", workspace / "s.toml", "--out", out, "--resume", "-q")
    assert run.returncode == 0, run.stderr
    difference = _largest_difference(
        _curves(out), _curves(workspace / "reference"), across_counts=True
    )
    assert difference <= 1e-8, difference


def test_a_richardson_run_resumes_its_fine_run_and_reruns_the_coarse_one(workspace):
    """Killed in the fine run (its sub-step to 0.045: the coarse run has none there), the
    resume runs the coarse companion again and the fine run from its checkpoint; the
    extrapolated forces and their errors match the uninterrupted pair's."""
    scene = workspace / "richardson.toml"
    scene.write_text(SCENE.replace("[stepping]", "[stepping]\nrichardson = true"))
    ref = _cli("run", scene, "--out", workspace / "richardson_reference", "-q")
    assert ref.returncode == 0, ref.stderr
    out = workspace / "richardson"
    proc, marker = _start_slow(workspace, out, pause=TIMEOUT, scene=scene.name, at=0.045)
    _wait_for(marker, proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=TIMEOUT)
    assert _csv(out).size == 5  # steps 0-4
    run = _cli("run", scene, "--out", out, "--resume", "-q")
    assert run.returncode == 0, run.stderr
    curves, reference = _curves(out), _curves(workspace / "richardson_reference")
    assert {"F_z_est", "F_z_err"} <= curves.keys()
    assert np.all(np.isfinite(curves["F_z_est"]))
    difference = _largest_difference(curves, reference)
    assert difference <= 1e-10, difference


def test_field_segments_are_the_tools_files(tmp_path):
    from sphere_triax.run_folder import next_field_segment, remove_results

    fields = tmp_path / "fields"
    fields.mkdir()
    for name in ("fields.xdmf", "fields_resume1.xdmf", "fields_resume1.h5", "fields_resume2.h5"):
        (fields / name).write_text("tool")
    (fields / "fields_resume_notes.txt").write_text("the user's")
    assert next_field_segment(tmp_path) == 3
    assert "fields/fields_resume2.h5" in existing_results(tmp_path)
    remove_results(tmp_path)
    assert sorted(p.name for p in fields.iterdir()) == ["fields_resume_notes.txt"]
    assert next_field_segment(tmp_path) == 1


# ------------------------------------------------------------------ the checkpoint's keys
# u = (x + 2y + 3z, x y, z^2) and the history = functions of the quadrature points'
# coordinates: values that any correct restore reproduces whatever the partition was.
CHECKPOINT_SCRIPT = """
import sys
from sphere_triax import compat  # noqa: F401
from mpi4py import MPI
from sphere_triax import checkpoint
from sphere_triax.mesh import build_octant
from sphere_triax.records import LoadingState, StepRecord
from sphere_triax.scene import load_scene
from sphere_triax.solver import ParticleProblem
from test_restart import fill_known_values, known_records

scene = load_scene(sys.argv[1])
problem = ParticleProblem(scene, build_octant(scene, MPI.COMM_WORLD))
fill_known_values(problem)
state = problem.checkpoint()
loading = LoadingState(step=3, time=0.0125, dt=0.0025, started=True, newton_iterations=7,
                       substeps=1, cutbacks=2, wall_time=4.5)
loading.previous = type(state)(0.01, {"displacement": 0.5 * state.arrays["displacement"]})
data = checkpoint.gather_state(problem, checkpoint.StateLayout(problem), loading,
                               known_records(), [{"from_step": 1}])
if MPI.COMM_WORLD.rank == 0:
    checkpoint.write_file(sys.argv[2], data)
"""


def _known(x: np.ndarray) -> np.ndarray:
    return np.stack([x[0] + 2 * x[1] + 3 * x[2], x[0] * x[1], x[2] ** 2])


def fill_known_values(problem) -> None:
    """u and every history field set from the coordinates (used by the script above)."""
    import ufl
    from dolfinx import fem

    from sphere_triax import compat

    problem.u.interpolate(_known)
    x = ufl.SpatialCoordinate(problem.octant.mesh)
    exprs = {
        "plastic_metric": ufl.as_matrix([[x[i] + 10 * j for j in range(3)] for i in range(3)]),
        "equivalent_plastic_strain": x[0] + 2 * x[1] ** 2,
        "yielding": x[2],
    }
    for name, f in problem.history.items():
        points = compat.quadrature_points(f.function_space)
        f.interpolate(fem.Expression(exprs[name], points))


def known_records():
    from sphere_triax.records import StepRecord

    return [
        StepRecord(
            step=k,
            time=0.005 * k,
            displacement=np.array([0.0, 0.0, 0.1 / 3 * k]),
            force=np.array([0.0, np.nan, 1.0 / 7 * k]),
            newton_iterations=k,
            substeps=1,
            cutbacks=0,
            volume_ratio=1 - 1e-3 * k,
            max_penetration=1e-5,
            mean_penetration=1e-6,
            wall_time=0.1 * k,
            free_surface_fraction=0.9,
            plastic_volume_fraction=0.01,
            coalesced={"z-z": bool(k % 2)},
        )
        for k in range(3)
    ]


def test_a_checkpoint_written_on_two_processes_restores_on_one(tmp_path):
    from sphere_triax import checkpoint
    from sphere_triax.mesh import build_octant
    from sphere_triax.solver import ParticleProblem

    scene_file = tmp_path / "s.toml"
    scene_file.write_text(SCENE)
    path = tmp_path / "checkpoint.h5"
    script = tmp_path / "write_checkpoint.py"
    script.write_text(CHECKPOINT_SCRIPT)
    here = Path(__file__).parent  # this module (the script imports it) and conftest beside it
    path_entries = [str(here), str(here.parent), os.environ.get("PYTHONPATH", "")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in path_entries if p)}
    proc = subprocess.run(
        [*mpirun(), "-n", "2", sys.executable, str(script), str(scene_file), str(path)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    with h5py.File(path) as f:
        assert f.attrs["mpi_size"] == 2

    scene = load_scene(scene_file)
    problem = ParticleProblem(scene, build_octant(scene, MPI.COMM_WORLD))
    expected = ParticleProblem(scene, build_octant(scene, MPI.COMM_WORLD))
    fill_known_values(expected)
    restart = checkpoint.restore(path, problem)
    assert np.allclose(problem.u.x.array, expected.u.x.array, rtol=0, atol=1e-14)
    assert problem.u_start is None  # the radial return
    for name, f in problem.history.items():
        assert np.allclose(f.x.array, expected.history[name].x.array, rtol=0, atol=1e-14), name
    loading = restart.loading
    assert (loading.step, loading.started, loading.substeps, loading.cutbacks) == (3, True, 1, 2)
    assert (loading.time, loading.dt, loading.wall_time) == (0.0125, 0.0025, 4.5)
    assert loading.newton_iterations == 7 and loading.previous.time == 0.01
    assert np.allclose(loading.previous.arrays["displacement"], 0.5 * expected.u.x.array)
    assert problem.time == 0.0125
    assert restart.mpi_size == 2 and restart.resumes == [{"from_step": 1}]
    for got, want in zip(restart.records, known_records(), strict=True):
        assert got.force[2] == want.force[2] and np.isnan(got.force[1])  # bit for bit
        assert got.coalesced == want.coalesced and got.volume_ratio == want.volume_ratio

    # the same checkpoint, its vertices moved by 1e-6 mm: another mesh, refused
    with h5py.File(path, "r+") as f:
        f["cells/vertices"][0, 0, 0] += 1e-6
    with pytest.raises(checkpoint.CheckpointError, match="another mesh"):
        checkpoint.restore(path, problem)


def _wall_forces(outcome) -> np.ndarray:
    return np.array([r.force[2] for r in outcome.records])


def test_a_run_with_the_stiffening_control_resumes_on_its_uninterrupted_curve(
    shared_tmp, signal_after, monkeypatch
):
    """stepping.stiffening_limit sizes the next sub-step from the force rate of the last
    two converged sub-steps (stepping.py); the checkpoint keeps that rate. Uniaxial from
    contact, limited to 1.1, with the wall force read as F exp(F / 5 N) (a stiffening the
    control acts on, where the plain uniaxial curve, F ~ strain^1.5 then ~ strain, is one
    it leaves alone), so the control shortens most sub-steps: a run stopped by a signal
    halfway and resumed takes the same sub-steps and ends on the uninterrupted forces
    (without the saved rate the sub-step after the resume's first would not be capped)."""
    from sphere_triax.measurements import ParticleMeasurements  # noqa: PLC0415

    plain = ParticleMeasurements.wall_forces
    monkeypatch.setattr(
        ParticleMeasurements, "wall_forces", lambda self: (f := plain(self)) * np.exp(f / 5.0)
    )
    scene = coarse_uniaxial(0.04, 2, max_strain_increment=0.01, stiffening_limit=1.1)
    reference, _, resumed = stop_halfway_and_resume(scene, shared_tmp / "stiffening", signal_after)
    substeps = [r.substeps for r in reference.records]
    assert sum(substeps) > 4  # the control shortened sub-steps (4 at the nominal 0.01)
    assert [r.substeps for r in resumed.records] == substeps
    assert np.allclose(_wall_forces(resumed), _wall_forces(reference), rtol=1e-9, atol=1e-9)


def as_format_1(text: str, drop: str | None = None) -> str:
    """A resolved scene as the tool wrote it in run-folder format 1: Newton, stepping and
    return-map keys under their old names in one [solver] section; without key ``drop``."""
    data = tomllib.loads(text)
    old = {new: old for old, new in MOVED_KEYS.items()}
    solver = {}
    for section in ("newton", "stepping", "constitutive"):
        for key, value in data.pop(section).items():
            solver[old[f"{section}.{key}"].partition(".")[2]] = value
    data["solver"] = solver
    lines = []
    for section, table in data.items():
        lines.append(f"[{section}]")
        for key, value in table.items():
            if key != drop and not isinstance(value, dict):
                lines.append(f"{key} = {json.dumps(value)}")
        for key, value in table.items():
            if isinstance(value, dict):
                lines.append(f"[{section}.{key}]")
                lines += [f"{k} = {json.dumps(v)}" for k, v in value.items()]
    return "\n".join(lines) + "\n"


def test_a_run_folder_of_format_1_resumes(shared_tmp, signal_after):
    """A run folder of format 1 (no "format" in run.json, no run_format in the checkpoint)
    records its scene with the [solver] section, and one written before a key existed
    without it (here: stiffening_limit): it reads as the run it was, without the control
    (scene.FORMAT_1_VALUES), so it resumes a scene that names stiffening_limit = 0 in
    [stepping], from the command line's check (run_folder) to the checkpoint's, and ends on
    the uninterrupted forces; it is refused for a scene with the control on (1.25), which is
    another run, and so is one whose recorded scene differs in a value."""
    from sphere_triax.checkpoint import CheckpointError  # noqa: PLC0415
    from sphere_triax.run_folder import prepare_run_folder, scene_digest  # noqa: PLC0415
    from sphere_triax.simulation import simulate  # noqa: PLC0415

    scene = coarse_uniaxial(0.04, 2, stiffening_limit=0.0)
    reference, _ = simulate(scene)
    half = signal_after.calls // 2

    def stopped_run(name, edit, scene=scene):
        """The run stopped halfway, its folder made format 1 and its recorded scenes
        edited by ``edit``."""
        out = shared_tmp / name
        signal_after.calls, signal_after.stop = 0, half
        stopped, _ = simulate(scene, out)
        assert stopped.interrupted
        signal_after.stop = None
        if MPI.COMM_WORLD.rank == 0:
            with h5py.File(out / "checkpoint.h5", "r+") as f:
                assert f.attrs["run_format"] == RUN_FORMAT
                text = edit(f.attrs["scene"])
                f.attrs["scene"], f.attrs["scene_sha256"] = text, scene_digest(text)
                del f.attrs["run_format"]
            (out / "scene.toml").write_text(text)
            summary = json.loads((out / "run.json").read_text())
            assert summary.pop("format") == RUN_FORMAT
            (out / "run.json").write_text(json.dumps(summary))
        MPI.COMM_WORLD.barrier()
        return out

    def without_key(text):
        old = as_format_1(text, drop="stiffening_limit")
        assert "[solver]" in old and "stiffening_limit" not in old
        return old

    out = stopped_run("old", without_key)
    mode = prepare_run_folder(out, overwrite=False, resume=True, scene=scene)
    assert mode == "resume"
    resumed, _ = simulate(scene, out, resume=True)
    assert resumed.completed
    got = np.array([r.force[2] for r in resumed.records])
    want = np.array([r.force[2] for r in reference.records])
    assert np.allclose(got, want, rtol=1e-9, atol=1e-9)
    resolved = (out / "scene.toml").read_text()
    assert "[stepping]" in resolved and "[solver]" not in resolved
    assert json.loads((out / "run.json").read_text())["format"] == RUN_FORMAT

    out = stopped_run(
        "other", lambda text: as_format_1(text).replace("poisson = 0.3\n", "poisson = 0.35\n")
    )
    with pytest.raises(CheckpointError, match="another scene"):
        simulate(scene, out, resume=True)

    controlled = coarse_uniaxial(0.04, 2, stiffening_limit=1.25)
    out = stopped_run("controlled", without_key, controlled)
    with pytest.raises(CheckpointError, match="another scene"):
        simulate(controlled, out, resume=True)
