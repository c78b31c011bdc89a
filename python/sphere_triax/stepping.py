"""Quasi-static load stepping with cutback and recovery: a short controller over the
policies of step_policies.py.

The run must land exactly on the reported strains, survive hard steps and never advance a
failed one. Each reported interval is split into equal sub-steps no larger than
``stepping.max_strain_increment`` (so a run at half the increment refines every sub-step of
the other exactly, which Richardson extrapolation needs; :class:`~sphere_triax.
step_policies.Splitting`). Each attempt starts from a checkpoint of the whole problem
state; a diverged Newton solve restores it and tries again at ``stepping.cutback_factor`` of
the sub-step (a quarter by default). After a converged sub-step the step doubles back
towards the nominal one unless Newton needed more than half its iterations, so one hard
sub-step does not slow the rest of the run (:class:`~sphere_triax.step_policies.CutBack`).
A sub-step that fails at ``nominal / 2**max_cutbacks`` (the floor) has the reported
interval done again at half the nominal sub-step (:class:`~sphere_triax.step_policies.
IntervalRetry`, :data:`~sphere_triax.step_policies.INTERVAL_RETRIES` times), then stops
the run cleanly, with every converged step kept: no crawl. With
``stepping.stiffening_limit`` (off by default) a converged sub-step also caps the next one by
the growth of the wall-force rate beyond a power law, where it grew over the sub-step
before too (the stage-4 onset), before Newton fails there (:class:`~sphere_triax.
step_policies.StiffeningControl`).

Each Newton solve goes through a :data:`Solve` (default: the problem's own), so that a test
can make chosen sub-steps fail without touching the problem.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sphere_triax import interrupt, step_policies
from sphere_triax.newton import StepResult
from sphere_triax.plastic_zones import PlasticZones
from sphere_triax.progress import STEP_LOGGER
from sphere_triax.records import LoadingState, ProblemState, StepRecord
from sphere_triax.solver import ParticleProblem

#: One line per sub-step (converged or cut back): plain progress, replaced by a bar on a
#: terminal (progress.py).
step_log = logging.getLogger(STEP_LOGGER)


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


@dataclass(frozen=True)
class Attempt:
    """One Newton solve the stepping asks for: in reported interval ``step``, the sub-step
    from strain ``strain_from`` to ``strain_to`` (of the load path), on the interval's
    first pass (``retry`` 0) or its ``retry``-th redo (IntervalRetry)."""

    step: int
    strain_from: float
    strain_to: float
    retry: int = 0


#: What run_loading calls for each sub-step: the problem (predicted, walls placed) and the
#: attempt; returns Newton's result. A test hands run_loading its own, to make chosen
#: sub-steps fail (tests/conftest.py FaultPlan).
Solve = Callable[[ParticleProblem, Attempt], StepResult]


def newton_solve(problem: ParticleProblem, attempt: Attempt) -> StepResult:
    """The default :data:`Solve`: the problem's Newton."""
    return problem.solve()


@dataclass
class _IntervalStart:
    """What an interval retry goes back to."""

    state: ProblemState
    previous: ProblemState | None
    time: float
    tally: step_policies.Tally
    force_rate: tuple[float, float, float] | None
    force: np.ndarray | None


@dataclass
class _Stop:
    """Why an interval ended before its target: the floor (``message``), or a signal."""

    message: str = ""
    signal: int = 0


