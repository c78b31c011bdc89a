"""Batches of runs on MPI and SLURM: a matrix of scene overrides (or a list of scenes), one
job per combination, one result folder per job, and ``DIR/manifest.json`` saying what each
job did. The scheduling is MPI's and SLURM's, not ours:

- under ``mpirun -n N`` the world communicator is split into N / ranks_per_job groups, and
  each group runs jobs on its sub-communicator, taking the next one from world rank 0 when
  it is free (a queue in a thread of rank 0, which also writes the manifest: one writer);
- ``--emit-slurm FILE`` writes a job array, one task per job (``--job INDEX``); concurrent
  tasks update the manifest under a file lock (``DIR/manifest.lock``, fcntl.flock).

A job that fails (Newton gives up, a Python exception on the ranks of its group) is marked
``failed`` with the reason and the batch goes on; an error that only some ranks of a group
saw ends every process (MPI_Abort), since the others may wait in a collective call for ever.
SIGINT, SIGTERM and SIGUSR1 (interrupt.py) stop the running jobs at their last converged state on
every rank; they are marked ``interrupted`` and no further job starts. A rerun skips the
done jobs (run.json ``completed`` for the same resolved scene), resumes the interrupted and
killed ones from their checkpoints (run_folder.can_resume; from the start when there is
none) and runs the pending ones; the failed ones only with ``--retry-failed``.
``DIR/batch.lock`` (POSIX record locks) keeps two batches, or a batch and SLURM tasks, from
running the same jobs at once, so a job found ``running`` in the manifest is known to have
been killed (SIGKILL). DOLFINx is imported only to run jobs: reading, checking and planning
a batch is pure Python. A batch file is a spec (runs/spec.py); ``study PRESET`` runs the
preset's spec the same way. World rank 0 reports the jobs
(progress.JobsProgress): a line per start and end, and a bar on a terminal.
"""

from __future__ import annotations

import copy
import fcntl
import gc
import json
import os
import re
import shlex
import sys
import threading
import time
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sphere_triax import interrupt
from sphere_triax.files import atomic_write_text, umask_mode
from sphere_triax.progress import JobsProgress
from sphere_triax.run_folder import (
    RunFolderError,
    can_resume,
    check_writable,
    existing_results,
    recorded_scene,
)
from sphere_triax.runs.overrides import SpecError
from sphere_triax.runs.spec import Run, Spec, load_spec, spec_of_scenes
from sphere_triax.scene import Scene, SceneError

MANIFEST = "manifest.json"
MANIFEST_LOCK = "manifest.lock"  # flock: one read-modify-write of the manifest at a time
RUN_LOCK = "batch.lock"  # lockf: byte 0 the whole batch, byte i + 1 job i
RESERVED = (MANIFEST, MANIFEST_LOCK, RUN_LOCK)
#: One vocabulary for run.json and the manifest: a job is pending, running, completed,
#: stopped (Newton gave up, at a strain: the reason says where), failed (an error: the reason
#: says which) or interrupted (a signal; it continues from its checkpoint).
STATUSES = ("pending", "running", "completed", "stopped", "failed", "interrupted")
#: Manifest statuses of earlier versions of the tool, read as today's.
OLD_STATUSES = {"done": "completed"}
#: How long the ranks of a group wait for each other after one of them raised: a rank
#: still in a collective call of the job by then never comes, and every process is ended.
AGREE_TIMEOUT_S = 30.0
TAG_REQUEST, TAG_REPLY = 71, 72


#: A batch is a spec (runs/spec.py); its jobs are the spec's runs, by index.
Batch, Job, BatchError = Spec, Run, SpecError


def load_batch(path: str | Path) -> Batch:
    """Read and check a batch file (a spec) and every job's scene; every failure is a
    BatchError."""
    batch = load_spec(path, what="batch file")
    for job in batch.jobs:
        if str(job.folder) in RESERVED:
            raise BatchError(
                f"{batch.path}: job {job.name} would use the folder {job.folder}, a file of "
                "the batch's: give the scene files different names"
            )
    return batch


# ---------------------------------------------------------------------- folders and locks
def _count(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "es" if word.endswith("s") else "s")


