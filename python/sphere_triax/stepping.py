"""Quasi-static load stepping with cutback and growth.

The run must land exactly on the reported strains, survive hard steps and never advance a
failed one. Each attempt starts from a checkpoint of the whole problem state; a diverged
Newton solve restores it (displacement and every history field) and halves the step. After
an easy step (few Newton iterations) the step grows again, up to the reporting interval. A
step that cannot be cut further stops the run cleanly, with every converged step kept.
"""

from __future__ import annotations

import logging
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sphere_triax.plastic_zones import PlasticZones
from sphere_triax.solver import ParticleProblem

log = logging.getLogger("sphere_triax")

EASY_ITERATIONS = 5  # Newton iterations at or below which the next step may grow
GROWTH = 1.5


@dataclass
class StepRecord:
    """One reported state of the particle (full-particle forces, N; displacements, mm)."""

    step: int
    time: float
    displacement: np.ndarray  # d_x, d_y, d_z
    force: np.ndarray  # F_x, F_y, F_z
    newton_iterations: int  # summed over the sub-steps since the previous record
    substeps: int
    cutbacks: int
    volume_ratio: float
    max_penetration: float  # at the surface nodes
    mean_penetration: float  # force-weighted, at the quadrature points the penalty acts on
    wall_time: float
    free_surface_fraction: float
    plastic_volume_fraction: float  # volume fraction that flowed in the last sub-step
    coalesced: dict[str, bool]  # connected plastic zones, see plastic_zones.py


@dataclass
class RunOutcome:
    completed: bool
    message: str
    records: list[StepRecord] = field(default_factory=list)


def measure(problem: ParticleProblem, zones, step: int, its: int, substeps: int, cutbacks: int, t0):
    force = problem.wall_forces()
    plastic_fraction, coalesced = zones.measure() if zones else (0.0, {})
    return StepRecord(
        step=step,
        time=problem.time,
        displacement=problem.wall_displacements(problem.time),
        force=force,
        newton_iterations=its,
        substeps=substeps,
        cutbacks=cutbacks,
        volume_ratio=problem.volume_ratio(),
        max_penetration=problem.max_penetration(),
        mean_penetration=problem.mean_penetration(force),
        wall_time=_time.perf_counter() - t0,
        free_surface_fraction=problem.free_surface_fraction(),
        plastic_volume_fraction=plastic_fraction,
        coalesced=coalesced,
    )


def run_loading(
    problem: ParticleProblem,
    on_record: Callable[[StepRecord, RunOutcome], None] | None = None,
) -> RunOutcome:
    """Drive the walls through the scene's reported strains; returns every converged record."""
    scene = problem.scene
    report = scene.report_times()
    targets = [t for t, _, _ in report]
    strains = [e for _, e, _ in report]
    segments = [seg for _, _, seg in report]
    t0 = _time.perf_counter()
    outcome = RunOutcome(completed=False, message="")
    problem.set_time(0.0)
    zones = PlasticZones(problem) if problem.history else None
    outcome.records.append(measure(problem, zones, 0, 0, 0, 0, t0))
    if on_record:
        on_record(outcome.records[-1], outcome)

    t = 0.0
    previous_target = 0.0
    dt_max = scene.solver.max_strain_increment * scene.time_scale()
    dt = min(targets[0], dt_max)
    max_cutbacks = scene.solver.max_cutbacks
    previous = None  # the converged state before the current one, for the predictor
    for k, (target, strain) in enumerate(zip(targets, strains, strict=True), start=1):
        if k > 1 and segments[k - 1] != segments[k - 2]:
            previous = None  # the walls reverse: do not extrapolate across the turn
        interval = min(target - previous_target, dt_max)
        dt = min(dt, interval)
        its_total = substeps = cutbacks = in_row = 0
        while target - t > 1e-12 * targets[-1]:
            dt_try = min(dt, target - t)
            # Do not leave a sliver smaller than a tenth of the step before the target.
            if target - (t + dt_try) < 0.1 * dt_try:
                dt_try = target - t
            state = problem.checkpoint()
            problem.predict(state, previous, t + dt_try)
            problem.set_time(t + dt_try)
            result = problem.solve()
            strain_try = scene.loading.strain_at((t + dt_try) / scene.time_scale())
            if result.converged:
                problem.commit()
                previous = state
                t += dt_try
                its_total += result.iterations
                substeps += 1
                in_row = 0
                log.info(
                    "step %d strain %.6f: converged (reason %d) in %d Newton iterations",
                    k,
                    strain_try,
                    result.reason,
                    result.iterations,
                )
                if result.iterations <= EASY_ITERATIONS:
                    dt = min(GROWTH * dt_try, interval)
                else:
                    dt = dt_try
                continue
            problem.restore(state)
            cutbacks += 1
            in_row += 1
            log.info(
                "step %d strain %.6f: diverged (reason %d) after %d iterations; cutback %d",
                k,
                strain_try,
                result.reason,
                result.iterations,
                cutbacks,
            )
            if in_row > max_cutbacks:
                strain_now = scene.loading.strain_at(t / scene.time_scale())
                outcome.message = (
                    f"stopped at strain {strain_now:.6g} (target {strain:.6g}): Newton did not "
                    f"converge (PETSc reason {result.reason}) after {max_cutbacks} cutbacks"
                )
                return outcome
            dt = 0.5 * dt_try
        previous_target = target
        outcome.records.append(measure(problem, zones, k, its_total, substeps, cutbacks, t0))
        if on_record:
            on_record(outcome.records[-1], outcome)
    outcome.completed = True
    outcome.message = f"completed: strain {strains[-1]:.6g} reached"
    return outcome
