"""Command line of sphere-triax.

    sphere-triax run SCENE.toml --out DIR       simulate one scene
    sphere-triax check SCENE.toml               validate a scene, print it resolved + estimate
    sphere-triax fit RUN_DIR... --out DIR       hardness fits, Table 1, Fig. 3, DEM parameters
    sphere-triax study PRESET --out DIR         the Table 1 matrix as batch jobs, then fit
    sphere-triax study SWEEP.toml --out DIR     a sweep: the accuracy-vs-time front (resumable)
    sphere-triax batch BATCH.toml --out DIR     a matrix of scenes: MPI groups or SLURM array

Errors end every process with one line on stderr, never a traceback:

- a user error (bad scene or option, unusable folder, a scene too big to run, bad `fit`
  input) exits 2 before any collective work: rank 0 checks and every rank follows;
- a failure during the work (a file that cannot be written, MemoryError, a PETSc error)
  exits 1. Under MPI, an error that may have happened on one rank only ends every rank with
  MPI_Abort, so no rank waits at a collective call for ever.

SIGINT, SIGTERM and SIGUSR1 stop a run at its last converged state on every rank, write it
(run.json 'interrupted', the checkpoint) and exit 130, 143 or 138, without a traceback
(under Open MPI's mpirun only SIGUSR1 reaches the ranks as such: interrupt.py).

A scene key under its old name or removed (scene.MOVED_KEYS, scene.REMOVED_KEYS) gets one
line on stderr from rank 0 (``sphere-triax: note: ...``) from ``run``, ``check``, ``study``
and ``batch``; a removed key with another value than the behaviour that remains is a user
error.

``SPHERE_TRIAX_TRACEBACK=1`` adds the traceback of a failure (for developers).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import traceback
from pathlib import Path

from sphere_triax import __version__
from sphere_triax.commands import many, single
from sphere_triax.commands.common import (
    EXIT_FAILURE,
    EXIT_USER_ERROR,
    USER_ERRORS,
    UsageError,
    one_line,
)
from sphere_triax.files import OutputError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line instead of argparse's usage block
        command = self.prog.removeprefix("sphere-triax").strip()
        raise UsageError(f"{command}: {message}" if command else message)


def _petsc_option(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.lstrip("-"), value


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="sphere-triax", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"sphere-triax {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate a scene and write its result folder")
    run.add_argument("scene", type=Path)
    run.add_argument("--out", type=Path, required=True, help="result folder")
    again = run.add_mutually_exclusive_group()
    again.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the results already in --out (only the tool's own files are deleted)",
    )
    again.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its checkpoint (same scene; any process count)",
    )
    run.add_argument(
        "--force", action="store_true", help="run a scene beyond the size limits (see check)"
    )
    run.add_argument(
        "--petsc-option",
        "-p",
        action="append",
        default=[],
        type=_petsc_option,
        metavar="KEY=VALUE",
        help="PETSc option for the SNES/KSP (without prefix), over the scene's "
        "newton.petsc_options, e.g. -p snes_max_it=40",
    )
    run.add_argument("--quiet", "-q", action="store_true", help="no per-step log")
    check = sub.add_parser("check", help="validate a scene, print it resolved and its cost")
    check.add_argument("scene", type=Path)
    fit = sub.add_parser("fit", help="fit the hardness over run folders: Table 1, Fig. 3")
    fit.add_argument("runs", type=Path, nargs="+", help="run folders (scene.toml + curves)")
    fit.add_argument("--out", type=Path, required=True)
    fit.add_argument("--consistency", choices=("first_order", "exact"), default="first_order")
    fit.add_argument(
        "--allow-incomplete",
        action="store_true",
        help="also fit runs that did not complete (table1.md lists them)",
    )
    study = sub.add_parser(
        "study", help="the Table 1 matrix at a preset, then fit; or a sweep file: the front"
    )
    study.add_argument(
        "preset",
        metavar="PRESET|SPEC.toml",
        help="ci, reference, paper, or a spec file (with [loadings]: a sweep and its front)",
    )
    study.add_argument("--out", type=Path, required=True)
    study.add_argument("--quiet", "-q", action="store_true", help="no per-run lines or bar")
    study.add_argument("--force", action="store_true", help="run scenes beyond the size limits")
    preset = study.add_argument_group("presets only (the runs are batch jobs)")
    preset.add_argument(
        "--ranks-per-job",
        type=int,
        default=None,
        metavar="R",
        help="MPI processes per run: mpirun -n N runs N / R at once (default: the spec's "
        "ranks_per_job, 1)",
    )
    preset.add_argument("--retry-failed", action="store_true", help="run the failed runs again")
    sweep = study.add_argument_group("sweep files only")
    sweep.add_argument(
        "--only", nargs="+", metavar="NAME", help="only these points, loadings or point/loading"
    )
    sweep.add_argument("--part", metavar="K/N", help="every N-th run, from the K-th")
    sweep.add_argument(
        "--results",
        type=Path,
        help="keep a row per finished run in RESULTS/ledger.jsonl (a run completed there is "
        "done) and copy front.md, front.json, front.png there",
    )
    sweep.add_argument("--np", type=int, default=1, help="MPI processes per run (default 1)")
    sweep.add_argument(
        "--dry-run", action="store_true", help="list the runs, done or not, and their estimates"
    )
    sweep.add_argument(
        "--no-warm-up",
        action="store_true",
        help="no untimed tiny run that compiles each kind of run's forms first",
    )
    batch = sub.add_parser("batch", help="a matrix of scenes, one job each (MPI or SLURM)")
    batch.add_argument("batch_file", type=Path, metavar="BATCH.toml")
    batch.add_argument("--out", type=Path, required=True, help="one folder per job, manifest")
    batch.add_argument("--retry-failed", action="store_true", help="run failed jobs again")
    batch.add_argument("--job", type=int, metavar="INDEX", help="run job INDEX only (SLURM)")
    batch.add_argument("--emit-slurm", type=Path, metavar="FILE", help="write a job array")
    batch.add_argument("--force", action="store_true", help="run jobs beyond the size limits")
    return p


# ------------------------------------------------------------------------------- commands


COMMANDS = {
    "run": single.run,
    "check": single.check,
    "fit": single.fit_command,
    "study": many.study,
    "batch": many.batch,
}


# --------------------------------------------------------------------------- entry point
def _fail_everywhere(comm, e: Exception) -> int:
    """One line for a failure that may be this rank's alone; under MPI, end every rank."""
    where = f" (rank {comm.rank} of {comm.size})" if comm.size > 1 else ""
    if comm.rank > 0:
        time.sleep(1.0)  # if rank 0 failed too, its Abort ends this rank before it prints
    if os.environ.get("SPHERE_TRIAX_TRACEBACK"):
        traceback.print_exc()
    print(
        f"sphere-triax: error{where}: {type(e).__name__}: {one_line(e)}",
        file=sys.stderr,
        flush=True,
    )
    if comm.size > 1:
        # mpirun forwards what was printed before it tears the job down (as batch.py's
        # _end_everything): without the pause the line can be lost (empty stderr; seen in 2
        # of 45 runs of tests/integration/test_mpi_failure.py, 0 of 20 with it)
        time.sleep(0.2)
        comm.Abort(EXIT_FAILURE)
    return EXIT_FAILURE


def main(argv: list[str] | None = None) -> int:
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    try:
        args = _parser().parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)
        return COMMANDS[args.command](args, comm)
    except USER_ERRORS as e:  # raised on every rank alike
        if comm.rank == 0:
            print(f"sphere-triax: error: {one_line(e)}", file=sys.stderr, flush=True)
        return EXIT_USER_ERROR
    except OutputError as e:  # raised on every rank alike
        if comm.rank == 0:
            print(f"sphere-triax: error: {one_line(e)}", file=sys.stderr, flush=True)
        return EXIT_FAILURE
    except KeyboardInterrupt:  # SIGINT before a run installed its handler (interrupt.py)
        if comm.rank == 0:
            print("sphere-triax: interrupted (SIGINT)", file=sys.stderr, flush=True)
        return 130
    except Exception as e:
        return _fail_everywhere(comm, e)


if __name__ == "__main__":
    sys.exit(main())
