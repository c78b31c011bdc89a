"""One scene from start to end: mesh, problem, load stepping, result files."""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from sphere_triax.mesh import build_octant
from sphere_triax.output import RunWriter
from sphere_triax.scene import Scene
from sphere_triax.solver import ParticleProblem
from sphere_triax.stepping import RunOutcome, run_loading

log = logging.getLogger("sphere_triax")


def simulate(
    scene: Scene,
    out_dir: str | Path | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
    extra_options: dict[str, str] | None = None,
) -> tuple[RunOutcome, ParticleProblem]:
    """Run ``scene``; with ``out_dir`` write its result folder as the steps converge.

    With ``solver.richardson`` the scene is first run at twice its sub-step (no output),
    then at its sub-step, each sub-step of the first halved exactly; every record of the
    second carries the extrapolation 2 F(h) - F(2h) (the load-step error is first order,
    benchmarks/results/step_accuracy.md) and its difference to the raw force."""
    coarse = None
    if scene.solver.richardson:
        solver = dataclasses.replace(
            scene.solver,
            richardson=False,
            max_strain_increment=2 * scene.solver.max_strain_increment,
        )
        coarse_scene = dataclasses.replace(scene, solver=solver)
        log.info("Richardson: the run at twice the sub-step first")
        coarse, _ = _simulate(coarse_scene, None, comm, extra_options, refine=1)
        fine = dataclasses.replace(scene, solver=dataclasses.replace(solver, richardson=True))
        outcome, problem = _simulate(
            fine, out_dir, comm, extra_options, refine=2, coarse=coarse, written=scene
        )
        outcome.companion = coarse
        return outcome, problem
    return _simulate(scene, out_dir, comm, extra_options)


def _attach_estimate(record, coarse: RunOutcome | None) -> None:
    if coarse is None:
        return
    if record.step < len(coarse.records):
        other = coarse.records[record.step]
        record.force_estimate = 2.0 * record.force - other.force
    else:  # the coarse run stopped before this strain
        record.force_estimate = np.full(3, np.nan)
    record.force_error = record.force_estimate - record.force


def _simulate(scene, out_dir, comm, extra_options, refine=1, coarse=None, written=None):
    """``written``: the scene the result folder records (the user's, when ``scene`` is its
    Richardson fine run at 2h refined twice), so that its scene.toml loads to the same run."""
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
    writer = RunWriter(out_dir, written or scene, problem, comm) if out_dir is not None else None

    def on_record(record, outcome):
        _attach_estimate(record, coarse)
        if writer is None:
            return
        writer.write_fields(record.step, record.time)
        writer.write_curves(outcome.records, "running", time.perf_counter() - t0)

    outcome = run_loading(problem, on_record, refine=refine)
    outcome.timings = dict(problem.timings)  # the companion's problem is not returned
    if writer is not None:
        last = outcome.records[-1]
        writer.write_fields(last.step, last.time, last=True)
        writer.finish(outcome, time.perf_counter() - t0)
    log.info("%s (%.1f s)", outcome.message, time.perf_counter() - t0)
    return outcome, problem
