"""`sphere-triax batch`: a matrix of tiny scenes run as jobs on MPI groups (mpirun -n 2,
ranks_per_job 1 and 2) and as SLURM array tasks run by hand; the manifest says what each
job did, and a rerun after SIGKILL or SIGINT runs only the unfinished jobs. Bad batch files
get exit 2 and one line, before anything is written.

The subprocess batches start from an empty form cache (XDG_CACHE_HOME in a temporary
folder), so their first two jobs compile the same forms at the same time in two groups.
Hangs and failures are injected by a wrapper around `simulate` (by job folder name); the
subprocess timeouts detect hangs, nothing here measures time."""

from __future__ import annotations

import fcntl
import json
import os
import signal
import stat
import subprocess
import sys
import time

import numpy as np
import pytest
from mpi4py import MPI

from conftest import (
    kill_job,
    make_shared_tmp,
    mpirun,
    mpirun_is_openmpi,
    on_every_rank,
    signal_ranks,
    small_scene_toml,
)
from sphere_triax.batch import RUN_LOCK, load_batch
from sphere_triax.cli import main
from sphere_triax.runs.overrides import job_name
from sphere_triax.scene import load_scene

# Uniaxial plastic P1 at 0.25 mm (the contact reaches the coarse facets past strain ~0.03):
# two reported steps of one sub-step each, about a second per job once the forms exist.
SCENE = small_scene_toml(
    0.1,
    2,
    {"size": 0.25, "pole_size": 0.25, "degree": 1},
    stepping={"max_strain_increment": 0.05, "max_cutbacks": 0},
    output={"field_interval": 1},
)

FOUR = """
base = "scene.toml"
ranks_per_job = {ranks}
[matrix]
"material.yield_stress" = [100.0, 200.0]
"loading.rates" = [[0.0, 0.0, 1.0], [0.0, 0.0, 0.5]]
"""
NAMES = [
    "material.yield_stress=100_loading.rates=0-0-1",
    "material.yield_stress=100_loading.rates=0-0-0.5",
    "material.yield_stress=200_loading.rates=0-0-1",
    "material.yield_stress=200_loading.rates=0-0-0.5",
]

# The real command line; HANG=NAME: every job but NAME waits before it starts until the
# process gets a signal (SIGKILL, or SIGINT/SIGTERM: then the run starts and stops at once);
# FAIL=NAME[:RANK]: job NAME raises on every rank of its group (or on RANK of the group
# only); AGREE=SECONDS: how long the ranks of a group wait for each other.
WRAPPER = """
import os, sys, time
from mpi4py import MPI
import sphere_triax.batch as batch
import sphere_triax.simulation as simulation
from sphere_triax import interrupt

real = simulation.simulate

def simulate(scene, out_dir=None, comm=MPI.COMM_WORLD, *args, **kwargs):
    name = os.path.basename(str(out_dir))
    if os.environ.get("HANG") and name != os.environ["HANG"]:
        while not interrupt.requested():
            time.sleep(0.05)
    job, _, rank = os.environ.get("FAIL", "").partition(":")
    if name == job and (not rank or comm.rank == int(rank)):
        raise RuntimeError(f"injected failure on rank {comm.rank}")
    return real(scene, out_dir, comm, *args, **kwargs)

simulation.simulate = simulate
batch.AGREE_TIMEOUT_S = float(os.environ.get("AGREE", batch.AGREE_TIMEOUT_S))
from sphere_triax.cli import main
sys.exit(main(sys.argv[1:]))
"""

subprocess_only = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="launches its own mpirun")
TIMEOUT = 600  # s; a batch here takes well under a minute: the limit only catches hangs


@pytest.fixture(scope="module")
def space(tmp_path_factory):
    root = tmp_path_factory.mktemp("batch")
    (root / "scene.toml").write_text(SCENE)
    (root / "wrapper.py").write_text(WRAPPER)
    for ranks in (1, 2):
        (root / f"four_{ranks}.toml").write_text(FOUR.format(ranks=ranks))
    (root / "cache").mkdir()  # an empty form cache for every subprocess batch of this module
    return root


