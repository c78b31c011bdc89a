"""After a run: the analyses of its finished folder, made from the folder's files once the
run has ended (``stages.json``: analysis.stages.write_stages). The command line calls them
after ``run``, and after ``batch`` and ``study`` for the jobs they ran; a sweep's run goes
through :func:`sweep_worker`, the process sweep.worker_command starts
(``python -m sphere_triax.after_run FOLDER``).

Rank 0 reads and writes the files; a file that cannot be read or written raises the same
:class:`~sphere_triax.files.OutputError` on every rank.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable
from pathlib import Path

from sphere_triax.analysis.stages import write_stages
from sphere_triax.files import OutputError
from sphere_triax.scene import SceneError


def analyse(comm, folders: Callable[[], Iterable[Path]]) -> None:
    """Write the analyses of the run folders that ``folders()`` gives on rank 0.
    Collective over ``comm``."""
    error = None
    if comm.rank == 0:
        folder = None
        try:
            for folder in folders():
                write_stages(folder)
        except (OSError, SceneError, KeyError, ValueError) as e:
            text = " ".join(str(e).split()) or type(e).__name__
            error = f"cannot write the stages of the run in {folder}: {text}"
    error = comm.bcast(error, root=0)
    if error is not None:
        raise OutputError(error)


def finished(folders: Iterable[Path], without_stages: Iterable[Path] = ()) -> list[Path]:
    """The folders among ``folders`` that hold a finished run (its run.json), and those
    among ``without_stages`` that hold one but no stages.json (a process killed between
    the two)."""
    out = [Path(f) for f in folders if (Path(f) / "run.json").is_file()]
    out += [
        Path(f)
        for f in without_stages
        if (Path(f) / "run.json").is_file() and not (Path(f) / "stages.json").exists()
    ]
    return list(dict.fromkeys(out))


def batch_folders(plan) -> list[Path]:
    """The job folders to analyse after a batch (batch.Plan) ran: those of the jobs it ran,
    and of the others (only ``--job``'s, if given) a finished run without its stages."""
    jobs = plan.batch.jobs if plan.job is None else [plan.batch.jobs[plan.job]]
    ran = [plan.out / plan.batch.jobs[i].folder for i in plan.queue]
    return finished(ran, [plan.out / job.folder for job in jobs])


def sweep_worker(folder: Path) -> int:
    """One run of a sweep, in a process of its own: the run and its sweep.json
    (sweep.run_worker), then its stages. A run whose stages cannot be written loses its
    sweep.json, so the sweep does not count it as done."""
    from mpi4py import MPI  # noqa: PLC0415

    from sphere_triax.sweep import COST, run_worker  # noqa: PLC0415

    status = run_worker(folder)
    comm = MPI.COMM_WORLD
    try:
        analyse(comm, lambda: finished([folder]))
    except OutputError as e:
        if comm.rank == 0:
            (folder / COST).unlink(missing_ok=True)
            print(f"sphere-triax: error: {e}", file=sys.stderr, flush=True)
        return 1
    return status


if __name__ == "__main__":
    sys.exit(sweep_worker(Path(sys.argv[1])))
