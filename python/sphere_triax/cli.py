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
import dataclasses
import os
import shlex
import sys
import time
import traceback
from pathlib import Path

from sphere_triax import __version__
from sphere_triax.files import OutputError
from sphere_triax.run_folder import RunFolderError
from sphere_triax.scene import SceneError, check_petsc_option_name, load_scene
from sphere_triax.sweep import SweepError

EXIT_FAILURE = 1
EXIT_USER_ERROR = 2


class UsageError(ValueError):
    """A user error found by the command line itself (one line)."""


USER_ERRORS = (UsageError, SceneError, RunFolderError, SweepError)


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


def _one_line(text: str) -> str:
    return " ".join(str(text).split()) or "(no message)"


def _print_notes(notes) -> None:
    """The notes on old and removed scene keys, once each (call on rank 0 only)."""
    for note in dict.fromkeys(notes):
        print(f"sphere-triax: note: {note}", file=sys.stderr, flush=True)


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

        notes: list[str] = []
        scene = load_scene(args.scene, notes)
        _print_notes(notes)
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
    """Everything a run checks before it meshes: scene, options, size, result folder.
    Returns the scene and what to do (run_folder.prepare_run_folder: new, resume, completed)."""
    from sphere_triax.run_folder import prepare_run_folder

    notes: list[str] = []
    scene = load_scene(args.scene, notes)
    _print_notes(notes)
    for key, _ in args.petsc_option:
        check_petsc_option_name(key, f"-p {key}")
    too_big = _too_big(scene, args.scene)
    if too_big and not args.force:
        raise UsageError(f"{too_big}; give --force to run it anyway")
    mode = prepare_run_folder(
        args.out, overwrite=args.overwrite, resume=args.resume, scene_file=args.scene, scene=scene
    )
    return scene, mode


def _run(args, comm) -> int:
    from sphere_triax import after_run

    scene, mode = _decide_on_rank0(comm, lambda: _prepare_run(args))
    if mode == "completed":  # its stages, if a kill came between run.json and them
        after_run.analyse(comm, lambda: after_run.finished((), [args.out]))
        if comm.rank == 0:
            print(f"sphere-triax: {args.out}: the run already completed; nothing to resume")
        return 0

    from sphere_triax import interrupt, progress
    from sphere_triax.simulation import simulate

    # rank 0: a bar on a terminal (strain, forces, Newton, ETA), else a line per sub-step
    with interrupt.handling(), progress.run_output(comm.rank, args.quiet) as bar:
        outcome, _ = simulate(
            scene, args.out, comm, dict(args.petsc_option), resume=mode == "resume", progress=bar
        )
        after_run.analyse(comm, lambda: after_run.finished([args.out]))
    if outcome.interrupted:
        if comm.rank == 0:
            print(f"sphere-triax: {outcome.message}; results in {args.out}", file=sys.stderr)
        return interrupt.exit_status(outcome.interrupted)
    if comm.rank == 0:
        _print_table(outcome.records, scene.particle.radius)
        print(f"{outcome.message}; results in {args.out}")
    return 0 if outcome.completed else EXIT_FAILURE


def _fit(run_dirs, out: Path, consistency: str, allow_incomplete: bool = False, comm=None) -> int:
    """Fit Table 1 and write it: the inputs checked on rank 0, the materials fitted on all
    ranks of ``comm`` (each rank a share: analysis.fits.table1), the files written by rank 0."""
    from mpi4py import MPI

    from sphere_triax.analysis.assumptions import plot_assumptions
    from sphere_triax.analysis.table1 import (
        plot_fig3,
        table1,
        write_dem_parameters,
        write_table1,
    )
    from sphere_triax.run_folder import check_creatable, check_fit_inputs

    comm = comm or MPI.COMM_SELF

    def check():
        inputs = check_fit_inputs(run_dirs, allow_incomplete=allow_incomplete)
        check_creatable(out)
        return inputs

    inputs = _decide_on_rank0(comm, check)
    try:
        result = table1(run_dirs, consistency=consistency, comm=comm)
    except (SceneError, ValueError, KeyError) as e:  # the same error on every rank
        raise UsageError(_one_line(e)) from None

    def write():
        nonlocal result
        incomplete = [f"{i.folder} ({i.status})" for i in inputs if not i.complete]
        if incomplete:
            note = (
                f"Incomplete runs, fitted up to their last converged step: {', '.join(incomplete)}."
            )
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
        for t in result.materials:
            if t.assumptions:
                plot_assumptions(
                    f"sy = {t.key[0]:g} MPa, nu = {t.key[1]:g}, H = {t.fit.H:.1f} MPa",
                    t.assumptions,
                    out / f"assumptions_sy{t.key[0]:g}_nu{t.key[1]:g}.png",
                )
        print(paths["md"].read_text(), end="")
        return 0

    return _decide_on_rank0(comm, write)