def batch_of_scenes(scenes: dict[str, Scene], ranks_per_job: int = 1) -> Batch:
    """Jobs from scenes made in Python, keyed by folder name: then :func:`plan_batch` and
    :func:`run` as for a batch file."""
    return spec_of_scenes(scenes, ranks_per_job)


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def folder_state(folder: Path, scene: Scene) -> str:
    """``completed`` (a completed run of ``scene``), ``other`` (a completed run of another scene),
    ``unfinished`` (the tool's files of a run that did not complete) or ``empty``."""
    if not existing_results(folder):
        return "empty"
    try:
        status = json.loads((folder / "run.json").read_text(encoding="utf-8"))["status"]
    except (OSError, ValueError, KeyError, TypeError):
        return "unfinished"
    if status != "completed":
        return "unfinished"
    try:
        same = recorded_scene(folder) == scene
    except SceneError:
        return "unfinished"
    return "completed" if same else "other"


_held_locks: dict[str, int] = {}  # lock file -> fd, kept open while this process runs jobs


def _take_run_lock(out: Path, job: int | None) -> None:
    """The whole batch exclusively, or (one SLURM task) the batch shared and job ``job``
    exclusively. POSIX record locks go with the process, so a killed batch holds none."""
    path = out / RUN_LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, umask_mode())
    try:
        if job is None:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB, 1, 0)
        else:
            fcntl.lockf(fd, fcntl.LOCK_SH | fcntl.LOCK_NB, 1, 0)
            try:
                fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB, 1, job + 1)
            except OSError:
                raise BatchError(f"--out {out}: job {job} is running already") from None
    except OSError:
        os.close(fd)
        raise BatchError(
            f"--out {out}: another batch (or a SLURM task of this one) is running into it"
        ) from None
    except BatchError:
        os.close(fd)
        raise
    _held_locks[str(path)] = fd


def release_run_lock(out: Path) -> None:
    fd = _held_locks.pop(str(out / RUN_LOCK), None)
    if fd is not None:
        os.close(fd)  # closing the file drops this process's record locks on it


@contextmanager
def _manifest_locked(out: Path):
    fd = os.open(out / MANIFEST_LOCK, os.O_RDWR | os.O_CREAT, umask_mode())
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def read_manifest(out: Path) -> dict[str, dict]:
    """The manifest's entries by job name ({} when there is none)."""
    path = out / MANIFEST
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        entries = {e["name"]: e for e in doc["jobs"]}
        for e in entries.values():
            e["status"] = OLD_STATUSES.get(e["status"], e["status"])
            for change in e.get("history", []):
                change["status"] = OLD_STATUSES.get(change["status"], change["status"])
        return entries
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise BatchError(
            f"{path}: unreadable manifest ({type(e).__name__}); remove it: the job folders "
            "are checked again"
        ) from None


def _fresh_entry(job: Job) -> dict:
    return {
        "index": job.index,
        "name": job.name,
        "folder": str(job.folder),
        "scene_file": job.scene_file and str(job.scene_file),
        "overrides": job.overrides,
        "status": "pending",
        "reason": None,
        "attempts": 0,
        "resumed": None,  # whether the last attempt continued from a checkpoint
        "wall_time_s": None,
        "git_sha": None,
        "ranks": None,
        "world_ranks": None,  # the world ranks of the group that ran the last attempt
        "started": None,
        "ended": None,
        "history": [],
    }


def write_manifest(out: Path, batch: Batch, patch: dict[str, dict]) -> None:
    """Read-modify-write under the manifest lock: the entries in ``patch`` replace theirs,
    the others stay as they are (another SLURM task may own them)."""
    with _manifest_locked(out):
        entries = read_manifest(out) if (out / MANIFEST).exists() else {}
        entries.update(patch)
        jobs = []
        for job in batch.jobs:
            entry = entries.get(job.name) or _fresh_entry(job)
            entry.update(index=job.index, folder=str(job.folder), overrides=job.overrides)
            entry["scene_file"] = job.scene_file and str(job.scene_file)
            jobs.append(entry)
        doc = {
            "batch_file": batch.path and str(batch.path),
            "ranks_per_job": batch.ranks_per_job,
            "updated": _now(),
            "statuses": {s: sum(e["status"] == s for e in jobs) for s in STATUSES},
            "jobs": jobs,
        }
        atomic_write_text(out / MANIFEST, json.dumps(doc, indent=2) + "\n")