def _env(space, **extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    env.update(XDG_CACHE_HOME=str(space / "cache"), **extra)
    return env


def _batch(space, n, *args, env=None, timeout=TIMEOUT):
    """`sphere-triax batch ...` under mpirun -n ``n`` (through the wrapper)."""
    try:
        return subprocess.run(
            [*mpirun(), "-n", str(n), sys.executable, "wrapper.py", "batch", *args],
            cwd=space,
            env=env or _env(space),
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"batch still running after {timeout} s: {e.stdout!r} {e.stderr!r}")


def _manifest(out):
    return json.loads((out / "manifest.json").read_text())


def _by_name(out):
    return {e["name"]: e for e in _manifest(out)["jobs"]}


def _curves(folder):
    return np.genfromtxt(folder / "curves.csv", delimiter=",", names=True)


def _history(entry):
    return [h["status"] for h in entry["history"]]


def _started(stdout):
    """Names of the jobs whose start the progress lines report, in order."""
    return [ln.split("] ", 1)[1].split(": ")[0] for ln in stdout.splitlines() if "started" in ln]


def _wait_for(out, statuses, proc, timeout=TIMEOUT):
    """Poll the manifest until it has ``statuses`` (the counts given); a timeout fails."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the batch ended early: {proc.communicate()}")
        try:
            counts = _manifest(out)["statuses"]
            if all(counts[k] == v for k, v in statuses.items()):
                return
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.2)
    pytest.fail(f"the manifest never reached {statuses}")


def _wait_for_lock(out, timeout=120):
    """Until no process holds the batch's run lock: the ranks of a killed mpirun are gone."""
    deadline = time.monotonic() + timeout
    with open(out / RUN_LOCK, "a+") as f:
        while True:
            try:
                fcntl.lockf(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB, 1, 0)
                fcntl.lockf(f.fileno(), fcntl.LOCK_UN, 1, 0)
                return
            except OSError:
                if time.monotonic() > deadline:
                    pytest.fail("a process of the killed batch still holds its lock")
                time.sleep(0.2)


def _start_hanging(space, out, *args):
    """The four-job batch under mpirun -n 2 in its own session, every job but the first
    hanging; returns once the first is done and two others run (the fourth waits)."""
    proc = subprocess.Popen(
        [*mpirun(), "-n", "2", sys.executable, "wrapper.py", "batch", "four_1.toml"]
        + ["--out", str(out), *args],
        cwd=space,
        env=_env(space, HANG=NAMES[0]),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    _wait_for(out, {"completed": 1, "running": 2, "pending": 1}, proc)
    return proc


# ------------------------------------------------------------------------- MPI batches
@pytest.mark.mpi
@subprocess_only
def test_four_jobs_run_two_at_a_time_and_match_a_plain_run(space):
    from sphere_triax.simulation import simulate

    assert not any((space / "cache").iterdir())  # the two groups compile every form
    out = space / "four"
    proc = _batch(space, 2, "four_1.toml", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    # Both groups started before either finished: they compiled the same forms at once.
    assert "started (rank 0)" in lines[1] + lines[2] and "started (rank 1)" in lines[1] + lines[2]
    assert lines[-1].startswith("batch: 4 jobs: 4 completed; manifest ")
    manifest = _manifest(out)
    assert [e["name"] for e in manifest["jobs"]] == NAMES
    assert manifest["statuses"] == {
        "pending": 0,
        "running": 0,
        "completed": 4,
        "stopped": 0,
        "failed": 0,
        "interrupted": 0,
    }
    forces = {}
    for entry in manifest["jobs"]:
        assert entry["attempts"] == 1 and entry["ranks"] == 1
        assert entry["wall_time_s"] > 0 and len(entry["git_sha"]) == 40
        folder = out / entry["folder"]
        assert json.loads((folder / "run.json").read_text())["status"] == "completed"
        assert (folder / "fields" / "fields.xdmf").is_file()  # written on the group's comm
        scene = load_scene(folder / "scene.toml")
        overrides = entry["overrides"]
        assert scene.material.yield_stress == overrides["material.yield_stress"]
        assert list(scene.loading.rates) == overrides["loading.rates"]
        forces[entry["name"]] = _curves(folder)["F_z"][-1]
    # The same scene run here, serially, outside the batch: the same forces (a group of
    # one process is a serial run).
    scene = load_scene(out / NAMES[2] / "scene.toml")
    outcome, _ = simulate(scene)
    assert outcome.records[-1].force[2] == pytest.approx(forces[NAMES[2]], rel=1e-10)
    # Twice the yield stress carries more load at the same strain (rates differ by wall
    # speed only: the same strain path, so the same curve).
    assert forces[NAMES[2]] > 1.2 * forces[NAMES[0]] > 0
    assert forces[NAMES[1]] == pytest.approx(forces[NAMES[0]], rel=1e-9)


@pytest.mark.mpi
@subprocess_only
def test_a_killed_batch_runs_only_its_unfinished_jobs_again(space):
    out = space / "killed"
    proc = _start_hanging(space, out)
    done = out / NAMES[0] / "run.json"
    mtime = done.stat().st_mtime_ns
    kill_job(proc, signal.SIGKILL)  # mpirun and every rank, as the scheduler kills a job
    proc.communicate(timeout=60)
    _wait_for_lock(out)
    before = _by_name(out)
    assert [before[n]["status"] for n in NAMES].count("running") == 2  # as the kill left it

    again = _batch(space, 2, "four_1.toml", "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert f"batch: {NAMES[0]}: done before, skipped" in again.stdout
    assert sorted(_started(again.stdout)) == sorted(NAMES[1:])
    after = _by_name(out)
    assert all(after[n]["status"] == "completed" for n in NAMES)
    assert done.stat().st_mtime_ns == mtime  # the done job was not run again
    assert after[NAMES[0]]["attempts"] == 1
    assert _history(after[NAMES[0]]) == ["running", "completed"]
    killed = [n for n in NAMES if before[n]["status"] == "running"]
    pending = [n for n in NAMES if before[n]["status"] == "pending"]
    for n in killed:
        assert after[n]["attempts"] == 2 and after[n]["resumed"] is False  # nothing to resume
        assert _history(after[n]) == ["running", "interrupted", "running", "completed"]
        assert after[n]["history"][1]["reason"] == "found running at the start of a rerun"
    assert len(pending) == 1 and after[pending[0]]["attempts"] == 1


@pytest.mark.mpi
@subprocess_only
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGUSR1])
def test_a_signal_interrupts_the_running_jobs_and_a_rerun_resumes_them(space, signum):
    """SIGINT (Ctrl-C), SIGTERM (SLURM's first word) or SIGUSR1 reaches the ranks; the
    running jobs stop at their last converged state, the pending one does not start, and
    the rerun resumes the interrupted jobs from their checkpoints. SIGUSR1 goes to mpirun,
    which forwards it (both launchers). SIGINT and SIGTERM go to mpirun's process group
    under mpich, whose mpirun forwards them; Open MPI's mpirun does not (it kills the ranks
    0.2 s later: interrupt.py), so there they go to the ranks, as srun would send them."""
    name = signal.Signals(signum).name
    out = space / f"signal_{name}"
    proc = _start_hanging(space, out)
    if signum == signal.SIGUSR1:
        proc.send_signal(signum)
    elif mpirun_is_openmpi():
        signal_ranks(proc, signum)
    else:
        os.killpg(proc.pid, signum)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signum, stderr
    assert f"stopped by {name}: the same command continues" in stdout.splitlines()[-1]
    assert "Traceback" not in stderr
    entries = _by_name(out)
    statuses = [entries[n]["status"] for n in NAMES]
    assert statuses == ["completed", "interrupted", "interrupted", "pending"]
    for n in NAMES[1:3]:
        assert entries[n]["reason"].startswith(f"interrupted by {name} at strain 0;")
        assert json.loads((out / n / "run.json").read_text())["status"] == "interrupted"
        assert (out / n / "checkpoint.h5").is_file()

    again = _batch(space, 2, "four_1.toml", "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert sorted(_started(again.stdout)) == sorted(NAMES[1:])
    entries = _by_name(out)
    assert [entries[n]["resumed"] for n in NAMES[1:]] == [True, True, False]
    assert _history(entries[NAMES[1]]) == ["running", "interrupted", "running", "completed"]
    # The walls' speed does not change a quasi-static curve: each resumed job must give the
    # curve of its uninterrupted twin (job 0 ran through; job 3 ran after the rerun began).
    for resumed, twin in ((NAMES[1], NAMES[0]), (NAMES[2], NAMES[3])):
        a, b = (_curves(out / n) for n in (resumed, twin))
        assert len(a) == len(b) == 3
        np.testing.assert_allclose(a["F_z"], b["F_z"], rtol=1e-9, atol=1e-12)


@pytest.mark.mpi
@subprocess_only
@pytest.mark.parametrize("ranks", [1, 2])
def test_failed_jobs_are_kept_apart_and_retried_on_request(space, ranks):
    """Newton given one iteration and no cutback stops the run; a Python exception on every
    rank of a group fails its job; the other jobs still run, the world is not aborted."""
    (space / f"fail_{ranks}.toml").write_text(
        f'base = "scene.toml"\nranks_per_job = {ranks}\n[matrix]\n'
        '"newton.max_iterations" = [25, 1]\n"material.yield_stress" = [100.0, 200.0]\n'
    )
    good, raising = (
        "newton.max_iterations=25_material.yield_stress=100",
        ("newton.max_iterations=25_material.yield_stress=200"),
    )
    newton = [f"newton.max_iterations=1_material.yield_stress={s}" for s in (100, 200)]
    out = space / f"fail_{ranks}"
    args = (f"fail_{ranks}.toml", "--out", str(out))
    proc = _batch(space, 2, *args, env=_env(space, FAIL=raising))
    assert proc.returncode == 1, proc.stderr
    entries = _by_name(out)
    assert entries[good]["status"] == "completed" and entries[good]["ranks"] == ranks
    assert entries[raising]["status"] == "failed"
    assert entries[raising]["reason"].startswith("RuntimeError: injected failure on rank 0")
    for n in newton:  # Newton gave up: stopped, at a strain
        assert entries[n]["status"] == "stopped"
        assert entries[n]["reason"].startswith("stopped at strain 0 (target 0.05): Newton did")
    assert "(not completed: " in proc.stdout.splitlines()[-1]

    skip = _batch(space, 2, *args)  # without --retry-failed: nothing runs
    assert skip.returncode == 1 and _started(skip.stdout) == []
    assert skip.stdout.count("skipped (give --retry-failed)") == 3
    mtime = (out / good / "run.json").stat().st_mtime_ns

    retry = _batch(space, 2, *args, "--retry-failed")
    assert retry.returncode == 1  # the Newton jobs fail again: their scene did not change
    assert sorted(_started(retry.stdout)) == sorted([raising, *newton])
    entries = _by_name(out)
    assert entries[raising]["status"] == "completed" and entries[raising]["attempts"] == 2
    assert all(entries[n]["status"] == "stopped" and entries[n]["attempts"] == 2 for n in newton)
    # A stopped run leaves a checkpoint: the retry continues from it (and stops again).
    assert [entries[n]["resumed"] for n in (raising, *newton)] == [False, True, True]
    assert entries[good]["attempts"] == 1
    assert (out / good / "run.json").stat().st_mtime_ns == mtime


@pytest.mark.mpi
@subprocess_only
def test_an_error_on_one_rank_of_a_group_ends_every_process(space):
    """Rank 1 of a two-rank group raises before the mesh; rank 0 waits in the mesh's
    collective call for ever, so the batch cannot go on: every process ends, one line."""
    out = space / "one_rank"
    proc = _batch(
        space,
        2,
        "four_2.toml",
        "--out",
        str(out),
        env=_env(space, FAIL=f"{NAMES[0]}:1", AGREE="2"),
        timeout=120,
    )
    assert proc.returncode != 0
    ours = [ln for ln in proc.stderr.splitlines() if ln.startswith("sphere-triax: error")]
    assert len(ours) == 1 and "did not follow within 2 s" in ours[0], proc.stderr
    assert "RuntimeError: injected failure on rank 1" in ours[0]


# ------------------------------------------------------------------------------ SLURM
@pytest.mark.mpi
@subprocess_only
def test_the_slurm_array_script_runs_one_job_per_task(space, tmp_path):
    out = tmp_path / "array"
    script = tmp_path / "array.sh"
    emit = subprocess.run(
        [sys.executable, "-m", "sphere_triax.cli", "batch", "four_1.toml", "--out", str(out)]
        + ["--emit-slurm", str(script)],
        cwd=space,
        env=_env(space),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert emit.returncode == 0, emit.stderr
    text = script.read_text()
    lines = text.splitlines()
    exe = os.path.join(os.path.dirname(sys.executable), "sphere-triax")
    assert lines[0] == "#!/bin/bash"
    assert "#SBATCH --array=0-3" in lines and "#SBATCH --ntasks=1" in lines
    assert f"#SBATCH --output={out}/slurm-%A_%a.out" in lines
    srun = [ln for ln in lines if ln.startswith("srun ")]
    assert srun == [
        f'srun {exe} batch {space / "four_1.toml"} --out {out} --job "$SLURM_ARRAY_TASK_ID"'
    ]
    assert script.stat().st_mode & stat.S_IXUSR
    assert _manifest(out)["statuses"]["pending"] == 4

    # An array task by hand: srun is a shim that runs the command on one process.
    shim = tmp_path / "bin"
    shim.mkdir()
    (shim / "srun").write_text('#!/bin/sh\nexec "$@"\n')
    (shim / "srun").chmod(0o755)

    def task(i):
        env = _env(space, SLURM_ARRAY_TASK_ID=str(i), PATH=f"{shim}:{os.environ['PATH']}")
        return subprocess.Popen(
            ["bash", str(script)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
        )

    first = task(2)
    stdout, stderr = first.communicate(timeout=TIMEOUT)
    assert first.returncode == 0, stderr
    entries = _by_name(out)
    assert [entries[n]["status"] for n in NAMES] == ["pending", "pending", "completed", "pending"]
    assert entries[NAMES[2]]["ranks"] == 1
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == [NAMES[2]]

    # Two tasks at once: both update the manifest (under its lock), neither update is lost.
    pair = [task(0), task(1)]
    for p in pair:
        _, stderr = p.communicate(timeout=TIMEOUT)
        assert p.returncode == 0, stderr
    entries = _by_name(out)
    assert [entries[n]["status"] for n in NAMES] == [*["completed"] * 3, "pending"]

    mtime = (out / NAMES[2] / "run.json").stat().st_mtime_ns
    again = task(2)
    stdout, _ = again.communicate(timeout=TIMEOUT)
    assert again.returncode == 0 and b"done before, skipped" in stdout
    assert (out / NAMES[2] / "run.json").stat().st_mtime_ns == mtime


def test_the_slurm_script_asks_for_ranks_per_job_tasks():
    root = make_shared_tmp()
    if MPI.COMM_WORLD.rank == 0:
        (root / "scene.toml").write_text(SCENE)
        (root / "b.toml").write_text(FOUR.format(ranks=4))
    MPI.COMM_WORLD.barrier()
    script = root / "job.sh"
    status = main(
        ["batch", str(root / "b.toml"), "--out", str(root / "o")]
        + [
            "--emit-slurm",
            str(script),
            "--retry-failed",
        ]
    )
    assert on_every_rank(status == 0)
    text = script.read_text()
    assert on_every_rank("#SBATCH --ntasks=4\n" in text and "--retry-failed --job" in text)


# --------------------------------------------------------------------------- in-process
def test_a_list_of_scene_files_runs_one_job_each(capsys):
    root = make_shared_tmp()
    comm = MPI.COMM_WORLD
    if comm.rank == 0:
        (root / "elastic.toml").write_text(SCENE.replace("yield_stress = 100.0", ""))
        (root / "more").mkdir()
        (root / "more" / "plastic.toml").write_text(SCENE)
        (root / "b.toml").write_text('scenes = ["elastic.toml", "more/plastic.toml"]\n')
    comm.barrier()
    status = main(["batch", str(root / "b.toml"), "--out", str(root / "o")])
    out = capsys.readouterr().out
    assert on_every_rank(status == 0)
    entries = _by_name(root / "o")
    assert on_every_rank(sorted(entries) == ["elastic", "plastic"])
    assert on_every_rank(all(e["status"] == "completed" for e in entries.values()))
    assert on_every_rank(load_scene(root / "o" / "elastic" / "scene.toml").plastic is False)
    assert on_every_rank(comm.rank > 0 or "2 jobs: 2 completed" in out)


def test_a_matrix_applies_to_each_listed_scene(tmp_path):
    (tmp_path / "a.toml").write_text(SCENE)
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.toml").write_text(SCENE.replace("final_strain = 0.1", ""))
    (tmp_path / "x.toml").write_text(
        'scenes = ["a.toml", "sub/b.toml"]\n[matrix.material]\npoisson = [0.3, 0.4]\n'
        "[matrix.newton.petsc_options]\nsnes_max_it = [40]\n"
    )
    batch = load_batch(tmp_path / "x.toml")
    assert [j.name for j in batch.jobs] == [
        "a_material.poisson=0.3_newton.petsc_options.snes_max_it=40",
        "a_material.poisson=0.4_newton.petsc_options.snes_max_it=40",
        "b_material.poisson=0.3_newton.petsc_options.snes_max_it=40",
        "b_material.poisson=0.4_newton.petsc_options.snes_max_it=40",
    ]
    assert [j.scene.material.poisson for j in batch.jobs] == [0.3, 0.4, 0.3, 0.4]
    assert all(j.scene.newton.petsc_options == {"snes_max_it": "40"} for j in batch.jobs)
    assert batch.notes == ()
    assert all(j.scene.material.yield_stress == 100.0 for j in batch.jobs)  # the base's
    # The base's given keys stay given: b.toml leaves final_strain to its default (0.2).
    assert [j.scene.loading.final_strain for j in batch.jobs] == [0.1, 0.1, 0.2, 0.2]
    assert batch.jobs[2].scene_file == (tmp_path / "sub" / "b.toml").resolve()


def test_old_key_names_in_a_batch_give_the_scenes_of_the_new_names(tmp_path):
    """A batch of old key names (its scene's [solver] section, its matrix's dotted keys)
    gives the scenes of the new names, with one note per key, once each; its jobs keep the
    names as given, so the folders of its earlier runs are found again."""
    (tmp_path / "old.toml").write_text(
        SCENE.replace("[stepping]", "[contact]\naugmented_lagrangian = false\n[solver]")
    )
    (tmp_path / "new.toml").write_text(SCENE)
    (tmp_path / "old.b.toml").write_text(
        'scenes = ["old.toml"]\n[matrix]\n"solver.max_strain_increment" = [0.05, 0.025]\n'
        "[matrix.solver.petsc_options]\nsnes_max_it = [40]\n"
    )
    (tmp_path / "new.b.toml").write_text(
        'scenes = ["new.toml"]\n[matrix]\n"stepping.max_strain_increment" = [0.05, 0.025]\n'
        "[matrix.newton.petsc_options]\nsnes_max_it = [40]\n"
    )
    old, new = load_batch(tmp_path / "old.b.toml"), load_batch(tmp_path / "new.b.toml")
    assert [j.scene for j in old.jobs] == [j.scene for j in new.jobs]
    assert [j.scene.stepping.max_strain_increment for j in old.jobs] == [0.05, 0.025]
    assert old.jobs[0].name == (
        "old_solver.max_strain_increment=0.05_solver.petsc_options.snes_max_it=40"
    )
    assert old.notes == (  # the scene's keys first, then the matrix's, once each
        "contact.augmented_lagrangian was removed (false is the only behaviour)",
        "solver.max_strain_increment is now stepping.max_strain_increment",
        "solver.max_cutbacks is now stepping.max_cutbacks",
        "solver.petsc_options is now newton.petsc_options",
    )
    assert new.notes == ()


def test_job_names_are_readable_safe_and_unique():
    rates = {"material.yield_stress": 200.0, "loading.rates": [1.0, 1.0, 0.5]}
    assert job_name(None, rates) == "material.yield_stress=200_loading.rates=1-1-0.5"
    assert job_name("a", {"newton.rtol": 1e-10}) == "a_newton.rtol=1e-10"
    assert job_name(None, {"material.young": 0.1 + 0.2}) == "material.young=0.30000000000000004"
    assert job_name("../x y", {}) == "_._x_y"
    assert job_name(None, {"newton.line_search": "bt"}) == "newton.line_search=bt"
    many = {"loading.output_strains": [round(0.001 * k, 3) for k in range(1, 200)]}
    other = {"loading.output_strains": [round(0.001 * k, 3) for k in range(1, 201)]}
    a, b = job_name(None, many), job_name(None, other)
    assert len(a) == len(b) == 150 and a != b


BAD = [
    ("unknown_key", {"b.toml": 'base = "s.toml"\nrank_per_job = 1\n'}, (), "unknown key"),
    ("not_a_scene_key", {"b.toml": '{base}[matrix]\n"material.yeld_stress" = [1.0]\n'}, (),
     "'yeld_stress' is not a key of [material]"),
    ("unknown_section", {"b.toml": '{base}[matrix]\n"materials.young" = [1.0]\n'}, (),
     "'materials' is not a scene section"),
    ("undotted_key", {"b.toml": '{base}[matrix]\nmaterial = [1.0]\n'}, (),
     "give a dotted scene key"),
    ("too_deep", {"b.toml": '{base}[matrix]\n"material.young.x" = [1.0]\n'}, (),
     "has no sub-keys"),
    ("bad_petsc_key", {"b.toml": '{base}[matrix]\n"newton.petsc_options.snse_max_it" = [1]\n'},
     (), "unknown PETSc option family 'snse'"),
    ("old_bad_petsc_key",
     {"b.toml": '{base}[matrix]\n"solver.petsc_options.snse_max_it" = [1]\n'}, (),
     "matrix: solver.petsc_options.snse_max_it: unknown PETSc option family 'snse'"),
    ("old_unknown_key", {"b.toml": '{base}[matrix]\n"solver.max_iterations" = [1]\n'}, (),
     "solver.max_iterations: unknown key ([solver] was split"),
    ("old_and_new_name",
     {"b.toml": '{base}[matrix]\n"solver.rtol" = [1e-9]\n"newton.rtol" = [1e-8]\n'}, (),
     'newton.rtol: the same scene key as solver.rtol'),
    ("removed_key_value",
     {"b.toml": '{base}[matrix]\n"contact.augmented_lagrangian" = [false, true]\n'}, (),
     "contact.augmented_lagrangian = true: removed (measured, not adopted: "
     "docs/decisions/removed-augmented-lagrangian.md); delete the key"),
    ("removed_key_in_scene",
     {"b.toml": 'scenes = ["x.toml"]\n', "x.toml": "[solver]\nconstitutive_substeps = 2\n"},
     (), "solver.constitutive_substeps = 2: removed"),
    ("old_and_new_in_scene",
     {"b.toml": 'scenes = ["x.toml"]\n',
      "x.toml": "[solver]\nrichardson = true\n[stepping]\nrichardson = false\n"},
     (), "stepping.richardson: given twice"),
    ("empty_matrix", {"b.toml": "{base}[matrix]\n"}, (), "[matrix] is empty"),
    ("no_matrix", {"b.toml": "{base}"}, (), "declares no point ([[point]], [[grid]] or [matrix])"),
    ("matrix_not_table", {"b.toml": '{base}matrix = 3\n'}, (), "matrix: must be a table"),
    ("empty_values", {"b.toml": '{base}[matrix]\n"material.young" = []\n'}, (),
     "must be a non-empty list"),
    ("values_not_list", {"b.toml": '{base}[matrix]\n"material.young" = 1.0\n'}, (),
     "must be a non-empty list"),
    ("flat_rates", {"b.toml": '{base}[matrix]\n"loading.rates" = [1.0, 1.0, 0.5]\n'}, (),
     "write a list of lists"),
    ("value_twice", {"b.toml": '{base}[matrix]\n"material.young" = [1e4, 10000.0]\n'}, (),
     "lists the value 10000 twice"),
    ("scene_rejects", {"b.toml": '{base}[matrix]\n"material.yield_stress" = [100.0, -5.0]\n'},
     (), "job material.yield_stress=-5: material.yield_stress: must be > 0, got -5.0"),
    ("scene_type", {"b.toml": '{base}[matrix]\n"mesh.degree" = [1, "two"]\n'}, (),
     "mesh.degree: must be an integer"),
    ("contradiction", {"b.toml": '{base}[matrix]\n"loading.output_strains" = [[0.05, 0.2]]\n'},
     (), "loading.output_strains: ends at 0.2, beyond loading.final_strain = 0.1"),
    ("base_and_scenes", {"b.toml": 'base = "s.toml"\nscenes = ["s.toml"]\n'}, (), "not both"),
    ("neither", {"b.toml": "ranks_per_job = 1\n"}, (), "no scenes"),
    ("missing_base", {"b.toml": 'base = "nope.toml"\n[matrix]\n"material.young" = [1.0]\n'},
     (), "nope.toml: scene file not found"),
    ("missing_in_list", {"b.toml": 'scenes = ["s.toml", "gone.toml"]\n'}, (),
     "gone.toml: scene file not found"),
    ("bad_base_scene", {"b.toml": 'scenes = ["x.toml"]\n', "x.toml": "[mesh]\nsize = -1.0\n"},
     (), "mesh.size: must be in"),
    ("scenes_empty", {"b.toml": "scenes = []\n"}, (), "must be a non-empty list"),
    ("same_stem", {"b.toml": 'scenes = ["s.toml", "d/s.toml"]\n', "d/s.toml": SCENE}, (),
     "would share the folder s"),
    ("ranks_zero", {"b.toml": '{base}ranks_per_job = 0\n[matrix]\n"material.young" = [1.0]\n'},
     (), "ranks_per_job: must be an integer >= 1"),
    ("ranks_not_dividing",
     {"b.toml": '{base}ranks_per_job = 3\n[matrix]\n"material.young" = [1e4]\n'}, (),
     "ranks_per_job = 3 does not divide"),
    ("missing_batch", {}, (), "b.toml: batch file not found"),
    ("not_toml", {"b.toml": "base = \n"}, (), "not valid TOML"),
    ("binary", {"b.toml": b"\x00\x01PK"}, (), "a binary file"),
    ("job_out_of_range", {"b.toml": '{base}[matrix]\n"material.young" = [1e4]\n'},
     ("--job", "5"), "--job 5: the batch has jobs 0 to 0"),
    ("out_is_a_file", {"b.toml": '{base}[matrix]\n"material.young" = [1e4]\n', "o": "x"}, (),
     "--out o: exists and is not a folder"),
    ("job_folder_is_a_file",
     {"b.toml": '{base}[matrix]\n"material.young" = [1e4]\n', "o/material.young=10000": "x"},
     (), "exists and is not a folder (job material.young=10000)"),
    ("emit_with_job", {"b.toml": '{base}[matrix]\n"material.young" = [1e4]\n'},
     ("--job", "0", "--emit-slurm", "x.sh"), "give it without --job"),
    ("too_big", {"b.toml": '{base}[matrix]\n"mesh.size" = [0.0001]\n"mesh.pole_size" = [1e-4]\n'},
     (), "too big to run"),
]  # fmt: skip


def _snapshot(root):
    return {str(p.relative_to(root)): p.is_file() and p.read_bytes() for p in root.rglob("*")}


def test_the_bad_input_table_is_large_and_its_ids_are_unique():
    assert len(BAD) >= 30 and len({c[0] for c in BAD}) == len(BAD)


@pytest.mark.parametrize("files,argv,words", [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_batch_input(tmp_path, monkeypatch, capsys, files, argv, words):
    (tmp_path / "s.toml").write_text(SCENE)
    for name, content in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content.replace("{base}", 'base = "s.toml"\n'))
    before = _snapshot(tmp_path)
    monkeypatch.chdir(tmp_path)
    status = main(["batch", "b.toml", "--out", "o", *argv])
    captured = capsys.readouterr()
    if MPI.COMM_WORLD.rank == 0:
        err = captured.err
        ok = err.count("\n") == 1 and err.startswith("sphere-triax: error: ") and words in err
        ok = ok and "Traceback" not in err and captured.out == ""
    else:
        err, ok = "", captured.err == ""
    assert on_every_rank(status == 2), status
    assert on_every_rank(ok), (err, words)
    assert on_every_rank(_snapshot(tmp_path) == before)  # nothing written, no folder made


def test_a_folder_with_a_completed_run_of_another_scene_is_refused(capsys):
    root = make_shared_tmp()
    comm = MPI.COMM_WORLD
    if comm.rank == 0:
        (root / "s.toml").write_text(SCENE)
        (root / "b.toml").write_text('base = "s.toml"\n[matrix]\n"material.young" = [1e4]\n')
    comm.barrier()
    assert on_every_rank(main(["batch", str(root / "b.toml"), "--out", str(root / "o")]) == 0)
    if comm.rank == 0:  # the base scene changes under the finished batch
        (root / "s.toml").write_text(SCENE.replace("100.0", "150.0"))
    comm.barrier()
    capsys.readouterr()
    status = main(["batch", str(root / "b.toml"), "--out", str(root / "o")])
    err = capsys.readouterr().err
    assert on_every_rank(status == 2)
    assert on_every_rank(comm.rank > 0 or "holds a completed run of another scene" in err)
