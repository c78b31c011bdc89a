"""Quasi-static load stepping with cutback and recovery.

The run must land exactly on the reported strains, survive hard steps and never advance a
failed one. Each reported interval is split into equal sub-steps no larger than
``stepping.max_strain_increment`` (so a run at half the increment refines every sub-step of
the other exactly, which Richardson extrapolation needs). Each attempt starts from a
checkpoint of the whole problem state; a diverged Newton solve restores it and tries again
at ``stepping.cutback_factor`` of the sub-step (a quarter by default). After a converged
sub-step the step doubles back towards the nominal one unless Newton needed more than half
its iterations, so one hard sub-step does not slow the rest of the run. A sub-step that
fails at ``nominal / 2**max_cutbacks`` (the floor) has the reported interval done again at
half the nominal sub-step (:data:`INTERVAL_RETRIES` times), then stops the run cleanly, with
every converged step kept: no crawl. With ``stepping.stiffening_limit`` (on by default) a
converged sub-step also caps the next one by the growth of the wall-force rate beyond a
power law, where it grew over the sub-step before too (the stage-4 onset), before Newton
fails there.
"""

from __future__ import annotations

import logging
import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sphere_triax import interrupt
from sphere_triax.plastic_zones import PlasticZones
from sphere_triax.progress import STEP_LOGGER
from sphere_triax.solver import ParticleProblem, ProblemState

#: One line per sub-step (converged or cut back): plain progress, replaced by a bar on a
#: terminal (progress.py).
step_log = logging.getLogger(STEP_LOGGER)

GROWTH = 2.0  # back towards the nominal sub-step after a converged one

#: A reported interval whose sub-step reaches the floor of max_cutbacks halvings is done
#: again from its start with half the nominal sub-step, up to this many times, before the
#: run stops. Newton can meet a state that no smaller sub-step gets past, made by the path
#: of the larger sub-steps before it (1:1:1 at 0.12 mm with the default poles and steps of
#: 0.01 stopped at strain 0.0725, at 0.05 mm at 0.081; the same meshes at 0.005 complete:
#: benchmarks/results/newton.md). A run that never reaches the floor is not affected, nor
#: one with stepping.max_cutbacks = 0 (no halving at all).
INTERVAL_RETRIES = 2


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
    # Richardson (stepping.richardson): extrapolated forces and the estimated error of
    # ``force`` (force_estimate - force); None for a plain run
    force_estimate: np.ndarray | None = None
    force_error: np.ndarray | None = None
    # the truncated-sphere model's assumptions, measured: contact area of each
    # wall (mm^2, full particle), and the free surface's best-fit radius about the centre
    # and the RMS deviation from it (mm; NaN once no free surface is left)
    contact_area: np.ndarray | None = None
    free_radius: float = float("nan")
    free_radius_spread: float = float("nan")
    #: Newton iterations since the previous record that the run did not keep: its failed
    #: (cut-back) attempts, and the converged sub-steps an interval retry discarded; the
    #: work ``newton_iterations`` (the kept sub-steps only) leaves out
    failed_iterations: int = 0


@dataclass
class LoadingState:
    """Where the load stepping stands between two sub-steps: with the problem's fields, all
    that the next sub-step depends on (a checkpoint holds it; checkpoint.py)."""

    step: int  # the reported interval in progress (1 = the first; len(report) + 1 = done)
    time: float  # the converged time, s
    dt: float | None  # the next sub-step, s (None before the first)
    #: inside the interval: its start (sub-step clamp, predictor reset at a reversal) is
    #: done and the counters below are its own; False: the interval has not started
    started: bool = False
    newton_iterations: int = 0  # since the last record
    substeps: int = 0
    cutbacks: int = 0
    previous: ProblemState | None = None  # the converged state before, for the predictor
    wall_time: float = 0.0  # elapsed run time, s
    failed_iterations: int = 0  # since the last record (StepRecord.failed_iterations)
    #: (|F(t) - F(t - dt)| / dt, t - dt / 2, g) of the last converged sub-step (N/s, the
    #: wall forces as a vector; s; -): the force rate, the time it belongs to and the growth
    #: g that :func:`stiffening` measured with it, for stepping.stiffening_limit; None before
    #: the first sub-step and after a reversal
    force_rate: tuple[float, float, float] | None = None


def stiffening(rate, rate_new) -> float:
    """The growth g of the wall-force rate between two converged sub-steps beyond what a
    power law F ~ strain^2 gives: ln(r_new / r) - ln(t_new / t), with (r, t) the rate over a
    sub-step and the time of its middle (the rate over a sub-step is the derivative there,
    to second order). The rate of F ~ strain^n grows like strain^(n - 1), so first contact
    (Hertz, n = 1.5) and fully plastic contact (n = 1) give g <= 0 and leave the sub-step
    alone; the stage-4 onset (the force triples within 0.01 of strain near 0.2) gives g
    nearly ln(r_new / r). 0 when there is nothing to compare. The time counts from the
    start of the run: after a reversal of the walls (where the rates start again) the
    allowance is smaller than the strain since the reversal would give."""
    if rate is None or rate[0] <= 0 or rate_new[0] <= 0 or rate[1] <= 0:
        return 0.0
    return math.log(rate_new[0] / rate[0]) - math.log(rate_new[1] / rate[1])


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
    #: the signal (SIGINT, SIGTERM) that interrupted the run, 0 = none
    interrupted: int = 0
    #: where the stepping ended: the last converged state (what a final checkpoint holds)
    state: LoadingState | None = None


