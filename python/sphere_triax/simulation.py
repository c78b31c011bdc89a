"""One scene from start to end: mesh, problem, load stepping, result files."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from sphere_triax import checkpoint, interrupt
from sphere_triax.mesh import build_octant
from sphere_triax.output import FieldSource, RunInfo, RunWriter
from sphere_triax.scene import Scene
from sphere_triax.solver import ParticleProblem
from sphere_triax.stepping import RunOutcome, Solve, run_loading

log = logging.getLogger("sphere_triax")


def simulate(
    scene: Scene,
    out_dir: str | Path | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
    extra_options: dict[str, str] | None = None,
    resume: bool = False,
    progress=None,
    solve: Solve | None = None,
) -> tuple[RunOutcome, ParticleProblem]:
    """Run ``scene``; with ``out_dir`` write its result folder as the steps converge.

    ``resume`` continues the run in ``out_dir`` from its checkpoint (the caller has checked
    that the folder's scene is ``scene``: run_folder.prepare_run_folder), at any process
    count. A SIGINT/SIGTERM (interrupt.py) ends the run at its last converged state, which
    is written like a stopped run's (status 'interrupted'); ``outcome.interrupted`` says so.

    With ``stepping.richardson`` the scene runs twice: at twice its sub-step (no output) and
    at its sub-step, each sub-step of the first halved exactly; every record of the second
    carries the extrapolation 2 F(h) - F(2h) (the load-step error is first order,
    benchmarks/results/step_accuracy.md) and its difference to the raw force. On one
    process the two runs follow each other; on several, the processes split in two halves
    that run them at the same time (the fine run on the half holding rank 0), so on 2 cores
    the pair costs about the wall time of its fine run alone. A resumed Richardson run runs
    its coarse companion again from the start (it writes nothing, so it has no checkpoint)
    and its fine run from the checkpoint.

    ``progress`` (a progress.RunBar, on the process that shows it; None elsewhere) follows
    each run: the fine run of a Richardson pair, and before it its coarse run when the two
    follow each other.

    ``solve`` (stepping.Solve) does each Newton solve of the run, or of both runs of a
    Richardson pair (default: the problem's; a test's makes chosen sub-steps fail)."""
    if not scene.stepping.richardson:
        return _simulate(
            scene, out_dir, comm, extra_options, resume=resume, progress=progress, solve=solve
        )
    if comm.size == 1:
        log.info("Richardson: the run at twice the sub-step first")
        coarse, problem = _simulate(
            scene,
            None,
            comm,
            extra_options,
            refine=1,
            coarsen=2,
            progress=progress,
            label="2h",
            solve=solve,
        )
        if coarse.interrupted:
            coarse.message = (
                f"interrupted by {interrupt.name(coarse.interrupted)} during the Richardson "
                "companion run (it writes nothing; the result folder is as it was)"
            )
            return coarse, problem
        return _simulate(
            scene,
            out_dir,
            comm,
            extra_options,
            refine=2,
            coarsen=2,
            companion=lambda: coarse,
            resume=resume,
            progress=progress,
            label="h",
            solve=solve,
        )
    fine_size = (comm.size + 1) // 2
    coarse_root = fine_size  # world rank of the coarse half's first process
    fine = comm.rank < fine_size
    half = comm.Split(0 if fine else 1, comm.rank)
    if fine:
        outcome, problem = _simulate(
            scene,
            out_dir,
            half,
            extra_options,
            refine=2,
            coarsen=2,
            companion=lambda: comm.bcast(None, root=coarse_root),
            resume=resume,
            progress=progress,
            label="h (2h beside it)",
            solve=solve,
        )
    else:
        coarse, problem = _simulate(
            scene, None, half, extra_options, refine=1, coarsen=2, solve=solve
        )
        comm.bcast(coarse, root=coarse_root)
        outcome = None
    outcome = comm.bcast(outcome, root=0)  # every process returns the fine run's outcome
    return outcome, problem


def _attach_estimates(records, coarse: RunOutcome) -> None:
    """2 F(h) - F(2h) at each reported step the coarse run reached (NaN beyond)."""
    for record in records:
        if record.step < len(coarse.records):
            other = coarse.records[record.step]
            record.force_estimate = 2.0 * record.force - other.force
        else:  # the coarse run stopped before this strain
            record.force_estimate = np.full(3, np.nan)
        record.force_error = record.force_estimate - record.force


def _with_companion_note(outcome, scene) -> str:
    """The fine run's message, and where its estimates end when the coarse run stopped
    before it: the fine run's own forces are complete, its F_*_est are NaN past that
    strain, and a run.json saying only "completed" would hide it."""
    coarse = outcome.companion
    if coarse.completed or coarse.interrupted or not outcome.records:
        return outcome.message
    last = coarse.records[-1]
    strain = scene.loading.strain_at(last.time / scene.time_scale())
    return (
        f"{outcome.message}; Richardson estimates only to strain {strain:.6g}: the run at "
        f"twice the sub-step {coarse.message}"
    )


def _writer(out_dir, scene, problem: ParticleProblem, comm, restart) -> RunWriter:
    """The run's writer, given what it writes of the problem: the discretisation's size and
    solver, the fields (if the scene writes them), the state for checkpoints (if it writes
    them)."""
    info = RunInfo(
        num_cells=problem.octant.num_cells,
        num_dofs=problem.num_dofs(),
        linear_solver=problem.newton.linear_solver,
        petsc_options=dict(problem.newton.options),
    )
    fields = None
    if scene.output.field_interval > 0:
        fields = FieldSource(
            problem.octant.mesh, problem.dx, problem.u, problem.field_expressions()
        )
    saver = None
    if scene.output.checkpoint_interval > 0:
        saver = checkpoint.StateSaver(problem)
    return RunWriter(out_dir, scene, comm, info, fields, saver, restart)


def _simulate(
    scene,
    out_dir,
    comm,
    extra_options,
    refine=1,
    coarsen=1,
    companion=None,
    resume=False,
    progress=None,
    label="run",
    solve=None,
):
    """One run. ``refine``/``coarsen`` scale its sub-steps (see run_loading); ``companion``
    returns the coarse run of a Richardson pair, called once this run's steps are done,
    before the result folder is finished (the running curves lack the estimates).
    ``resume``: from the checkpoint in ``out_dir``. ``progress``/``label``: its bar.
    ``solve``: run_loading's."""
    t0 = time.perf_counter()
    octant = build_octant(scene, comm)
    problem = ParticleProblem(scene, octant, extra_options)
    log.info(
        "octant: %d cells, %d dofs, walls %s, %s, penalty %.4g N/mm^3",
        octant.num_cells,
        problem.num_dofs(),
        problem.walls.describe(),
        "elastoplastic" if scene.plastic else "elastic",
        problem.walls.penalty.value,
    )
    restart = None
    if resume and out_dir is not None:
        restart = checkpoint.restore(Path(out_dir) / checkpoint.CHECKPOINT, problem)
        for record in restart.records:  # a Richardson run attaches them again at its end
            record.force_estimate = record.force_error = None
        t0 -= restart.loading.wall_time
        log.info(
            "resumed from %s at reported step %d, time %.6g s (written on %d processes)",
            checkpoint.CHECKPOINT,
            restart.records[-1].step,
            restart.loading.time,
            restart.mpi_size,
        )
    writer = _writer(out_dir, scene, problem, comm, restart) if out_dir is not None else None
    if progress is not None:
        progress.begin(scene, label, 0.0 if restart is None else restart.loading.time)
        if restart is not None:
            progress.record(restart.records[-1])

    def on_record(record, outcome, loading):
        if progress is not None:
            progress.record(record)
        if writer is None:
            return
        writer.write_fields(record.step, record.time)
        writer.write_curves(outcome.records, "running", time.perf_counter() - t0)
        writer.write_checkpoint(loading, outcome.records)

    outcome = run_loading(
        problem,
        on_record,
        refine=refine,
        coarsen=coarsen,
        resume=None if restart is None else (restart.loading, restart.records),
        on_substep=None if progress is None else progress.substep,
        solve=solve,
    )
    if companion is not None:  # collective with the coarse half: called even if interrupted
        outcome.companion = companion()
        _attach_estimates(outcome.records, outcome.companion)
        outcome.message = _with_companion_note(outcome, scene)
    outcome.timings = dict(problem.timings)  # the companion's problem is not returned
    if writer is not None:
        last = outcome.records[-1]
        if not outcome.interrupted:  # shut down quickly: the fields of the last record are
            writer.write_fields(last.step, last.time, last=True)  # not worth a SIGKILL
        writer.finish(outcome, time.perf_counter() - t0)
    if progress is not None:
        progress.close()
    log.info("%s (%.1f s)", outcome.message, time.perf_counter() - t0)
    return outcome, problem
