"""Quasi-static load stepping with cutback and recovery.

The run must land exactly on the reported strains, survive hard steps and never advance a
failed one. Each reported interval is split into equal sub-steps no larger than
``solver.max_strain_increment`` (so a run at half the increment refines every sub-step of
the other exactly, which Richardson extrapolation needs). Each attempt starts from a
checkpoint of the whole problem state; a diverged Newton solve restores it and halves the
sub-step. After a converged sub-step the step doubles back towards the nominal one unless
Newton needed more than half its iterations, so one hard sub-step does not slow the rest of
the run. A sub-step below ``nominal / 2**max_cutbacks`` (the floor) stops the run cleanly,
with every converged step kept: no crawl.
"""

from __future__ import annotations

import logging
import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sphere_triax.plastic_zones import PlasticZones
from sphere_triax.solver import ParticleProblem

log = logging.getLogger("sphere_triax")

GROWTH = 2.0  # back towards the nominal sub-step after a converged one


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
    # Richardson (solver.richardson): extrapolated forces and the estimated error of
    # ``force`` (force_estimate - force); None for a plain run
    force_estimate: np.ndarray | None = None
    force_error: np.ndarray | None = None


@dataclass
class RunOutcome:
    completed: bool
    message: str
    records: list[StepRecord] = field(default_factory=list)
    #: the run at twice the sub-step that a Richardson run extrapolates from (else None)
    companion: RunOutcome | None = None
    #: seconds in residual / jacobian assembly, SNES solves, history updates (this rank's
    #: ParticleProblem.timings at the end of this run; the companion has its own)
    timings: dict[str, float] = field(default_factory=dict)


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
    refine: int = 1,
    coarsen: int = 1,
) -> RunOutcome:
    """Drive the walls through the scene's reported strains; returns every converged record.

    Each reported interval gets ``refine * ceil(interval / (coarsen * max_strain_increment))``
    equal sub-steps, so the runs (refine, coarsen) = (2, 2) and (1, 2) are a pair whose
    first halves every sub-step of the second exactly (what Richardson extrapolation
    needs); (1, 1) is a plain run."""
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
    dt_max = coarsen * scene.solver.max_strain_increment * scene.time_scale()
    max_cutbacks = scene.solver.max_cutbacks
    hard = max(1, scene.solver.max_newton_iterations // 2)  # more: do not grow the step
    previous = None  # the converged state before the current one, for the predictor
    dt = None
    for k, (target, strain) in enumerate(zip(targets, strains, strict=True), start=1):
        if k > 1 and segments[k - 1] != segments[k - 2]:
            previous = None  # the walls reverse: do not extrapolate across the turn
        interval = target - previous_target
        nominal = interval / (refine * max(1, math.ceil(interval / dt_max - 1e-9)))
        floor = nominal / 2**max_cutbacks
        dt = nominal if dt is None else min(max(dt, floor), nominal)
        its_total = substeps = cutbacks = 0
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
                log.info(
                    "step %d strain %.6f: converged (reason %d) in %d Newton iterations",
                    k,
                    strain_try,
                    result.reason,
                    result.iterations,
                )
                dt = dt_try if result.iterations > hard else min(GROWTH * dt_try, nominal)
                continue
            problem.restore(state)
            cutbacks += 1
            log.info(
                "step %d strain %.6f: diverged (reason %d) after %d iterations; cutback %d",
                k,
                strain_try,
                result.reason,
                result.iterations,
                cutbacks,
            )
            dt = 0.5 * dt_try
            if dt < floor * (1 - 1e-9):
                strain_now = scene.loading.strain_at(t / scene.time_scale())
                outcome.message = (
                    f"stopped at strain {strain_now:.6g} (target {strain:.6g}): Newton did not "
                    f"converge (PETSc reason {result.reason}) at a sub-step of "
                    f"{dt_try / scene.time_scale():.3g} strain, the floor of {max_cutbacks} "
                    "halvings of the nominal one"
                )
                return outcome
        previous_target = target
        outcome.records.append(measure(problem, zones, k, its_total, substeps, cutbacks, t0))
        if on_record:
            on_record(outcome.records[-1], outcome)
    outcome.completed = True
    outcome.message = f"completed: strain {strains[-1]:.6g} reached"
    return outcome