def measure(
    problem: ParticleProblem,
    zones,
    step: int,
    its: int,
    substeps: int,
    cutbacks: int,
    t0,
    failed: int = 0,
):
    m = problem.measurements
    force = m.wall_forces()
    plastic_fraction, coalesced = zones.measure() if zones else (0.0, {})
    radius, spread = m.free_surface_radius()
    return StepRecord(
        step=step,
        time=problem.time,
        displacement=problem.wall_displacements(problem.time),
        force=force,
        newton_iterations=its,
        substeps=substeps,
        cutbacks=cutbacks,
        volume_ratio=m.volume_ratio(),
        max_penetration=m.max_penetration(),
        mean_penetration=m.mean_penetration(force),
        wall_time=_time.perf_counter() - t0,
        free_surface_fraction=m.free_surface_fraction(),
        plastic_volume_fraction=plastic_fraction,
        coalesced=coalesced,
        contact_area=m.contact_areas(),
        free_radius=radius,
        free_radius_spread=spread,
        failed_iterations=failed,
    )


def run_loading(
    problem: ParticleProblem,
    on_record: Callable[[StepRecord, RunOutcome, LoadingState], None] | None = None,
    refine: int = 1,
    coarsen: int = 1,
    resume: tuple[LoadingState, list[StepRecord]] | None = None,
    on_substep: Callable[[int, float, float, int], None] | None = None,
) -> RunOutcome:
    """Drive the walls through the scene's reported strains; returns every converged record.

    Each reported interval gets ``refine * ceil(interval / (coarsen * max_strain_increment))``
    equal sub-steps, so the runs (refine, coarsen) = (2, 2) and (1, 2) are a pair whose
    first halves every sub-step of the second exactly (what Richardson extrapolation
    needs); (1, 1) is a plain run. ``on_record`` gets each record with the state the
    stepping goes on from; ``on_substep(step, time, strain, newton_iterations)`` each
    converged sub-step (progress.RunBar.substep; not collective). ``resume`` = (state,
    records so far) continues a run whose fields the problem already holds (a restored
    checkpoint) exactly where it was. A signal (interrupt.py) stops the run at its last
    converged state, on every rank."""
    scene = problem.scene
    comm = problem.comm
    report = scene.report_times()
    targets = [t for t, _, _ in report]
    strains = [e for _, e, _ in report]
    segments = [seg for _, _, seg in report]
    outcome = RunOutcome(completed=False, message="")
    zones = PlasticZones(problem) if problem.history else None
    if resume is None:
        t0 = _time.perf_counter()
        problem.set_time(0.0)
        loading = LoadingState(step=1, time=0.0, dt=None)
        outcome.records.append(measure(problem, zones, 0, 0, 0, 0, t0))
        if on_record:
            on_record(outcome.records[-1], outcome, loading)
    else:
        loading, records = resume
        t0 = _time.perf_counter() - loading.wall_time
        outcome.records = list(records)
        problem.set_time(loading.time)

    t, dt, previous = loading.time, loading.dt, loading.previous
    dt_max = coarsen * scene.stepping.max_strain_increment * scene.time_scale()
    max_cutbacks = scene.stepping.max_cutbacks
    cut = scene.stepping.cutback_factor
    hard = max(1, scene.newton.max_iterations // 2)  # more: do not grow the step
    limit = scene.stepping.stiffening_limit
    rate = loading.force_rate
    force_now = problem.measurements.wall_forces() if limit > 0 else None

    def state_now(k, started=True):
        return LoadingState(
            k,
            t,
            dt,
            started,
            its_total,
            substeps,
            cutbacks,
            previous,
            _time.perf_counter() - t0,
            its_failed,
            rate,
        )

    def interrupted(k, signum):
        strain_now = scene.loading.strain_at(t / scene.time_scale())
        outcome.interrupted = signum
        outcome.state = state_now(k)
        outcome.message = (
            f"interrupted by {interrupt.name(signum)} at strain {strain_now:.6g}; last "
            f"reported step {outcome.records[-1].step} (resume continues from strain "
            f"{strain_now:.6g})"
        )
        return outcome

    for k in range(loading.step, len(targets) + 1):
        target, strain = targets[k - 1], strains[k - 1]
        previous_target = targets[k - 2] if k > 1 else 0.0
        interval = target - previous_target
        nominal = interval / (refine * max(1, math.ceil(interval / dt_max - 1e-9)))
        floor = nominal / 2**max_cutbacks
        if k == loading.step and loading.started:
            its_total, substeps, cutbacks, its_failed = (
                loading.newton_iterations,
                loading.substeps,
                loading.cutbacks,
                loading.failed_iterations,
            )
        else:
            if k > 1 and segments[k - 1] != segments[k - 2]:
                previous = None  # the walls reverse: do not extrapolate across the turn
                rate = None
            dt = nominal if dt is None else min(max(dt, floor), nominal)
            its_total = substeps = cutbacks = its_failed = 0
        # the interval's start, for a retry at finer sub-steps (INTERVAL_RETRIES)
        start = (problem.checkpoint(), previous, t, its_total, substeps, rate, force_now)
        retries = INTERVAL_RETRIES if max_cutbacks > 0 else 0  # 0: the scene wants no halving
        while target - t > 1e-12 * targets[-1]:
            signum = interrupt.collective(comm)
            if signum:
                return interrupted(k, signum)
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
                step_log.info(
                    "step %d strain %.6f: converged (reason %d) in %d Newton iterations",
                    k,
                    strain_try,
                    result.reason,
                    result.iterations,
                )
                if on_substep is not None:
                    on_substep(k, t, strain_try, result.iterations)
                dt = dt_try if result.iterations > hard else min(GROWTH * dt_try, nominal)
                if limit > 0:
                    force_new = problem.measurements.wall_forces()
                    rate_new = (
                        float(np.linalg.norm(force_new - force_now)) / dt_try,
                        t - 0.5 * dt_try,
                    )
                    g_new = stiffening(rate, rate_new)
                    # growth sustained over the last two sub-steps: a coarse contact's
                    # force rate jumps by +-50 % from one sub-step to the next, as
                    # facet quadrature points come into contact (hard cases 05, 06)
                    g = g_new if rate is not None and rate[2] > 0 else 0.0
                    if g > 0:
                        # at the same growth, a sub-step of ln(limit) / g times the distance
                        # between the two middles sees it grow by `limit` (never below the
                        # floor)
                        capped = max(floor, math.log(limit) / g * (rate_new[1] - rate[1]))
                        if capped < dt:
                            dt = capped
                            step_log.info(
                                "step %d strain %.6f: the wall-force rate grew by %.3g beyond "
                                "F ~ strain^2 (two sub-steps running); next sub-step at most "
                                "%.3g strain (stiffening_limit)",
                                k,
                                strain_try,
                                math.exp(g),
                                dt / scene.time_scale(),
                            )
                    force_now, rate = force_new, (*rate_new, g_new)
                continue
            problem.restore(state)
            if result.interrupted:  # the signal stopped Newton: not a failed step
                return interrupted(k, result.interrupted)
            cutbacks += 1
            its_failed += result.iterations
            step_log.info(
                "step %d strain %.6f: diverged (reason %d) after %d iterations; cutback %d",
                k,
                strain_try,
                result.reason,
                result.iterations,
                cutbacks,
            )
            # the floor is tried before the interval gives up (a quarter can step past it);
            # min: a sub-step at the floor stretched over a sliver before the target
            # (dt_try > dt) is at the floor too, else it would be tried again and again
            at_floor = min(dt, dt_try) <= floor * (1 + 1e-9)
            if at_floor and retries > 0:
                retries -= 1
                nominal, floor = 0.5 * nominal, 0.5 * floor
                state0, previous, t, its_start, substeps_start, rate, force_now = start
                problem.restore(state0)
                problem.set_time(t)
                # cut-backs and failed iterations stay counted, and the converged work the
                # retry discards joins the latter (the interval's sub-steps are redone)
                its_failed += its_total - its_start
                its_total, substeps = its_start, substeps_start
                dt = nominal
                step_log.info(
                    "step %d: the floor was reached; the interval again from strain %.6f with "
                    "a nominal sub-step of %.3g strain (retry %d of %d)",
                    k,
                    scene.loading.strain_at(t / scene.time_scale()),
                    nominal / scene.time_scale(),
                    INTERVAL_RETRIES - retries,
                    INTERVAL_RETRIES,
                )
                continue
            if at_floor:
                dt = dt_try  # a resume tries this sub-step again (with other options, say)
                outcome.state = state_now(k)
                strain_now = scene.loading.strain_at(t / scene.time_scale())
                outcome.message = (
                    f"stopped at strain {strain_now:.6g} (target {strain:.6g}): Newton did not "
                    f"converge (PETSc reason {result.reason}) at a sub-step of "
                    f"{dt_try / scene.time_scale():.3g} strain, the floor of {max_cutbacks} "
                    "halvings of the nominal one"
                    + (
                        f" (after {INTERVAL_RETRIES} retries of the interval at half the "
                        "nominal sub-step)"
                        if INTERVAL_RETRIES and max_cutbacks > 0
                        else ""
                    )
                )
                return outcome
            dt = max(cut * dt_try, floor)
        outcome.records.append(
            measure(problem, zones, k, its_total, substeps, cutbacks, t0, its_failed)
        )
        its_total = substeps = cutbacks = its_failed = 0
        outcome.state = state_now(k + 1, started=False)
        if on_record:
            on_record(outcome.records[-1], outcome, outcome.state)
    outcome.completed = True
    outcome.message = f"completed: strain {strains[-1]:.6g} reached"
    return outcome