def _set_status(entry: dict, status: str, reason: str | None = None) -> None:
    entry["status"] = status
    entry["reason"] = reason
    change = {"status": status, "at": _now()}
    if reason:
        change["reason"] = reason
    entry["history"].append(change)


# ------------------------------------------------------------------------------ the plan
@dataclass(frozen=True)
class Plan:
    """What a batch invocation runs (the same on every rank): the jobs, which of them to
    run, and the lines to print first."""

    batch: Batch
    out: Path
    queue: tuple[int, ...]
    ranks_per_job: int
    notes: tuple[str, ...]
    job: int | None  # --job INDEX (one SLURM task), else None


def _reconcile(batch: Batch, out: Path, indices, retry_failed: bool):
    """The manifest entries of ``indices`` brought in line with their folders, and which to
    run. Called holding the run lock, so a ``running`` entry is a killed job's."""
    old = read_manifest(out)
    patch, queue, notes = {}, [], []
    for i in indices:
        job = batch.jobs[i]
        entry = copy.deepcopy(old.get(job.name)) or _fresh_entry(job)
        folder = out / job.folder
        state = folder_state(folder, job.scene)
        if state == "completed":
            if entry["status"] != "completed":
                _set_status(entry, "completed", None)
                if entry["wall_time_s"] is None:
                    summary = json.loads((folder / "run.json").read_text(encoding="utf-8"))
                    entry["wall_time_s"] = summary.get("wall_time_s")
                    entry["git_sha"] = summary.get("git_sha")
            notes.append(f"{job.name}: done before, skipped")
        elif entry["status"] in ("failed", "stopped") and not retry_failed:
            notes.append(
                f"{job.name}: {entry['status']} before ({entry['reason']}); skipped "
                "(give --retry-failed)"
            )
        else:
            if entry["status"] == "running":  # no process holds it: it was killed
                _set_status(entry, "interrupted", "found running at the start of a rerun")
            elif entry["status"] == "completed":
                _set_status(entry, "pending", "its folder holds no completed run")
            queue.append(i)
        patch[job.name] = entry
    return patch, queue, notes


def _check_folders(batch: Batch, out: Path, indices) -> None:
    """Refuse job folders the batch may not write into (read only: before anything is
    written)."""
    if out.exists() and not out.is_dir():
        raise BatchError(f"--out {out}: exists and is not a folder")
    for i in indices:
        job = batch.jobs[i]
        folder = out / job.folder
        if folder.exists() and not folder.is_dir():
            raise BatchError(f"{folder}: exists and is not a folder (job {job.name})")
        if folder_state(folder, job.scene) == "other":
            raise BatchError(
                f"{folder}: holds a completed run of another scene than job {job.name}'s; "
                "move it away or choose another --out"
            )


def prepare(batch_file: str | Path, out: str | Path, world_size: int, **options) -> Plan:
    """Every check before any collective work (run on rank 0): the batch file and each
    job's scene, then :func:`plan_batch`."""
    return plan_batch(load_batch(batch_file), out, world_size, where=str(batch_file), **options)