class _Stepper:
    """One run's stepping state between sub-steps, and its two moves: a reported interval
    (:meth:`interval`) and a sub-step in it (:meth:`sub_step`)."""

    def __init__(self, problem, policies: step_policies.Policies, solve, on_substep, loading, t0):
        self.problem, self.scene = problem, problem.scene
        self.policies, self.solve, self.on_substep, self.t0 = policies, solve, on_substep, t0
        self.t, self.dt, self.previous = loading.time, loading.dt, loading.previous
        self.tally = step_policies.Tally()
        policies.stiffening.last = loading.force_rate
        # the wall forces at the last converged state, for the force rate
        self.force = problem.measurements.wall_forces() if policies.stiffening.on else None

    def strain(self, t: float) -> float:
        return self.scene.loading.strain_at(t / self.scene.time_scale())

    def state(self, step: int, started: bool = True) -> LoadingState:
        tally = self.tally
        return LoadingState(
            step=step,
            time=self.t,
            dt=self.dt,
            started=started,
            newton_iterations=tally.newton_iterations,
            substeps=tally.substeps,
            cutbacks=tally.cutbacks,
            previous=self.previous,
            wall_time=_time.perf_counter() - self.t0,
            failed_iterations=tally.failed_iterations,
            force_rate=self.policies.stiffening.last,
        )

    def begin(self, nominal: float, resumed: LoadingState | None, reversal: bool) -> None:
        """The interval's start: the counters of a resumed one, else a reset of the
        predictor and of the force rate where the walls reverse (do not extrapolate across
        the turn), the first sub-step within [floor, nominal] and fresh counters."""
        if resumed is not None:
            self.tally = step_policies.Tally(
                resumed.newton_iterations,
                resumed.substeps,
                resumed.cutbacks,
                resumed.failed_iterations,
            )
            return
        if reversal:
            self.previous = None
            self.policies.stiffening.reset()
        self.dt = self.policies.cut_back.first(self.dt, nominal)
        self.tally = step_policies.Tally()

    def interval(self, k: int, target: float, strain: float, nominal: float, end: float):
        """Sub-steps up to ``target`` (s, reported strain ``strain``); None once there,
        else why not."""
        policies, problem = self.policies, self.problem
        retry = policies.retry
        retry.begin()
        start = _IntervalStart(
            problem.checkpoint(),
            self.previous,
            self.t,
            dataclasses.replace(self.tally),
            policies.stiffening.last,
            self.force,
        )
        while target - self.t > 1e-12 * end:
            signum = interrupt.collective(problem.comm)
            if signum:
                return _Stop(signal=signum)
            h = policies.splitting.clip(self.dt, self.t, target)
            result = self.sub_step(k, h, nominal, retry.used)
            if result.converged:
                continue
            if result.interrupted:  # the signal stopped Newton: not a failed step
                return _Stop(signal=result.interrupted)
            self.tally.failed(result.iterations)
            step_log.info(
                "step %d strain %.6f: diverged (reason %d) after %d iterations; cutback %d",
                k,
                self.strain(self.t + h),
                result.reason,
                result.iterations,
                self.tally.cutbacks,
            )
            # the floor is tried before the interval gives up (a quarter can step past it)
            h_next = policies.cut_back.after_failure(h, nominal, planned=self.dt)
            if h_next is not None:
                self.dt = h_next
                continue
            again = retry.after_floor(nominal)
            if again is None:
                self.dt = h  # a resume tries this sub-step again (with other options, say)
                return _Stop(self.stop_message(h, result.reason, strain))
            nominal = again
            self.go_back(start)
            self.dt = nominal
            step_log.info(
                "step %d: the floor was reached; the interval again from strain %.6f with "
                "a nominal sub-step of %.3g strain (retry %d of %d)",
                k,
                self.strain(self.t),
                nominal / self.scene.time_scale(),
                retry.used,
                retry.retries,
            )
        return None

    def sub_step(self, k: int, h: float, nominal: float, retry: int):
        """Newton from the converged state over ``h``; on success the run advances and the
        next sub-step is chosen, on failure the state is restored."""
        problem, policies = self.problem, self.policies
        state = problem.checkpoint()
        problem.predict(state, self.previous, self.t + h)
        problem.set_time(self.t + h)
        strain_to = self.strain(self.t + h)
        result = self.solve(problem, Attempt(k, self.strain(self.t), strain_to, retry))
        if not result.converged:
            problem.restore(state)
            return result
        problem.commit()
        self.previous = state
        self.t += h
        self.tally.converged(result.iterations)
        step_log.info(
            "step %d strain %.6f: converged (reason %d) in %d Newton iterations",
            k,
            strain_to,
            result.reason,
            result.iterations,
        )
        if self.on_substep is not None:
            self.on_substep(k, self.t, strain_to, result.iterations)
        self.dt = policies.cut_back.after_success(h, nominal, result.iterations)
        if policies.stiffening.on:
            force = problem.measurements.wall_forces()
            rate = float(np.linalg.norm(force - self.force)) / h
            cap = policies.stiffening.observe(rate, self.t - 0.5 * h)
            self.force = force
            if cap is not None:
                cap = max(policies.cut_back.floor(nominal), cap)
                if cap < self.dt:
                    self.dt = cap
                    step_log.info(
                        "step %d strain %.6f: the wall-force rate grew by %.3g beyond "
                        "F ~ strain^2 (two sub-steps running); next sub-step at most "
                        "%.3g strain (stiffening_limit)",
                        k,
                        strain_to,
                        math.exp(policies.stiffening.last[2]),
                        self.dt / self.scene.time_scale(),
                    )
        return result

    def go_back(self, start: _IntervalStart) -> None:
        """The problem and the stepping as they were at the interval's start (the counters
        aside: Tally.redo_since)."""
        self.problem.restore(start.state)
        self.problem.set_time(start.time)
        self.previous, self.t = start.previous, start.time
        self.policies.stiffening.last, self.force = start.force_rate, start.force
        self.tally.redo_since(start.tally)

    def record(self, k: int, zones) -> StepRecord:
        """The record of reported step ``k``, reached; the counters start again."""
        t = self.tally
        record = measure(
            self.problem,
            zones,
            k,
            t.newton_iterations,
            t.substeps,
            t.cutbacks,
            self.t0,
            t.failed_iterations,
        )
        self.tally = step_policies.Tally()
        return record

    def interrupted(self, signum: int, outcome: RunOutcome) -> str:
        """What the run says when ``signum`` stopped it."""
        strain = self.strain(self.t)
        return (
            f"interrupted by {interrupt.name(signum)} at strain {strain:.6g}; last reported "
            f"step {outcome.records[-1].step} (resume continues from strain {strain:.6g})"
        )

    def stop_message(self, h: float, reason: int, target: float) -> str:
        """Why the run stops at the floor: ``h`` failed with PETSc ``reason`` on the way
        to the reported strain ``target``."""
        ts, policies = self.scene.time_scale(), self.policies
        retries = policies.retry.retries
        return (
            f"stopped at strain {self.strain(self.t):.6g} (target {target:.6g}): "
            f"Newton did not converge (PETSc reason {reason}) at a sub-step of "
            f"{h / ts:.3g} strain, the floor of {policies.cut_back.max_cutbacks} "
            "halvings of the nominal one"
            + (
                f" (after {retries} retries of the interval at half the nominal sub-step)"
                if retries
                else ""
            )
        )