def _fit_command(args, comm) -> int:
    return _fit(args.runs, args.out, args.consistency, args.allow_incomplete, comm)


def _study(args, comm) -> int:
    """A preset or a spec without [loadings]: batch jobs, then the fit; a spec with
    [loadings] (a sweep): one process per run, then the front."""
    from sphere_triax.runs.spec import load_spec
    from sphere_triax.study import PRESETS

    if args.preset not in PRESETS and not args.preset.endswith(".toml"):
        raise UsageError(
            f"study {args.preset}: neither a preset ({', '.join(PRESETS)}) nor a .toml spec file"
        )
    if args.preset not in PRESETS and load_spec(args.preset, what="study file").loadings:
        given = {
            "--ranks-per-job": args.ranks_per_job is not None,
            "--retry-failed": args.retry_failed,
        }
        misplaced = [k for k, v in given.items() if v]
        if misplaced:
            raise UsageError(
                f"study {args.preset}: {', '.join(misplaced)}: only for a preset or a spec "
                "without [loadings] (a sweep runs each run as a process of its own: --np)"
            )
        return _sweep(args, comm)
    given = {
        "--only": args.only,
        "--part": args.part,
        "--results": args.results,
        "--np": args.np != 1,
        "--dry-run": args.dry_run,
        "--no-warm-up": args.no_warm_up,
    }
    misplaced = [k for k, v in given.items() if v]
    if misplaced:
        raise UsageError(
            f"study {args.preset}: {', '.join(misplaced)}: only for a sweep file (a spec "
            "with [loadings])"
        )
    return _study_preset(args, comm)


def _estimated_seconds(scene) -> float:
    """The estimate of every run a scene makes (Richardson: also the one at 2h)."""
    from sphere_triax.estimate import estimate

    seconds = estimate(scene).seconds
    if scene.stepping.richardson:
        h = 2 * scene.stepping.max_strain_increment
        stepping = dataclasses.replace(scene.stepping, richardson=False, max_strain_increment=h)
        seconds += estimate(dataclasses.replace(scene, stepping=stepping)).seconds
    return seconds


def _prepare_sweep(args):
    from sphere_triax.estimate import estimate, physical_memory_mb
    from sphere_triax.run_folder import check_writable
    from sphere_triax.sweep import load_sweep, mpirun_command, select

    if args.np < 1:
        raise UsageError(f"--np {args.np}: must be >= 1")
    if args.np > 1 and mpirun_command() is None:
        raise UsageError(f"--np {args.np}: no mpirun found beside {sys.executable} or on PATH")
    sweep = load_sweep(args.preset)
    _print_notes(sweep.notes)
    runs = select(sweep, args.only or (), args.part)
    memory = physical_memory_mb()
    for r in runs:
        reasons = estimate(r.scene).beyond_limits(memory)
        if reasons and not args.force:
            raise UsageError(
                f"{args.preset}: {r.name}: too big to run (estimated: {'; '.join(reasons)}); "
                "give --force to run it anyway"
            )
    check_writable(args.out)
    if args.results is not None:
        check_writable(args.results, "--results")
    return sweep, runs


def _sweep(args, comm) -> int:
    """A sweep file: every run not done yet, one process each, then the front."""
    if comm.size > 1:
        raise UsageError(
            "study SWEEP.toml: start a sweep as one process (each run is a process of its "
            "own; --np N runs each on N MPI processes)"
        )
    from sphere_triax.analysis.front_report import write_front
    from sphere_triax.estimate import estimate
    from sphere_triax.sweep import is_done, ledger_rows, run_sweep

    sweep, runs = _prepare_sweep(args)
    if args.dry_run:
        todo = 0.0
        rows = ledger_rows(args.results)
        for r in runs:
            done = is_done(args.out, r, rows)
            seconds = _estimated_seconds(r.scene)
            todo += 0.0 if done else seconds
            print(
                f"{r.name}: {'done' if done else 'to run'}, ~{estimate(r.scene).dofs} dofs, "
                f"~{seconds:.0f} s estimated (one process)"
            )
        print(f"{len(runs)} runs selected; ~{todo / 3600:.2f} h estimated for those to run")
        return 0
    from sphere_triax import interrupt

    with interrupt.handling():
        progress = run_sweep(
            args.out,
            runs,
            args.np,
            echo=lambda s: print(s, flush=True),
            warm_up=not args.no_warm_up,
            results=args.results,
        )
    command = "sphere-triax " + shlex.join(args.argv)
    front, text = write_front(sweep, args.out, command, args.results)
    if not args.quiet:
        print(text, end="")
    done = sum(res.completed for res in front.runs.values())
    where = f" (copied to {args.results})" if args.results else ""
    stopped = (
        f"stopped by {interrupt.name(progress.interrupted)} (the same command continues); "
        if progress.interrupted
        else ""
    )
    print(
        f"sweep: {stopped}{len(progress.ran)} runs made, {len(progress.skipped)} done "
        f"earlier, {len(progress.failed)} did not complete; {done} of {len(front.runs)} runs "
        f"of the sweep completed; front in {args.out}/front.md, front.png{where}"
    )
    if progress.interrupted:
        return interrupt.exit_status(progress.interrupted)
    return EXIT_FAILURE if progress.failed else 0