def plan_batch(
    batch: Batch,
    out: str | Path,
    world_size: int,
    *,
    where: str = "batch",
    job: int | None = None,
    retry_failed: bool = False,
    force: bool = False,
    thread_multiple: bool = True,
    check_processes: bool = True,
) -> Plan:
    """The checks of a batch's jobs (run on rank 0): the process count, the size limits,
    --out and the job folders; then the locks and the manifest. ``where`` names the batch
    in messages."""
    from sphere_triax.estimate import estimate, physical_memory_mb  # noqa: PLC0415

    out = Path(out)
    n = len(batch.jobs)
    if job is not None and not 0 <= job < n:
        raise BatchError(f"--job {job}: the batch has jobs 0 to {n - 1}")
    ranks = world_size if job is not None else batch.ranks_per_job
    if check_processes and world_size % ranks:
        raise BatchError(
            f"{where}: ranks_per_job = {ranks} does not divide "
            f"{_count(world_size, 'process')}: start a multiple of {ranks} (mpirun -n {ranks}, ...)"
        )
    if check_processes and world_size // ranks > 1 and not thread_multiple:
        raise BatchError(
            "batch: the MPI library does not provide MPI_THREAD_MULTIPLE, which the job "
            "queue of several groups needs: run the jobs one at a time (--job INDEX)"
        )
    indices = range(n) if job is None else [job]
    memory = physical_memory_mb()
    for i in indices:
        reasons = estimate(batch.jobs[i].scene).beyond_limits(memory)
        if reasons and not force:
            raise BatchError(
                f"{where}: job {batch.jobs[i].name}: too big to run (estimated: "
                f"{'; '.join(reasons)}); give --force to run it anyway"
            )
    _check_folders(batch, out, indices)
    try:
        check_writable(out)
    except RunFolderError as e:
        raise BatchError(str(e)) from None
    _take_run_lock(out, job)
    try:
        patch, queue, notes = _reconcile(batch, out, indices, retry_failed)
        write_manifest(out, batch, patch)
    except BaseException:
        release_run_lock(out)
        raise
    groups = world_size // ranks
    head = (
        f"job {job} of {n} ({batch.jobs[job].name}) on {_count(world_size, 'process')}"
        if job is not None
        else f"{n} jobs, {groups} at a time (ranks_per_job = {ranks} of {world_size} "
        f"processes); {len(queue)} to run"
    )
    # Absolute: FFCx's compiler changes the working directory of the process while it runs,
    # and rank 0's queue thread writes the manifest meanwhile.
    return Plan(batch, out.resolve(), tuple(queue), ranks, (head, *notes), job)


# ------------------------------------------------------------------------------ SLURM
def _command_prefix() -> list[str]:
    exe = Path(sys.executable).with_name("sphere-triax")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "sphere_triax.cli"]


def slurm_script(plan: Plan, retry_failed: bool) -> str:
    """A job array of the batch: task i runs job i with srun on ranks_per_job processes."""
    b, out = plan.batch, plan.out.resolve()
    if b.path is None:
        raise BatchError("--emit-slurm: only a batch file can be run as a SLURM array")
    argv = [*_command_prefix(), "batch", str(b.path), "--out", str(out)]
    if retry_failed:
        argv.append("--retry-failed")
    command = " ".join(shlex.quote(a) for a in argv) + ' --job "$SLURM_ARRAY_TASK_ID"'
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", b.path.stem)
    return "\n".join(
        [
            "#!/bin/bash",
            f"# The sphere-triax batch {b.path}: {len(b.jobs)} jobs, one array task",
            "# each, on ranks_per_job processes. Submit with sbatch; a task whose job is done",
            "# exits at once, so submitting again continues the batch. Task i = job i of",
            f"# {out / MANIFEST}. Add your site's options (--time, --partition, ...).",
            f"#SBATCH --job-name=sphere-triax-{stem}",
            f"#SBATCH --array=0-{len(b.jobs) - 1}",
            f"#SBATCH --ntasks={b.ranks_per_job}",
            f"#SBATCH --output={out}/slurm-%A_%a.out",
            "set -eu",
            f"cd {shlex.quote(str(Path.cwd()))}",
            f"srun {command}",
            "",
        ]
    )


def emit_slurm(plan: Plan, path: str | Path, retry_failed: bool) -> Path:
    path = Path(path)
    try:
        atomic_write_text(path, slurm_script(plan, retry_failed))
        os.chmod(path, umask_mode(0o777))
    except OSError as e:
        raise BatchError(f"--emit-slurm {path}: cannot write it ({e.strerror or e})") from None
    finally:
        release_run_lock(plan.out)
    return path


# ------------------------------------------------------------------------------ running
def _one_line(text: Any) -> str:
    return " ".join(str(text).split()) or "(no message)"


