"""Command line of sphere-triax.

    sphere-triax run SCENE.toml --out DIR       simulate one scene
    sphere-triax check SCENE.toml               validate a scene, print it resolved + estimate
    sphere-triax fit RUN_DIR... --out DIR       hardness fits, Table 1, Fig. 3, DEM parameters
    sphere-triax study PRESET --out DIR         the Table 1 matrix (resumable), then fit
    sphere-triax batch BATCH.toml --out DIR     a matrix of scenes: MPI groups or SLURM array

Errors end every process with one line on stderr, never a traceback:

- a user error (bad scene or option, unusable folder, a scene too big to run, bad `fit`
  input) exits 2 before any collective work: rank 0 checks and every rank follows;
- a failure during the work (a file that cannot be written, MemoryError, a PETSc error)
  exits 1. Under MPI, an error that may have happened on one rank only ends every rank with
  MPI_Abort, so no rank waits at a collective call for ever.

``SPHERE_TRIAX_TRACEBACK=1`` adds the traceback of a failure (for developers).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import sys
import time
import traceback
from pathlib import Path

from sphere_triax import __version__
from sphere_triax.files import OutputError
from sphere_triax.run_folder import RunFolderError
from sphere_triax.scene import SceneError, check_petsc_option_name, load_scene

EXIT_FAILURE = 1
EXIT_USER_ERROR = 2


class UsageError(ValueError):
    """A user error found by the command line itself (one line)."""


USER_ERRORS = (UsageError, SceneError, RunFolderError)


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
        "--resume", action="store_true", help="continue the run in --out (not implemented yet)"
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
        help="PETSc option for the SNES/KSP (without prefix), e.g. -p snes_max_it=40",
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
    study = sub.add_parser("study", help="run the Table 1 matrix at a preset, then fit")
    study.add_argument("preset", choices=("ci", "medium", "paper"))
    study.add_argument("--out", type=Path, required=True)
    study.add_argument("--quiet", "-q", action="store_true")
    batch = sub.add_parser("batch", help="a matrix of scenes, one job each (MPI or SLURM)")
    batch.add_argument("batch_file", type=Path, metavar="BATCH.toml")
    batch.add_argument("--out", type=Path, required=True, help="one folder per job, manifest")
    batch.add_argument("--retry-failed", action="store_true", help="run failed jobs again")
    batch.add_argument("--job", type=int, metavar="INDEX", help="run job INDEX only (SLURM)")
    batch.add_argument("--emit-slurm", type=Path, metavar="FILE", help="write a job array")
    batch.add_argument("--force", action="store_true", help="run jobs beyond the size limits")
    return p


def _one_line(text: str) -> str:
    return " ".join(str(text).split()) or "(no message)"


def _decide_on_rank0(comm, check):
    """Run ``check`` on rank 0 and give every rank its result, or the same user error."""
    result, error = None, None
    if comm.rank == 0:
        try:
            result = check()
        except USER_ERRORS as e:
            error = str(e)
    result, error = comm.bcast((result, error), root=0)
    if error is not None:
        raise UsageError(error)
    return result


def _print_table(records, radius: float) -> None:
    print(f"{'step':>4} {'strain':>8} {'F_x [N]':>11} {'F_y [N]':>11} {'F_z [N]':>11} {'its':>4}")
    for r in records:
        f = r.force
        strain = max(r.displacement) / radius
        print(
            f"{r.step:4d} {strain:8.4f} {f[0]:11.4f} {f[1]:11.4f} {f[2]:11.4f} "
            f"{r.newton_iterations:4d}"
        )


# ------------------------------------------------------------------------------- commands
def _too_big(scene, scene_path: Path) -> str | None:
    from sphere_triax.estimate import estimate, physical_memory_mb

    reasons = estimate(scene).beyond_limits(physical_memory_mb())
    if not reasons:
        return None
    return f"{scene_path}: too big to run (estimated: {'; '.join(reasons)})"


def _check(args, comm) -> int:
    def work():
        from sphere_triax.estimate import estimate
        from sphere_triax.scene import scene_to_toml

        scene = load_scene(args.scene)
        print(scene_to_toml(scene), end="")
        print()
        for line in estimate(scene).lines():
            print(f"# {line}")
        too_big = _too_big(scene, args.scene)
        if too_big:
            print(f"# {too_big}: `run` refuses it unless given --force")
        return 0

    return _decide_on_rank0(comm, work)


def _prepare_run(args):
    """Everything a run checks before it meshes: scene, options, size, result folder."""
    from sphere_triax.run_folder import prepare_run_folder

    scene = load_scene(args.scene)
    for key, _ in args.petsc_option:
        check_petsc_option_name(key, f"-p {key}")
    too_big = _too_big(scene, args.scene)
    if too_big and not args.force:
        raise UsageError(f"{too_big}; give --force to run it anyway")
    prepare_run_folder(
        args.out, overwrite=args.overwrite, resume=args.resume, scene_file=args.scene
    )
    return scene


def _run(args, comm) -> int:
    scene = _decide_on_rank0(comm, lambda: _prepare_run(args))

    from sphere_triax.simulation import simulate

    logging.basicConfig(
        level=logging.WARNING if args.quiet or comm.rank != 0 else logging.INFO,
        format="%(message)s",
    )
    outcome, _ = simulate(scene, args.out, comm, dict(args.petsc_option))
    if comm.rank == 0:
        _print_table(outcome.records, scene.particle.radius)
        print(f"{outcome.message}; results in {args.out}")
    return 0 if outcome.completed else EXIT_FAILURE


def _fit(run_dirs, out: Path, consistency: str, allow_incomplete: bool = False) -> int:
    from sphere_triax.analysis.table1 import (
        plot_fig3,
        table1,
        write_dem_parameters,
        write_table1,
    )
    from sphere_triax.run_folder import check_creatable, check_fit_inputs

    inputs = check_fit_inputs(run_dirs, allow_incomplete=allow_incomplete)
    check_creatable(out)
    try:
        result = table1(run_dirs, consistency=consistency)
    except (SceneError, ValueError, KeyError) as e:
        raise UsageError(_one_line(e)) from None
    incomplete = [f"{i.folder} ({i.status})" for i in inputs if not i.complete]
    if incomplete:
        note = f"Incomplete runs, fitted up to their last converged step: {', '.join(incomplete)}."
        result = dataclasses.replace(
            result,
            notes=(note, *result.notes),
            options={**result.options, "incomplete_runs": incomplete},
        )
    out.mkdir(parents=True, exist_ok=True)
    paths = write_table1(result, out)
    write_dem_parameters(result, out)
    keys = [m.key for m in result.materials]
    for sy, nu in keys:
        plot_fig3(result, out / f"fig3_sy{sy:g}_nu{nu:g}.png", material=(sy, nu))
    print(paths["md"].read_text(), end="")
    return 0


def _fit_command(args, comm) -> int:
    return _decide_on_rank0(
        comm, lambda: _fit(args.runs, args.out, args.consistency, args.allow_incomplete)
    )


def _study(args, comm) -> int:
    from sphere_triax.run_folder import check_writable
    from sphere_triax.simulation import simulate
    from sphere_triax.study import is_done, study_scenes

    out = args.out
    _decide_on_rank0(comm, lambda: check_writable(out))
    logging.basicConfig(
        level=logging.WARNING if args.quiet or comm.rank != 0 else logging.INFO,
        format="%(message)s",
    )
    scenes = study_scenes(args.preset)
    failed = []
    for name, scene in scenes.items():
        run_dir = out / name
        if comm.bcast(is_done(run_dir, scene) if comm.rank == 0 else None, root=0):
            if comm.rank == 0:
                print(f"{name}: already completed")
            continue
        outcome, _ = simulate(scene, run_dir, comm)
        if comm.rank == 0:
            print(f"{name}: {outcome.message}", flush=True)
        if not outcome.completed:
            failed.append(name)
    allow = bool(failed)  # the fit says which runs stopped early
    status = _decide_on_rank0(
        comm, lambda: _fit([out / n for n in scenes], out / "table1", "first_order", allow)
    )
    if failed and comm.rank == 0:
        print(f"sphere-triax: {len(failed)} runs stopped early: {', '.join(failed)}")
    return status or (EXIT_FAILURE if failed else 0)


def _batch(args, comm) -> int:
    from mpi4py import MPI

    from sphere_triax import batch

    if args.emit_slurm is not None and args.job is not None:
        raise UsageError("batch: --emit-slurm writes every job's task: give it without --job")

    def prepare():
        try:
            plan = batch.prepare(
                args.batch_file,
                args.out,
                comm.size,
                job=args.job,
                retry_failed=args.retry_failed,
                force=args.force,
                thread_multiple=MPI.Query_thread() == MPI.THREAD_MULTIPLE,
                check_processes=args.emit_slurm is None,
            )
            if args.emit_slurm is None:
                return plan
            path = batch.emit_slurm(plan, args.emit_slurm, args.retry_failed)
        except batch.BatchError as e:
            raise UsageError(str(e)) from None
        print(f"batch: {len(plan.batch.jobs)} jobs; submit them with: sbatch {path}")
        return None

    plan = _decide_on_rank0(comm, prepare)
    return 0 if plan is None else batch.run(plan, comm)


COMMANDS = {"run": _run, "check": _check, "fit": _fit_command, "study": _study, "batch": _batch}


# --------------------------------------------------------------------------- entry point
def _fail_everywhere(comm, e: Exception) -> int:
    """One line for a failure that may be this rank's alone; under MPI, end every rank."""
    where = f" (rank {comm.rank} of {comm.size})" if comm.size > 1 else ""
    if comm.rank > 0:
        time.sleep(1.0)  # if rank 0 failed too, its Abort ends this rank before it prints
    if os.environ.get("SPHERE_TRIAX_TRACEBACK"):
        traceback.print_exc()
    print(
        f"sphere-triax: error{where}: {type(e).__name__}: {_one_line(e)}",
        file=sys.stderr,
        flush=True,
    )
    if comm.size > 1:
        comm.Abort(EXIT_FAILURE)
    return EXIT_FAILURE


def main(argv: list[str] | None = None) -> int:
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    try:
        args = _parser().parse_args(argv)
        return COMMANDS[args.command](args, comm)
    except USER_ERRORS as e:  # raised on every rank alike
        if comm.rank == 0:
            print(f"sphere-triax: error: {_one_line(e)}", file=sys.stderr, flush=True)
        return EXIT_USER_ERROR
    except OutputError as e:  # raised on every rank alike
        if comm.rank == 0:
            print(f"sphere-triax: error: {_one_line(e)}", file=sys.stderr, flush=True)
        return EXIT_FAILURE
    except Exception as e:
        return _fail_everywhere(comm, e)


if __name__ == "__main__":
    sys.exit(main())
