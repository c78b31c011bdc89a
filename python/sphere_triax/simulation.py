"""One scene from start to end: mesh, problem, load stepping, result files."""

from __future__ import annotations

import logging
import time
from pathlib import Path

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
    """Run ``scene``; with ``out_dir`` write its result folder as the steps converge."""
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
    writer = RunWriter(out_dir, scene, problem, comm) if out_dir is not None else None

    def on_record(record, outcome):
        if writer is None:
            return
        writer.write_fields(record.step, record.time)
        writer.write_curves(outcome.records, "running", time.perf_counter() - t0)

    outcome = run_loading(problem, on_record)
    if writer is not None:
        last = outcome.records[-1]
        writer.write_fields(last.step, last.time, last=True)
        writer.finish(outcome, time.perf_counter() - t0)
    log.info("%s (%.1f s)", outcome.message, time.perf_counter() - t0)
    return outcome, problem