def _end_everything(world, status: int) -> None:
    """Stop every process now (from any thread): what cli.py does for a rank-local error."""
    sys.stdout.flush()
    sys.stderr.flush()
    if world.size > 1:
        time.sleep(0.2)  # mpirun forwards what was printed before it tears the job down
        world.Abort(status)
    os._exit(status)


class Coordinator:
    """World rank 0: the job queue, the manifest (its only writer in an mpirun batch) and
    the progress (progress.JobsProgress: a line per job start and end, a bar of the jobs on
    a terminal). ``handle`` is called by rank 0's own group and by the server thread for
    the other groups; the lock makes it one at a time. ``label`` starts every line
    (``batch``, ``study``); ``quiet`` keeps only the summary."""

    def __init__(self, plan: Plan, world, label: str = "batch", quiet: bool = False):
        from sphere_triax.output import git_sha  # noqa: PLC0415

        self.plan = plan
        self.world = world
        self.queue = deque(plan.queue)
        old = read_manifest(plan.out)  # as prepare() left it
        self.entries = {j.name: old.get(j.name) or _fresh_entry(j) for j in plan.batch.jobs}
        self.running: dict[int, int] = {}  # job index -> group
        self.results: dict[int, dict] = {}
        self.started = 0
        self.finished = 0
        self.sha = git_sha()
        self.lock = threading.Lock()
        self.signal = 0  # the SIGINT/SIGTERM that stopped the batch, 0 = none
        # The streams of now: FFCx swaps sys.stdout (for the whole process) while it
        # compiles in the main thread, and the queue thread prints meanwhile.
        self.stdout, self.stderr = sys.stdout, sys.stderr
        self.progress = JobsProgress(label, len(plan.queue), self.stdout, self.stderr, quiet)

    def _write(self, names) -> None:
        try:
            write_manifest(self.plan.out, self.plan.batch, {n: self.entries[n] for n in names})
        except (OSError, BatchError) as e:
            self.error(f"cannot write the manifest: {_one_line(e)}")
            _end_everything(self.world, 1)

    def _line(self, text: str) -> None:
        self.progress.line(text)

    def _show_counts(self) -> None:
        counts = {"running": len(self.running)}
        for result in self.results.values():
            counts[result["status"]] = counts.get(result["status"], 0) + 1
        self.progress.update(self.finished, counts)

    def error(self, text: str) -> None:
        self.progress.close()
        print(f"sphere-triax: error: {text}", file=self.stderr, flush=True)

    def handle(self, group: int, result: dict | None) -> int | None:
        """Record the group's finished job (if any) and give it the next one (None: stop)."""
        with self.lock:
            if result is not None:
                self._finish(result)
            self.signal = self.signal or interrupt.requested()
            if self.signal or not self.queue:
                return None
            i = self.queue.popleft()
            self._start(i, group)
            return i

    def _start(self, i: int, group: int) -> None:
        job = self.plan.batch.jobs[i]
        entry = self.entries[job.name]
        _set_status(entry, "running")
        entry.update(
            attempts=entry["attempts"] + 1,
            started=_now(),
            ended=None,
            wall_time_s=None,
            resumed=None,
            git_sha=self.sha,
            ranks=self.plan.ranks_per_job,
            world_ranks=list(
                range(group * self.plan.ranks_per_job, (group + 1) * self.plan.ranks_per_job)
            ),
        )
        self.running[i] = group
        self.started += 1
        self._write([job.name])
        self._show_counts()
        first = group * self.plan.ranks_per_job
        where = f"rank {first}" if self.plan.ranks_per_job == 1 else f"ranks {first}-"
        where += "" if self.plan.ranks_per_job == 1 else str(first + self.plan.ranks_per_job - 1)
        self._line(f"[{self.started}/{len(self.plan.queue)}] {job.name}: started ({where})")

    def _finish(self, result: dict) -> None:
        i = result["index"]
        job = self.plan.batch.jobs[i]
        entry = self.entries[job.name]
        _set_status(entry, result["status"], result["reason"])
        entry.update(ended=_now(), wall_time_s=round(result["wall_time_s"], 3))
        entry["resumed"] = result["resumed"]
        self.running.pop(i, None)
        self.results[i] = result
        self.finished += 1
        self.signal = self.signal or result["signal"]
        self._write([job.name])
        resumed = " (resumed from its checkpoint)" if result["resumed"] else ""
        text = f"{job.name}: {result['status']} in {result['wall_time_s']:.1f} s{resumed}"
        text += f": {result['reason']}" if result["reason"] else ""
        self._line(f"{text} ({self.finished} of {len(self.plan.queue)} finished)")
        self._show_counts()

    def summary(self) -> tuple[str, int]:
        entries = [self.entries[j.name] for j in self.plan.batch.jobs]
        if self.plan.job is not None:
            entries = [entries[self.plan.job]]
        counts = {s: sum(e["status"] == s for e in entries) for s in STATUSES}
        text = ", ".join(f"{c} {s}" for s, c in counts.items() if c)
        failed = [e["name"] for e in entries if e["status"] in ("failed", "stopped")]
        if failed:
            text += f" (not completed: {', '.join(failed)}; --retry-failed runs them again)"
        status = 0 if counts["completed"] == len(entries) else 1
        if self.signal:
            text += f"; stopped by {interrupt.name(self.signal)}: the same command continues"
            status = interrupt.exit_status(self.signal)
        return f"{_count(len(entries), 'job')}: {text}; manifest {self.plan.out / MANIFEST}", status


