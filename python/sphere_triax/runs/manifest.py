"""A batch's run folders and manifest: which jobs are done (the folder holds a completed run
of the job's scene), the locks that keep two batches (or a batch and SLURM tasks) from
running the same jobs, ``DIR/manifest.json`` with every job's status (:data:`STATUSES`,
those of run.json), and the plan of an invocation: the checks before any collective work
and the queue of jobs to run. Pure Python: no DOLFINx.
"""

from __future__ import annotations

import copy
import fcntl
import json
import os
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from sphere_triax.files import atomic_write_text, umask_mode
from sphere_triax.run_folder import (
    RunFolderError,
    check_writable,
)
from sphere_triax.runs.ledger import folder_state
from sphere_triax.runs.overrides import SpecError
from sphere_triax.runs.spec import Run, Spec, load_spec, spec_of_scenes
from sphere_triax.scene import Scene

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
def count_text(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "es" if word.endswith("s") else "s")


def batch_of_scenes(scenes: dict[str, Scene], ranks_per_job: int = 1) -> Batch:
    """Jobs from scenes made in Python, keyed by folder name: then :func:`plan_batch` and
    :func:`run` as for a batch file."""
    return spec_of_scenes(scenes, ranks_per_job)


def utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


_held_locks: dict[str, int] = {}  # lock file -> fd, kept open while this process runs jobs


def take_run_lock(out: Path, job: int | None) -> None:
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


def fresh_entry(job: Job) -> dict:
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
            entry = entries.get(job.name) or fresh_entry(job)
            entry.update(index=job.index, folder=str(job.folder), overrides=job.overrides)
            entry["scene_file"] = job.scene_file and str(job.scene_file)
            jobs.append(entry)
        doc = {
            "batch_file": batch.path and str(batch.path),
            "ranks_per_job": batch.ranks_per_job,
            "updated": utc_now(),
            "statuses": {s: sum(e["status"] == s for e in jobs) for s in STATUSES},
            "jobs": jobs,
        }
        atomic_write_text(out / MANIFEST, json.dumps(doc, indent=2) + "\n")


def set_status(entry: dict, status: str, reason: str | None = None) -> None:
    entry["status"] = status
    entry["reason"] = reason
    change = {"status": status, "at": utc_now()}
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
        entry = copy.deepcopy(old.get(job.name)) or fresh_entry(job)
        folder = out / job.folder
        state = folder_state(folder, job.scene)
        if state == "completed":
            if entry["status"] != "completed":
                set_status(entry, "completed", None)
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
                set_status(entry, "interrupted", "found running at the start of a rerun")
            elif entry["status"] == "completed":
                set_status(entry, "pending", "its folder holds no completed run")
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
            f"{count_text(world_size, 'process')}: start a multiple of {ranks} "
            f"(mpirun -n {ranks}, ...)"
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
    take_run_lock(out, job)
    try:
        patch, queue, notes = _reconcile(batch, out, indices, retry_failed)
        write_manifest(out, batch, patch)
    except BaseException:
        release_run_lock(out)
        raise
    groups = world_size // ranks
    head = (
        f"job {job} of {n} ({batch.jobs[job].name}) on {count_text(world_size, 'process')}"
        if job is not None
        else f"{n} jobs, {groups} at a time (ranks_per_job = {ranks} of {world_size} "
        f"processes); {len(queue)} to run"
    )
    # Absolute: FFCx's compiler changes the working directory of the process while it runs,
    # and rank 0's queue thread writes the manifest meanwhile.
    return Plan(batch, out.resolve(), tuple(queue), ranks, (head, *notes), job)
