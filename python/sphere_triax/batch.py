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

import gc
import os
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

from sphere_triax import interrupt
from sphere_triax.progress import JobsProgress
from sphere_triax.run_folder import can_resume
from sphere_triax.runs.manifest import (  # noqa: F401  (the batch's API, for the command line)
    MANIFEST,
    RUN_LOCK,
    STATUSES,
    BatchError,
    Job,
    Plan,
    batch_of_scenes,
    count_text,
    folder_state,
    fresh_entry,
    load_batch,
    plan_batch,
    prepare,
    read_manifest,
    release_run_lock,
    set_status,
    utc_now,
    write_manifest,
)
from sphere_triax.runs.slurm import emit_slurm  # noqa: F401

#: How long the ranks of a group wait for each other after one of them raised: a rank
#: still in a collective call of the job by then never comes, and every process is ended.
AGREE_TIMEOUT_S = 30.0
TAG_REQUEST, TAG_REPLY = 71, 72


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
        self.entries = {j.name: old.get(j.name) or fresh_entry(j) for j in plan.batch.jobs}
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
        set_status(entry, "running")
        entry.update(
            attempts=entry["attempts"] + 1,
            started=utc_now(),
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
        set_status(entry, result["status"], result["reason"])
        entry.update(ended=utc_now(), wall_time_s=round(result["wall_time_s"], 3))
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
        jobs = count_text(len(entries), "job")
        return f"{jobs}: {text}; manifest {self.plan.out / MANIFEST}", status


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
