"""The step control of stepping.run_loading on a stand-in problem (no finite elements):
Newton 'converges' exactly when a rule of the test says so, so the sub-steps the control
tries can be derived by hand and every path checked to end.

The stand-in holds only a time; run_loading needs nothing else from it for the control
(the state it records is the stand-in's constant read-outs)."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from mpi4py import MPI

from sphere_triax.newton import StepResult
from sphere_triax.progress import STEP_LOGGER
from sphere_triax.scene import scene_from_dict
from sphere_triax.step_policies import INTERVAL_RETRIES
from sphere_triax.stepping import run_loading

MAX_SOLVES = 500  # a control that loops fails the test here instead of hanging


class StandIn:
    """What run_loading calls on a ParticleProblem; ``converges(strain_from, strain_to)``
    decides each Newton solve."""

    history = None  # no plastic zones to measure

    def __init__(self, scene, converges):
        self.scene, self.comm, self.converges = scene, MPI.COMM_SELF, converges
        self.measurements = ReadOuts()
        self.time = self.committed = 0.0
        self.tried: list[tuple[float, float]] = []  # (strain from, strain to) of each solve

    def strain(self, t):
        return self.scene.loading.strain_at(t / self.scene.time_scale())

    def set_time(self, t):
        self.time = t

    def checkpoint(self):
        return self.committed

    def restore(self, state):
        self.time = self.committed = state

    def predict(self, state, previous, t):
        pass

    def solve(self):
        a, b = self.strain(self.committed), self.strain(self.time)
        self.tried.append((a, b))
        if len(self.tried) > MAX_SOLVES:
            raise RuntimeError(f"{MAX_SOLVES} Newton solves: the step control does not end")
        ok = self.converges(a, b)
        return StepResult(ok, 3 if ok else 25, 2 if ok else -5, [1.0])

    def commit(self):
        self.committed = self.time

    def wall_displacements(self, t):
        return np.zeros(3)


class ReadOuts:
    """The measurements a record reads (constants: the control does not look at them)."""

    def wall_forces(self):
        return np.zeros(3)

    def free_surface_radius(self):
        return 0.5, 0.0

    def volume_ratio(self):
        return 1.0

    def max_penetration(self):
        return 0.0

    def mean_penetration(self, force):
        return 0.0

    def free_surface_fraction(self):
        return 1.0

    def contact_areas(self):
        return np.zeros(3)


class StiffeningReadOuts(ReadOuts):
    """The wall force F_z = s exp(e / s) (e - s) + s^2 N at strain e of the stand-in's
    current state (s = ``scale``): its rate e exp(e / s) grows by e over every ``scale`` of
    strain beyond the growth of a rate ~ e (F ~ e^2), which step_policies.stiffening leaves
    alone."""

    def __init__(self, problem, scale):
        self.problem, self.scale = problem, scale

    def wall_forces(self):
        e, s = self.problem.strain(self.problem.time), self.scale
        return np.array([0.0, 0.0, s * math.exp(e / s) * (e - s) + s * s])


class PowerLawReadOuts(ReadOuts):
    """F_z = strain^n N: first contact (Hertz, n = 1.5) and beyond."""

    def __init__(self, problem, n):
        self.problem, self.n = problem, n

    def wall_forces(self):
        return np.array([0.0, 0.0, self.problem.strain(self.problem.time) ** self.n])


def scene(final=0.1, steps=1, increment=0.1, max_cutbacks=3, factor=0.25, stiffening=0.0):
    return scene_from_dict(
        {
            "material": {"yield_stress": 100.0},
            "loading": {"rates": [0, 0, 1.0], "walls": ["z"], "final_strain": final,
                        "steps": steps},
            "stepping": {"max_strain_increment": increment, "max_cutbacks": max_cutbacks,
                         "cutback_factor": factor, "stiffening_limit": stiffening},
        }
    )  # fmt: skip


@pytest.mark.parametrize("factor", [0.25, 0.35, 0.5, 0.6, 0.7, 0.9])
def test_every_factor_ends_past_a_barrier(factor):
    """Newton fails for sub-steps over 0.0125 once the strain passes 0.03 (a stiffening the
    nominal 0.1 cannot cross; the floor is 0.1 / 8 = 0.0125, so the floor itself converges).
    Whatever the factor, the run completes, no sub-step is below the floor (halved by a
    retry of the interval), and no solve is repeated from the same state with the same
    sub-step but by such a retry.
    At factors 0.35-0.9 a stepping that retries a sub-step at the floor stretched over a
    sliver before the target does so for ever (MAX_SOLVES catches that)."""
    problem = StandIn(
        scene(factor=factor), lambda a, b: b <= 0.03 + 1e-12 or b - a <= 0.0125 + 1e-12
    )
    outcome = run_loading(problem)
    assert outcome.completed, outcome.message
    assert problem.strain(problem.committed) == pytest.approx(0.1)
    tried = [(round(a, 12), round(b, 12)) for a, b in problem.tried]
    repeats = max(tried.count(x) for x in tried)
    assert repeats <= 1 + INTERVAL_RETRIES, "a sub-step tried again unchanged"
    # the floor (halved by each retry of the interval) is never undercut, except by the
    # last sub-step of an interval (its rest)
    lowest = 0.0125 / 2**INTERVAL_RETRIES
    for a, b in problem.tried:
        assert b - a >= lowest * (1 - 1e-9) or math.isclose(b, 0.1), (a, b)


@pytest.mark.parametrize("factor", [0.25, 0.7])
def test_failed_iterations_are_recorded(factor):
    """Every Newton iteration is counted once: the kept sub-steps' (3 each in the stand-in)
    in newton_iterations, the rest in failed_iterations: the failed attempts' (25 each) and,
    with 0.7, whose stretched floor fails and makes the interval start again (the barrier
    case above), the converged sub-steps that retry discarded."""
    problem = StandIn(
        scene(factor=factor), lambda a, b: b <= 0.03 + 1e-12 or b - a <= 0.0125 + 1e-12
    )
    outcome = run_loading(problem)
    assert outcome.completed
    oks = [problem.converges(a, b) for a, b in problem.tried]
    kept = sum(r.substeps for r in outcome.records)
    newton = sum(r.newton_iterations for r in outcome.records)
    failed = sum(r.failed_iterations for r in outcome.records)
    assert newton == 3 * kept
    assert newton + failed == 25 * oks.count(False) + 3 * oks.count(True)
    assert sum(r.cutbacks for r in outcome.records) == oks.count(False) > 0
    discarded = oks.count(True) - kept  # converged, then thrown away by a retry
    assert (discarded == 0) if factor == 0.25 else (discarded > 0)


def test_no_cutbacks_stops_at_the_first_failure():
    """max_cutbacks = 0: the floor is the nominal sub-step; one failure ends the run."""
    problem = StandIn(scene(max_cutbacks=0), lambda a, b: False)
    outcome = run_loading(problem)
    assert not outcome.completed and len(problem.tried) == 1


@pytest.mark.parametrize("n", [1.0, 1.5, 2.0, 3.0])
def test_stiffening_limit_leaves_power_laws_up_to_two_alone(n, caplog):
    """F = strain^n with limit 1.25 from strain 0 (first contact): for n <= 2 every
    sub-step is the nominal 0.01 (the rate grows no faster than the strain); for n = 3 the
    rate grows like strain^2, one power more than the allowance, so the rule does act.
    Over the sub-steps [0, 0.01], [0.01, 0.02] and [0.02, 0.03] the rates are
    (b^3 - a^3) / (b - a) = a^2 + ab + b^2 = 1e-4, 7e-4 and 19e-4, the middles 0.005,
    0.015 and 0.025: g = ln 7 - ln 3 > 0 after the second, then g = ln(19 / 7) - ln(5 / 3)
    after the third, the second growth in a row, so the fourth sub-step is
    ln(1.25) / g x 0.01 = 4.57e-3. (A rule that counts all growth shortens the first
    sub-steps of every run, Hertz's n = 1.5 among them: 11 more Newton iterations over strain
    0.02-0.05 on benchmarks/hard/, benchmarks/results/hard.md; with one growth enough, the
    third sub-step would be ln(1.25) / (ln 7 - ln 3) x 0.01.)"""
    problem = StandIn(
        scene(final=0.1, steps=1, increment=0.01, max_cutbacks=8, stiffening=1.25),
        lambda a, b: True,
    )
    problem.measurements = PowerLawReadOuts(problem, n)
    with caplog.at_level(logging.INFO, logger=STEP_LOGGER):
        outcome = run_loading(problem)
    assert outcome.completed, outcome.message
    steps = np.array([b - a for a, b in problem.tried])
    capped = [r.getMessage() for r in caplog.records if "(stiffening_limit)" in r.getMessage()]
    if n <= 2:
        assert np.allclose(steps, 0.01), steps
        assert not capped
        return
    # the log says where and to what the control shortened the sub-step
    assert capped[0].startswith("step 1 strain 0.030000: the wall-force rate grew by")
    assert capped[0].endswith(f"at most {steps[3]:.3g} strain (stiffening_limit)")
    g = math.log(19.0 / 7.0) - math.log(5.0 / 3.0)
    assert np.allclose(steps[:3], 0.01)
    assert steps[3] == pytest.approx(math.log(1.25) / g * 0.01, rel=1e-9)


class JumpyReadOuts(ReadOuts):
    """F_z with a slope of 1.5 and 0.5 N per unit strain by turns over each 0.01 of strain:
    a rate that jumps up and down by a factor 3 from one sub-step to the next, as the force
    of a coarse contact does while facet quadrature points come into contact one ring after
    another (hard case 05 on 0.12 mm: +-50 % per sub-step)."""

    def __init__(self, problem):
        self.problem = problem

    def wall_forces(self):
        e = self.problem.strain(self.problem.time)
        k = math.floor(e / 0.01 + 1e-9)
        slopes = [1.5 if i % 2 == 0 else 0.5 for i in range(k + 1)]
        return np.array([0.0, 0.0, 0.01 * sum(slopes[:k]) + slopes[k] * (e - 0.01 * k)])


def test_stiffening_limit_leaves_a_jumpy_rate_alone():
    """JumpyReadOuts: every other sub-step sees its rate triple (g = ln 3 - ln(t2 / t1) > 0),
    but never two in a row, so no sub-step is shortened: the rule acts on growth sustained
    over two sub-steps. (With one growth enough, hard case 05 costs 177 Newton iterations
    and 53 sub-steps against 146 and 39 without the control, benchmarks/results/hard.md,
    and this test fails.)"""
    problem = StandIn(
        scene(final=0.1, steps=1, increment=0.01, max_cutbacks=8, stiffening=1.25),
        lambda a, b: True,
    )
    problem.measurements = JumpyReadOuts(problem)
    outcome = run_loading(problem)
    assert outcome.completed, outcome.message
    steps = np.array([b - a for a, b in problem.tried])
    assert len(steps) == 10 and np.allclose(steps, 0.01), steps


@pytest.mark.parametrize("limit", [0.0, 1.5, 2.0])
def test_stiffening_limit_settles_on_the_step_of_its_growth(limit):
    """F = 0.01 exp(e / 0.01) (e - 0.01) + 1e-4 (StiffeningReadOuts): over equal sub-steps
    h the rate, divided by the strain at the sub-step's middle, grows by q = exp(h / 0.01),
    so the rule h_next = ln(limit) / ln(q) x h has the fixed point h* = 0.01 ln(limit)
    (4.05e-3 strain at 1.5, 6.93e-3 at 2). One reported interval of 0.1 (nominal
    sub-step 0.01): after the first sub-steps find it, the sub-steps must sit on h* (1 %),
    except the last (the rest up to 0.1); none below the floor (0.01 / 2^8); the run ends
    on its final strain. Off (0), every sub-step is the nominal. Newton always converges
    here (the rule acts on converged sub-steps)."""
    problem = StandIn(
        scene(final=0.1, steps=1, increment=0.01, max_cutbacks=8, stiffening=limit),
        lambda a, b: True,
    )
    problem.measurements = StiffeningReadOuts(problem, 0.01)
    outcome = run_loading(problem)
    assert outcome.completed, outcome.message
    assert problem.strain(problem.committed) == pytest.approx(0.1)
    steps = np.array([b - a for a, b in problem.tried])
    assert steps.min() >= 0.01 / 2**8 * (1 - 1e-9)
    if limit == 0:
        assert np.allclose(steps, 0.01)
        return
    settled = steps[6:-1]
    assert len(settled) > 5 and np.allclose(settled, 0.01 * math.log(limit), rtol=0.01), steps


def test_stiffening_limit_stops_at_the_floor():
    """A force rate that grows e times per 0.001 of strain asks for sub-steps of 0.001
    ln(1.5) = 4.1e-4, below the floor of 0.01 / 2^2 = 0.0025 (max_cutbacks = 2): after the
    first three nominal sub-steps (0.01; the second measures the growth, the third measures
    it again) every sub-step is the floor, the rest up to the reported strain aside."""
    problem = StandIn(
        scene(final=0.1, steps=1, increment=0.01, max_cutbacks=2, stiffening=1.5),
        lambda a, b: True,
    )
    problem.measurements = StiffeningReadOuts(problem, 0.001)
    outcome = run_loading(problem)
    assert outcome.completed, outcome.message
    steps = np.array([b - a for a, b in problem.tried])
    assert np.allclose(steps[:3], 0.01)
    assert len(steps) > 20 and np.allclose(steps[3:-1], 0.0025, rtol=1e-9), steps


def _counters(outcome):
    return [
        (r.step, r.time, r.newton_iterations, r.substeps, r.cutbacks, r.failed_iterations)
        for r in outcome.records
    ]


@pytest.mark.parametrize("case", ["stiffening", "cutbacks"])
def test_a_run_stopped_between_sub_steps_resumes_on_the_same_sub_steps(case, signal_after):
    """The LoadingState a signal leaves (outcome.state: the next sub-step, the counters, the
    stiffening control's force rate; what a checkpoint stores) carries the stepping on
    exactly: a stand-in run stopped at any of its signal checks and resumed from that state
    on a fresh stand-in tries the uninterrupted run's sub-steps, bit for bit, and records
    the same counters. 'stiffening': the control caps most sub-steps (StiffeningReadOuts,
    limit 1.5); 'cutbacks': the barrier of test_every_factor_ends_past_a_barrier at a
    quarter (cut-backs, no interval retry, whose halved nominal a resume does not keep)."""

    def stand_in():
        if case == "stiffening":
            s = scene(final=0.1, steps=4, increment=0.01, max_cutbacks=8, stiffening=1.5)
            problem = StandIn(s, lambda a, b: True)
            problem.measurements = StiffeningReadOuts(problem, 0.01)
            return problem
        return StandIn(
            scene(final=0.1, steps=4), lambda a, b: b <= 0.03 + 1e-12 or b - a <= 0.0125 + 1e-12
        )

    whole = stand_in()
    reference = run_loading(whole)
    assert reference.completed, reference.message
    if case == "stiffening":
        assert len(whole.tried) > 10  # capped: 10 sub-steps at the nominal 0.01
    else:
        assert sum(r.cutbacks for r in reference.records) > 0
    checks = signal_after.calls
    for stop in range(1, checks):
        signal_after.calls, signal_after.stop = 0, stop
        first = stand_in()
        stopped = run_loading(first)
        assert stopped.interrupted, stop
        signal_after.stop = None
        second = stand_in()
        second.time = second.committed = stopped.state.time
        resumed = run_loading(second, resume=(stopped.state, stopped.records))
        assert resumed.completed, resumed.message
        assert first.tried + second.tried == whole.tried, stop
        assert _counters(resumed) == _counters(reference), stop