def run_loading(
    problem: ParticleProblem,
    on_record: Callable[[StepRecord, RunOutcome, LoadingState], None] | None = None,
    refine: int = 1,
    coarsen: int = 1,
    resume: tuple[LoadingState, list[StepRecord]] | None = None,
    on_substep: Callable[[int, float, float, int], None] | None = None,
    solve: Solve | None = None,
) -> RunOutcome:
    """Drive the walls through the scene's reported strains; returns every converged record.

    Each reported interval gets ``refine * ceil(interval / (coarsen * max_strain_increment))``
    equal sub-steps, so the runs (refine, coarsen) = (2, 2) and (1, 2) are a pair whose
    first halves every sub-step of the second exactly (what Richardson extrapolation
    needs); (1, 1) is a plain run. ``on_record`` gets each record with the state the
    stepping goes on from; ``on_substep(step, time, strain, newton_iterations)`` each
    converged sub-step (progress.RunBar.substep; not collective). ``resume`` = (state,
    records so far) continues a run whose fields the problem already holds (a restored
    checkpoint) exactly where it was. ``solve`` (:data:`Solve`) does each Newton solve
    (default: the problem's). A signal (interrupt.py) stops the run at its last converged
    state, on every rank."""
    scene = problem.scene
    report = scene.report_times()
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
    policies = step_policies.from_scene(scene, refine, coarsen)
    stepper = _Stepper(problem, policies, solve or newton_solve, on_substep, loading, t0)
    end = report[-1][0]
    for k in range(loading.step, len(report) + 1):
        target, strain, segment = report[k - 1]
        interval = target - (report[k - 2][0] if k > 1 else 0.0)
        nominal = policies.splitting.nominal(interval)
        resumed = loading if k == loading.step and loading.started else None
        stepper.begin(nominal, resumed, reversal=k > 1 and segment != report[k - 2][2])
        stop = stepper.interval(k, target, strain, nominal, end)
        if stop is not None:
            outcome.state = stepper.state(k)
            outcome.interrupted = stop.signal
            outcome.message = stop.message or stepper.interrupted(stop.signal, outcome)
            return outcome
        outcome.records.append(stepper.record(k, zones))
        outcome.state = stepper.state(k + 1, started=False)
        if on_record:
            on_record(outcome.records[-1], outcome, outcome.state)
    outcome.completed = True
    outcome.message = f"completed: strain {report[-1][1]:.6g} reached"
    return outcome