def _agree(world, guard, error: str | None, name: str) -> str | None:
    """The group's verdict on a job: the first error message any of its ranks got, or None.
    A rank that raised waits AGREE_TIMEOUT_S for the others; one left in a collective call
    of the job never comes, and then every process is ended (MPI_Abort)."""
    import numpy as np  # noqa: PLC0415
    from mpi4py import MPI  # noqa: PLC0415

    if guard.size == 1:
        return error
    flag = np.array([0 if error is None else 1], dtype=np.intc)
    total = np.zeros(1, dtype=np.intc)
    request = guard.Iallreduce(flag, total, op=MPI.SUM)
    deadline = time.monotonic() + AGREE_TIMEOUT_S
    while not request.Test():
        if error is not None and time.monotonic() > deadline:
            print(
                f"sphere-triax: error (rank {world.rank} of {world.size}): job {name}: {error}; "
                f"the other processes of its group did not follow within {AGREE_TIMEOUT_S:g} s: "
                "ending every process",
                file=sys.stderr,
                flush=True,
            )
            _end_everything(world, 1)
        time.sleep(0.01)
    if total[0] == 0:
        return None
    first = guard.allreduce(guard.rank if error is not None else guard.size, op=MPI.MIN)
    return guard.bcast(error, root=first)


def _run_job(job: Job, out: Path, world, sub, guard) -> dict:
    """One job on the ranks of ``sub``; the same result on each of them."""
    from sphere_triax.simulation import simulate  # noqa: PLC0415

    t0 = time.perf_counter()
    folder = out / job.folder
    status, reason, error, signum = "failed", None, None, 0
    resume = False  # an interrupted or killed run with a checkpoint continues from it
    if sub.rank == 0:
        try:
            resume = can_resume(folder, job.scene)
        except Exception:  # noqa: BLE001 (then the run starts again: it replaces its files)
            resume = False
    resume = sub.bcast(resume, root=0)
    try:
        outcome = simulate(job.scene, folder, sub, resume=resume)[0]  # frees the problem
        signum = outcome.interrupted
        if outcome.completed:
            status = "completed"
        else:
            status, reason = "interrupted" if signum else "stopped", outcome.message
    except Exception as e:  # the group agrees below; MPI-level failures end the world there
        if os.environ.get("SPHERE_TRIAX_TRACEBACK"):
            import traceback  # noqa: PLC0415

            traceback.print_exc()
        error = f"{type(e).__name__}: {_one_line(e)}"
    error = _agree(world, guard, error, job.name)
    if error is not None:
        status, reason = "failed", error
    gc.collect()  # PETSc objects of the job, destroyed at the same point on every rank
    return {
        "index": job.index,
        "status": status,
        "reason": reason,
        "wall_time_s": time.perf_counter() - t0,
        "resumed": resume,
        "signal": signum,
    }


