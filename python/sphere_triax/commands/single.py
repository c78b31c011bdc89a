"""The verbs of one run: ``check`` (the resolved scene and its estimate), ``run`` (one
scene into a run folder, serially or on MPI) and ``fit`` (Table 1 over run folders)."""

from __future__ import annotations

import sys
from pathlib import Path

from sphere_triax.commands.common import (
    EXIT_FAILURE,
    UsageError,
    decide_on_rank0,
    fit,
    print_notes,
)
from sphere_triax.scene import check_petsc_option_name, load_scene


def print_table(records, radius: float) -> None:
    print(f"{'step':>4} {'strain':>8} {'F_x [N]':>11} {'F_y [N]':>11} {'F_z [N]':>11} {'its':>4}")
    for r in records:
        f = r.force
        strain = max(r.displacement) / radius
        print(
            f"{r.step:4d} {strain:8.4f} {f[0]:11.4f} {f[1]:11.4f} {f[2]:11.4f} "
            f"{r.newton_iterations:4d}"
        )


def beyond_limits(scene, scene_path: Path) -> str | None:
    from sphere_triax.estimate import estimate, physical_memory_mb

    reasons = estimate(scene).beyond_limits(physical_memory_mb())
    if not reasons:
        return None
    return f"{scene_path}: too big to run (estimated: {'; '.join(reasons)})"


def check(args, comm) -> int:
    def work():
        from sphere_triax.estimate import estimate
        from sphere_triax.scene import scene_to_toml

        notes: list[str] = []
        scene = load_scene(args.scene, notes)
        print_notes(notes)
        print(scene_to_toml(scene), end="")
        print()
        for line in estimate(scene).lines():
            print(f"# {line}")
        too_big = beyond_limits(scene, args.scene)
        if too_big:
            print(f"# {too_big}: `run` refuses it unless given --force")
        return 0

    return decide_on_rank0(comm, work)


def prepare_run(args):
    """Everything a run checks before it meshes: scene, options, size, result folder.
    Returns the scene and what to do (run_folder.prepare_run_folder: new, resume, completed)."""
    from sphere_triax.run_folder import prepare_run_folder

    notes: list[str] = []
    scene = load_scene(args.scene, notes)
    print_notes(notes)
    for key, _ in args.petsc_option:
        check_petsc_option_name(key, f"-p {key}")
    too_big = beyond_limits(scene, args.scene)
    if too_big and not args.force:
        raise UsageError(f"{too_big}; give --force to run it anyway")
    mode = prepare_run_folder(
        args.out, overwrite=args.overwrite, resume=args.resume, scene_file=args.scene, scene=scene
    )
    return scene, mode


def run(args, comm) -> int:
    from sphere_triax import after_run

    scene, mode = decide_on_rank0(comm, lambda: prepare_run(args))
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
        print_table(outcome.records, scene.particle.radius)
        print(f"{outcome.message}; results in {args.out}")
    return 0 if outcome.completed else EXIT_FAILURE


def fit_command(args, comm) -> int:
    return fit(args.runs, args.out, args.consistency, args.allow_incomplete, comm)
