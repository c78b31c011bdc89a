"""`sphere-triax study PRESET` runs its matrix through the batch machinery (batch.py): one
folder per run, DIR/manifest.json, MPI groups of --ranks-per-job, done runs skipped,
interrupted ones resumed from their checkpoints, failed ones only with --retry-failed, then
the fit.

The matrix here is study-like but tiny: a spec file laid out as a preset is (0.2 mm P2
elements, strain steps of 0.02) over 2 materials x the 1:1:1 loading, each run ended at
strain 0.04 (the model's impingement is at ~0.19): two reported steps, well under a second
per run once the forms exist. The in-process tests are rank-safe (they
also run under `mpirun -n 2`); the subprocess ones start their own mpirun. Nothing here
measures time: concurrency is read from the order of the job lines and the manifest's ranks.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import numpy as np
import pytest
from mpi4py import MPI

from conftest import make_shared_tmp, mpirun, on_every_rank
from sphere_triax import interrupt, simulation, stepping
from sphere_triax.cli import main
from sphere_triax.runs.spec import load_spec
from sphere_triax.scene import load_scene

NAMES = ["sy100_nu0.3_1-1-1", "sy200_nu0.3_1-1-1"]
FINAL_STRAIN = 0.04
# force_rtol as the paper preset: a resumed run must converge to the tolerance of the
# uninterrupted one (relative to the wall force of the checkpointed state)
TINY = """
[base]
mesh = {size = 0.2, pole_size = 0.2, symmetric = false, patch_refinement = false}
newton = {force_rtol = 1e-4, tangent = "exact"}
stepping = {max_strain_increment = 0.02, richardson = false, stiffening_limit = 0.0}
output = {field_interval = 0}
""" + "".join(
    f'\n[[point]]\nname = "{name}"\nmaterial = {{yield_stress = {sy}, poisson = 0.3}}\n'
    f"loading = {{rates = [1.0, 1.0, 1.0], final_strain = {FINAL_STRAIN}, steps = 2}}\n"
    for name, sy in zip(NAMES, (100.0, 200.0), strict=True)
)
# `sphere-triax study` in a subprocess (under mpirun)
MAIN = "import sys; from sphere_triax.cli import main; sys.exit(main(sys.argv[1:]))"

subprocess_only = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="launches its own mpirun")


@pytest.fixture
def tiny():
    """A shared folder holding tiny.toml, the spec of the tiny study."""
    root = make_shared_tmp()
    if MPI.COMM_WORLD.rank == 0:
        (root / "tiny.toml").write_text(TINY)
    MPI.COMM_WORLD.barrier()
    return root


def _study(capsys, root, *args):
    """`sphere-triax study ROOT/tiny.toml ...` in this process: (exit status, rank 0's
    stdout)."""
    status = main(["study", str(root / "tiny.toml"), *map(str, args)])
    out = capsys.readouterr().out
    return status, MPI.COMM_WORLD.bcast(out, root=0)


def _by_name(out):
    return {e["name"]: e for e in json.loads((out / "manifest.json").read_text())["jobs"]}


def _history(entry):
    return [h["status"] for h in entry["history"]]


def _curves(folder):
    return np.genfromtxt(folder / "curves.csv", delimiter=",", names=True)


def test_the_tiny_matrix_is_the_study_matrix_cut_short(tiny):
    spec = load_spec(tiny / "tiny.toml")
    assert [r.name for r in spec.runs] == [str(r.folder) for r in spec.runs] == NAMES
    for scene in (r.scene for r in spec.runs):
        assert scene.loading.final_strain == FINAL_STRAIN and scene.loading.steps == 2
        assert scene.mesh.size == 0.2 and not scene.stepping.richardson


def test_a_tiny_study_runs_through_the_manifest_and_a_rerun_skips_it(tiny, capsys):
    out = tiny / "study"
    status, stdout = _study(capsys, tiny, "--out", out)
    assert on_every_rank(status == 0), stdout
    doc = json.loads((out / "manifest.json").read_text())
    assert doc["statuses"]["completed"] == 2 and doc["ranks_per_job"] == 1
    assert doc["batch_file"] == str((tiny / "tiny.toml").resolve())
    entries = _by_name(out)
    assert list(entries) == NAMES
    for name, entry in entries.items():
        assert entry["folder"] == name and entry["attempts"] == 1 and entry["ranks"] == 1
        assert _history(entry) == ["running", "completed"] and entry["resumed"] is False
        assert json.loads((out / name / "run.json").read_text())["status"] == "completed"
        assert _curves(out / name)["strain"][-1] == pytest.approx(FINAL_STRAIN, rel=1e-12)
    started = [ln for ln in stdout.splitlines() if ": started (rank" in ln]
    assert len(started) == 2 and all(ln.startswith("study: [") for ln in started)
    table = json.loads((out / "table1" / "table1.json").read_text())
    assert sorted(m["yield_stress"] for m in table["materials"]) == [100.0, 200.0]

    mtimes = [(out / n / "run.json").stat().st_mtime_ns for n in NAMES]
    status, stdout = _study(capsys, tiny, "--out", out)
    assert on_every_rank(status == 0), stdout
    assert all(f"study: {n}: done before, skipped" in stdout for n in NAMES), stdout
    assert ": started (" not in stdout
    again = _by_name(out)
    assert all(again[n]["attempts"] == 1 and _history(again[n]) == ["running", "completed"]
               for n in NAMES)  # fmt: skip
    assert [(out / n / "run.json").stat().st_mtime_ns for n in NAMES] == mtimes


def test_an_interrupted_study_run_resumes_from_its_checkpoint(tiny, capsys, monkeypatch):
    """The sy200 run is stopped as SIGTERM would stop it (interrupt.collective says so once
    its first reported step is measured, so the stepping stops before its second sub-step):
    the study exits 143 without fitting; the same command skips the done run, resumes the
    interrupted one from its checkpoint, and ends on the curve of an uninterrupted run of
    the same scene."""
    out = tiny / "interrupted"
    real_simulate, real_collective = simulation.simulate, interrupt.collective
    real_measure = stepping.measure
    calls = {"armed": False, "records": 0}

    def simulate(scene, *args, **kwargs):
        calls["armed"], calls["records"] = scene.material.yield_stress == 200.0, 0
        return real_simulate(scene, *args, **kwargs)

    def measure(*args, **kwargs):
        calls["records"] += 1
        return real_measure(*args, **kwargs)

    def collective(comm):
        if calls["armed"] and calls["records"] == 2:  # steps 0 and 1 are recorded
            return signal.SIGTERM.value
        return real_collective(comm)

    monkeypatch.setattr(stepping, "measure", measure)
    monkeypatch.setattr(simulation, "simulate", simulate)
    monkeypatch.setattr(interrupt, "collective", collective)
    status, stdout = _study(capsys, tiny, "--out", out)
    assert on_every_rank(status == 143), stdout
    assert not (out / "table1").exists()
    entries = _by_name(out)
    assert [entries[n]["status"] for n in NAMES] == ["completed", "interrupted"]
    assert entries[NAMES[1]]["reason"].startswith("interrupted by SIGTERM at strain 0.02;")
    assert (out / NAMES[1] / "checkpoint.h5").is_file()
    assert "stopped by SIGTERM: the same command continues" in stdout.splitlines()[-1]

    monkeypatch.setattr(simulation, "simulate", real_simulate)
    monkeypatch.setattr(interrupt, "collective", real_collective)
    monkeypatch.setattr(stepping, "measure", real_measure)
    status, stdout = _study(capsys, tiny, "--out", out)
    assert on_every_rank(status == 0), stdout
    assert f"study: {NAMES[0]}: done before, skipped" in stdout
    entries = _by_name(out)
    assert entries[NAMES[0]]["attempts"] == 1
    resumed = entries[NAMES[1]]
    assert resumed["status"] == "completed" and resumed["resumed"] is True
    assert resumed["attempts"] == 2
    assert _history(resumed) == ["running", "interrupted", "running", "completed"]
    # the same scene run straight through, outside the study (here, on every rank)
    reference, _ = real_simulate(load_spec(tiny / "tiny.toml").runs[1].scene)
    forces = _curves(out / NAMES[1])
    expected = np.array([r.force for r in reference.records])
    got = np.column_stack([forces["F_x"], forces["F_y"], forces["F_z"]])
    # 1e-8 of the largest force: the resumed run may have run on another process count
    assert on_every_rank(got.shape == expected.shape)
    assert on_every_rank(np.abs(got - expected).max() <= 1e-8 * np.abs(expected).max())


def test_a_failed_study_run_is_retried_only_on_request(tiny, capsys, monkeypatch):
    out = tiny / "failed"
    real_simulate = simulation.simulate

    def simulate(scene, *args, **kwargs):
        if scene.material.yield_stress == 200.0:
            raise RuntimeError("injected failure")
        return real_simulate(scene, *args, **kwargs)

    monkeypatch.setattr(simulation, "simulate", simulate)
    status, stdout = _study(capsys, tiny, "--out", out)
    assert on_every_rank(status == 1), stdout
    entries = _by_name(out)
    assert entries[NAMES[1]]["status"] == "failed"
    assert entries[NAMES[1]]["reason"] == "RuntimeError: injected failure"
    assert f"study: 1 run did not complete: {NAMES[1]}" in stdout
    table = json.loads((out / "table1" / "table1.json").read_text())  # the run that worked
    assert [m["yield_stress"] for m in table["materials"]] == [100.0]

    monkeypatch.setattr(simulation, "simulate", real_simulate)
    status, stdout = _study(capsys, tiny, "--out", out)  # without --retry-failed: nothing runs
    assert on_every_rank(status == 1), stdout
    assert "skipped (give --retry-failed)" in stdout and ": started (" not in stdout
    status, stdout = _study(capsys, tiny, "--out", out, "--retry-failed")
    assert on_every_rank(status == 0), stdout
    entries = _by_name(out)
    assert entries[NAMES[1]]["status"] == "completed" and entries[NAMES[1]]["attempts"] == 2
    assert entries[NAMES[0]]["attempts"] == 1
    table = json.loads((out / "table1" / "table1.json").read_text())
    assert sorted(m["yield_stress"] for m in table["materials"]) == [100.0, 200.0]


def test_a_study_refuses_a_folder_holding_another_scenes_run(tiny, capsys):
    """A run folder of the study that holds a completed run of another scene is refused
    (one line, exit 2), not replaced."""
    out = tiny / "other"
    status, _ = _study(capsys, tiny, "--out", out)
    assert on_every_rank(status == 0)
    text = (out / NAMES[0] / "scene.toml").read_text()
    MPI.COMM_WORLD.barrier()
    if MPI.COMM_WORLD.rank == 0:
        (out / NAMES[0] / "scene.toml").write_text(
            text.replace("poisson = 0.3\n", "poisson = 0.35\n")
        )
    MPI.COMM_WORLD.barrier()
    before = (out / NAMES[0] / "curves.csv").read_bytes()
    status = main(["study", str(tiny / "tiny.toml"), "--out", str(out)])
    err = capsys.readouterr().err
    if MPI.COMM_WORLD.rank == 0:
        ok = err.count("\n") == 1 and "holds a completed run of another scene" in err
    else:
        ok = err == ""
    assert on_every_rank(status == 2)
    assert on_every_rank(ok), err
    assert on_every_rank((out / NAMES[0] / "curves.csv").read_bytes() == before)


# ------------------------------------------------------------------------------ MPI
def _mpirun_study(tmp_path, *args, richardson=False):
    text = TINY.replace("richardson = false", f"richardson = {str(richardson).lower()}")
    (tmp_path / "tiny.toml").write_text(text)
    proc = subprocess.run(
        [*mpirun(), "-n", "2", sys.executable, "-c", MAIN, "study", "tiny.toml", *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,  # a hang, not a speed limit: the study takes seconds
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return proc


@pytest.mark.mpi
@subprocess_only
def test_two_ranks_run_two_study_jobs_at_once(tmp_path):
    out = tmp_path / "s"
    proc = _mpirun_study(tmp_path, "--out", str(out))
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("study: ")]
    assert lines[0] == ("study: 2 jobs, 2 at a time (ranks_per_job = 1 of 2 processes); 2 to run")
    # both started before either finished, each on its own rank; only rank 0 prints
    assert ": started (rank " in lines[1] and ": started (rank " in lines[2], lines
    assert sum(": started (" in ln for ln in lines) == 2
    entries = _by_name(out)
    assert sorted(e["world_ranks"] for e in entries.values()) == [[0], [1]]
    assert all(e["status"] == "completed" and e["ranks"] == 1 for e in entries.values())
    assert (out / "table1" / "table1.json").is_file()


@pytest.mark.mpi
@subprocess_only
def test_two_rank_study_jobs_split_again_for_richardson(tmp_path):
    """--ranks-per-job 2 with stepping.richardson: each job's two processes split again into
    the coarse and the fine run (simulation.simulate); the extrapolated forces are those
    of the same pair run here on one process, one run after the other."""
    out = tmp_path / "r"
    _mpirun_study(tmp_path, "--out", str(out), "--ranks-per-job", "2", richardson=True)
    entries = _by_name(out)
    assert all(e["world_ranks"] == [0, 1] and e["ranks"] == 2 for e in entries.values())
    assert all(e["status"] == "completed" for e in entries.values())
    scene = load_scene(out / NAMES[1] / "scene.toml")
    assert scene.stepping.richardson
    serial, _ = simulation.simulate(scene)
    curves = _curves(out / NAMES[1])
    expected = np.array([r.force_estimate for r in serial.records])
    got = np.column_stack([curves["F_x_est"], curves["F_y_est"], curves["F_z_est"]])
    # each half is a serial run: the same numbers up to round-off
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
