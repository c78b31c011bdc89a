"""The verbs of many runs: ``study`` (a preset or a spec: batch jobs and the fit; a spec
with [loadings]: one process per run and the front) and ``batch`` (a spec's runs on MPI
groups or as a SLURM job array)."""

from __future__ import annotations

import dataclasses
import shlex
import sys
from pathlib import Path

from sphere_triax.commands.common import (
    EXIT_FAILURE,
    UsageError,
    decide_on_rank0,
    fit,
    print_notes,
)


def study(args, comm) -> int:
    """A preset or a spec without [loadings]: batch jobs, then the fit; a spec with
    [loadings] (a sweep): one process per run, then the front."""
    from sphere_triax.runs.spec import load_spec
    from sphere_triax.study import PRESETS

    if args.preset not in PRESETS and not args.preset.endswith(".toml"):
        raise UsageError(
            f"study {args.preset}: neither a preset ({', '.join(PRESETS)}) nor a .toml spec file"
        )
    sweep_options = {
        "--only": args.only,
        "--part": args.part,
        "--results": args.results,
        "--np": args.np != 1,
        "--dry-run": args.dry_run,
        "--no-warm-up": args.no_warm_up,
    }
    batch_options = {"--ranks-per-job": args.ranks_per_job is not None}
    batch_options["--retry-failed"] = args.retry_failed
    if args.preset not in PRESETS and load_spec(args.preset, what="study file").loadings:
        _refuse(args.preset, batch_options, "only for a preset or a spec without [loadings] "
                "(a sweep runs each run as a process of its own: --np)")  # fmt: skip
        return sweep(args, comm)
    _refuse(args.preset, sweep_options, "only for a sweep file (a spec with [loadings])")
    return study_preset(args, comm)


def _refuse(what: str, given: dict, rule: str) -> None:
    """One line naming the options given that ``what`` does not take."""
    misplaced = [k for k, v in given.items() if v]
    if misplaced:
        raise UsageError(f"study {what}: {', '.join(misplaced)}: {rule}")


def estimated_seconds(scene) -> float:
    """The estimate of every run a scene makes (Richardson: also the one at 2h)."""
    from sphere_triax.estimate import estimate

    seconds = estimate(scene).seconds
    if scene.stepping.richardson:
        h = 2 * scene.stepping.max_strain_increment
        stepping = dataclasses.replace(scene.stepping, richardson=False, max_strain_increment=h)
        seconds += estimate(dataclasses.replace(scene, stepping=stepping)).seconds
    return seconds


def prepare_sweep(args):
    from sphere_triax.estimate import estimate, physical_memory_mb
    from sphere_triax.run_folder import check_writable
    from sphere_triax.sweep import load_sweep, mpirun_command, select

    if args.np < 1:
        raise UsageError(f"--np {args.np}: must be >= 1")
    if args.np > 1 and mpirun_command() is None:
        raise UsageError(f"--np {args.np}: no mpirun found beside {sys.executable} or on PATH")
    sweep = load_sweep(args.preset)
    print_notes(sweep.notes)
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


def sweep(args, comm) -> int:
    """A sweep file: every run not done yet, one process each, then the front."""
    if comm.size > 1:
        raise UsageError(
            "study SWEEP.toml: start a sweep as one process (each run is a process of its "
            "own; --np N runs each on N MPI processes)"
        )
    from sphere_triax.analysis.front_report import write_front
    from sphere_triax.estimate import estimate
    from sphere_triax.sweep import is_done, ledger_rows, run_sweep

    sweep, runs = prepare_sweep(args)
    if args.dry_run:
        todo = 0.0
        rows = ledger_rows(args.results)
        for r in runs:
            done = is_done(args.out, r, rows)
            seconds = estimated_seconds(r.scene)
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


def has_curves(folder: Path) -> bool:
    return (folder / "curves.h5").is_file() or (folder / "curves.csv").is_file()


def study_preset(args, comm) -> int:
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
        print_notes(spec.notes)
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

    plan = decide_on_rank0(comm, prepare)
    status = batch.run(plan, comm, label="study", quiet=args.quiet)
    after_run.analyse(comm, lambda: after_run.batch_folders(plan))
    if status not in (0, EXIT_FAILURE):  # interrupted: the same command continues
        return status

    def what_to_fit():
        entries = batch.read_manifest(plan.out)
        names = [job.name for job in plan.batch.jobs]
        unfinished = [n for n in names if entries[n]["status"] != "completed"]
        folders = [plan.out / n for n in names if has_curves(plan.out / n)]
        if unfinished:
            runs = f"{len(unfinished)} run" + ("s" if len(unfinished) > 1 else "")
            print(f"study: {runs} did not complete: {', '.join(unfinished)}")
        if not folders:
            print("study: no run holds curves: nothing to fit")
        return folders, bool(unfinished)

    folders, unfinished = decide_on_rank0(comm, what_to_fit)
    if not folders:
        return EXIT_FAILURE
    # every rank fits a share of the materials; the fit says which runs are incomplete
    # (fitted up to their last converged step)
    fitted = fit(folders, plan.out / "table1", "first_order", unfinished, comm)
    return fitted or status


def batch(args, comm) -> int:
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
            print_notes(plan.batch.notes)
            if args.emit_slurm is None:
                return plan
            path = batch.emit_slurm(plan, args.emit_slurm, args.retry_failed)
        except batch.BatchError as e:
            raise UsageError(str(e)) from None
        print(f"batch: {len(plan.batch.jobs)} jobs; submit them with: sbatch {path}")
        return None

    plan = decide_on_rank0(comm, prepare)
    if plan is None:
        return 0
    status = batch.run(plan, comm)
    after_run.analyse(comm, lambda: after_run.batch_folders(plan))
    return status