def _serve(ctrl, coordinator: Coordinator, remote_groups: int, main_done) -> None:
    """Rank 0's server thread: answers the other groups' leaders until each has been told
    to stop and rank 0's own group is done. Polls with sleeps: a blocking receive would
    keep a core busy in MPICH."""
    from mpi4py import MPI  # noqa: PLC0415

    open_groups = remote_groups
    status = MPI.Status()
    try:
        while open_groups or not main_done.is_set():
            if open_groups and ctrl.Iprobe(MPI.ANY_SOURCE, TAG_REQUEST, status):
                source = status.Get_source()
                group, result = ctrl.recv(source=source, tag=TAG_REQUEST)
                reply = coordinator.handle(group, result)
                ctrl.send(reply, dest=source, tag=TAG_REPLY)
                open_groups -= reply is None
            else:
                time.sleep(0.02)
    except BaseException as e:  # noqa: BLE001 (a thread's exception would vanish)
        if os.environ.get("SPHERE_TRIAX_TRACEBACK"):
            import traceback  # noqa: PLC0415

            traceback.print_exc(file=coordinator.stderr)
        coordinator.error(f"in the batch queue: {type(e).__name__}: {_one_line(e)}")
        _end_everything(coordinator.world, 1)


def run(plan: Plan, world, label: str = "batch", quiet: bool = False) -> int:
    """Run the plan's queue on every rank of ``world``; returns the exit status (0: every
    job of the batch, or of --job, is done). ``label``, ``quiet``: rank 0's progress
    (Coordinator)."""
    import logging  # noqa: PLC0415

    from sphere_triax import compat  # noqa: F401, PLC0415 (dolfinx_solver before petsc4py)

    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    ranks = plan.ranks_per_job
    groups = world.size // ranks
    color = world.rank // ranks
    sub = world.Split(color, world.rank)
    guard = sub.Dup()  # the group's verdict on a job, apart from the job's own messages
    ctrl = world.Dup()  # the queue's messages
    coordinator = Coordinator(plan, world, label, quiet) if world.rank == 0 else None
    if coordinator is not None:
        for line in plan.notes:
            coordinator._line(line)
    try:
        main_done = threading.Event()
        server = None
        if world.rank == 0:
            server = threading.Thread(
                target=_serve, args=(ctrl, coordinator, groups - 1, main_done), daemon=True
            )
            server.start()
        # On every rank, until every group is done: a signal stops the running jobs at
        # their last converged state and the queue, never the process in the middle.
        with interrupt.handling():
            _run_queue(plan, world, sub, guard, ctrl, coordinator, color)
            main_done.set()
            if server is not None:
                server.join()
            _wait_for_everyone(world)
        status = 0
        if coordinator is not None:
            text, status = coordinator.summary()
            coordinator.progress.summary(text)
        return world.bcast(status, root=0)
    finally:
        if coordinator is not None:
            coordinator.progress.close()
        if world.rank == 0:
            release_run_lock(plan.out)
        for c in (ctrl, guard, sub):
            c.Free()


def _run_queue(plan: Plan, world, sub, guard, ctrl, coordinator, color: int) -> None:
    """Take jobs from rank 0 and run them on this group until it says stop."""
    result = None
    while True:
        index = None
        if sub.rank == 0:
            if world.rank == 0:
                index = coordinator.handle(color, result)
            else:
                ctrl.send((color, result), dest=0, tag=TAG_REQUEST)
                index = _receive(ctrl, TAG_REPLY)
        index = sub.bcast(index, root=0)
        if index is None:
            return
        result = _run_job(plan.batch.jobs[index], plan.out, world, sub, guard)


def _receive(ctrl, tag: int):
    """Rank 0's reply, waited for with sleeps (rank 0's queue thread may wait for the
    interpreter while its main thread is inside a long solve; MPICH would spin)."""
    while not ctrl.Iprobe(source=0, tag=tag):
        time.sleep(0.01)
    return ctrl.recv(source=0, tag=tag)


def _wait_for_everyone(world) -> None:
    """A barrier that sleeps: a group done early does not keep its cores busy."""
    request = world.Ibarrier()
    while not request.Test():
        time.sleep(0.05)