def _has_curves(folder: Path) -> bool:
    return (folder / "curves.h5").is_file() or (folder / "curves.csv").is_file()


def _study_preset(args, comm) -> int:
    """The Table 1 matrix as batch jobs (batch.py: one folder per run, DIR/manifest.json,
    the world split into groups of --ranks-per-job, done runs skipped, interrupted ones
    resumed), then the fit of every run folder that holds curves."""
    from mpi4py import MPI

    from sphere_triax import after_run, batch
    from sphere_triax.runs.spec import load_spec
    from sphere_triax.study import PRESETS, load_preset

    where = f"study {args.preset}"

    def prepare():
        if args.preset in PRESETS:
            spec = load_preset(args.preset)
        else:
            spec = load_spec(args.preset, what="study file")
        _print_notes(spec.notes)
        ranks = spec.ranks_per_job if args.ranks_per_job is None else args.ranks_per_job
        if ranks < 1:
            raise UsageError(f"{where}: --ranks-per-job {ranks}: must be >= 1")
        if comm.size % ranks:
            raise UsageError(
                f"{where}: --ranks-per-job {ranks} does not divide the {comm.size} MPI "
                f"processes: start a multiple of {ranks} (mpirun -n {ranks}, ...)"
            )
        try:
            return batch.plan_batch(
                dataclasses.replace(spec, ranks_per_job=ranks),
                args.out,
                comm.size,
                where=where,
                retry_failed=args.retry_failed,
                force=args.force,
                thread_multiple=MPI.Query_thread() == MPI.THREAD_MULTIPLE,
            )
        except batch.BatchError as e:
            raise UsageError(str(e)) from None

    plan = _decide_on_rank0(comm, prepare)
    status = batch.run(plan, comm, label="study", quiet=args.quiet)
    after_run.analyse(comm, lambda: after_run.batch_folders(plan))
    if status not in (0, EXIT_FAILURE):  # interrupted: the same command continues
        return status

    def what_to_fit():
        entries = batch.read_manifest(plan.out)
        names = [job.name for job in plan.batch.jobs]
        unfinished = [n for n in names if entries[n]["status"] != "completed"]
        folders = [plan.out / n for n in names if _has_curves(plan.out / n)]
        if unfinished:
            runs = f"{len(unfinished)} run" + ("s" if len(unfinished) > 1 else "")
            print(f"study: {runs} did not complete: {', '.join(unfinished)}")
        if not folders:
            print("study: no run holds curves: nothing to fit")
        return folders, bool(unfinished)

    folders, unfinished = _decide_on_rank0(comm, what_to_fit)
    if not folders:
        return EXIT_FAILURE
    # every rank fits a share of the materials; the fit says which runs are incomplete
    # (fitted up to their last converged step)
    fitted = _fit(folders, plan.out / "table1", "first_order", unfinished, comm)
    return fitted or status


def _batch(args, comm) -> int:
    from mpi4py import MPI

    from sphere_triax import after_run, batch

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
            _print_notes(plan.batch.notes)
            if args.emit_slurm is None:
                return plan
            path = batch.emit_slurm(plan, args.emit_slurm, args.retry_failed)
        except batch.BatchError as e:
            raise UsageError(str(e)) from None
        print(f"batch: {len(plan.batch.jobs)} jobs; submit them with: sbatch {path}")
        return None

    plan = _decide_on_rank0(comm, prepare)
    if plan is None:
        return 0
    status = batch.run(plan, comm)
    after_run.analyse(comm, lambda: after_run.batch_folders(plan))
    return status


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
        # mpirun forwards what was printed before it tears the job down (as batch.py's
        # _end_everything): without the pause the line was lost (empty stderr) in one
        # fresh-clone CI run and in 2 of 45 runs of tests/test_mpi_failure.py; 0 of 20 with it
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
            print(f"sphere-triax: error: {_one_line(e)}", file=sys.stderr, flush=True)
        return EXIT_USER_ERROR
    except OutputError as e:  # raised on every rank alike
        if comm.rank == 0:
            print(f"sphere-triax: error: {_one_line(e)}", file=sys.stderr, flush=True)
        return EXIT_FAILURE
    except KeyboardInterrupt:  # SIGINT before a run installed its handler (interrupt.py)
        if comm.rank == 0:
            print("sphere-triax: interrupted (SIGINT)", file=sys.stderr, flush=True)
        return 130
    except Exception as e:
        return _fail_everywhere(comm, e)


if __name__ == "__main__":
    sys.exit(main())
