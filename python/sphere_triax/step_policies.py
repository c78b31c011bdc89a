"""The load stepping's policies, each a small object with plain numbers in and out.

- :class:`Splitting`: equal sub-steps of a reported interval, and the last one of it;
- :class:`CutBack`: the sub-step after a failed Newton solve (a fraction of it, never below
  a floor) and after a converged one (back towards the nominal);
- :class:`IntervalRetry`: an interval whose sub-step failed at the floor is done again from
  its start at half the nominal sub-step, a few times;
- :class:`StiffeningControl`: the next sub-step capped where the wall-force rate grows
  faster than F ~ strain^2 over two converged sub-steps;
- :class:`Tally`: the work counted between two records, and what a retry discards.

The sub-step sizes are times of the load path (s), like everything stepping.py hands them;
none of these needs a mesh or DOLFINx. :func:`from_scene` builds them from a scene: the one
place the stepping reads its keys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: A converged sub-step grows by this factor back towards the nominal one.
GROWTH = 2.0

#: A reported interval whose sub-step reaches the floor of max_cutbacks halvings is done
#: again from its start with half the nominal sub-step, up to this many times, before the
#: run stops. Newton can meet a state that no smaller sub-step gets past, made by the path
#: of the larger sub-steps before it (1:1:1 at 0.12 mm with the default poles and steps of
#: 0.01 stopped at strain 0.0725, at 0.05 mm at 0.081; the same meshes at 0.005 complete:
#: benchmarks/results/newton.md). A run that never reaches the floor is not affected, nor
#: one with stepping.max_cutbacks = 0 (no halving at all).
INTERVAL_RETRIES = 2


@dataclass(frozen=True)
class Splitting:
    """A reported interval in ``refine * ceil(interval / largest)`` equal sub-steps, so that
    a run at ``refine = 2`` halves every sub-step of the run at 1 exactly (what Richardson
    extrapolation needs). ``largest``: the largest sub-step (s)."""

    largest: float
    refine: int = 1

    def __post_init__(self):
        if not self.largest > 0 or self.refine < 1:
            raise ValueError(f"Splitting needs largest > 0, refine >= 1: {self}")

    def nominal(self, interval: float) -> float:
        """The interval's equal sub-step (1e-9: an interval of a whole number of largest
        sub-steps, up to rounding, is not split once more)."""
        return interval / (self.refine * max(1, math.ceil(interval / self.largest - 1e-9)))

    @staticmethod
    def clip(h: float, t: float, target: float) -> float:
        """The sub-step from time ``t`` the run tries when it asks for ``h``: at most up to
        ``target``, and all of the rest where it would leave a sliver of less than a tenth
        of the sub-step before it."""
        h = min(h, target - t)
        if target - (t + h) < 0.1 * h:
            h = target - t
        return h


@dataclass(frozen=True)
class CutBack:
    """The sub-step after a Newton solve (s).

    A failed sub-step ``h`` is tried again at ``factor * h``, never below the floor
    ``nominal / 2**max_cutbacks``; one that failed at the floor is the last try (None). A
    converged sub-step grows by ``growth`` back up to the nominal, unless Newton needed
    more than ``hard_iterations``: then the next one is as long (one hard sub-step does not
    slow the rest of the run, nor does the run step straight back into what was hard)."""

    factor: float = 0.25
    max_cutbacks: int = 8
    hard_iterations: int = 12
    growth: float = GROWTH

    def __post_init__(self):
        if not 0 < self.factor < 1 or self.max_cutbacks < 0:
            raise ValueError(f"CutBack needs 0 < factor < 1, max_cutbacks >= 0: {self}")
        if self.hard_iterations < 1 or not self.growth >= 1:
            raise ValueError(f"CutBack needs hard_iterations >= 1, growth >= 1: {self}")

    def floor(self, nominal: float) -> float:
        return nominal / 2**self.max_cutbacks

    def first(self, h: float | None, nominal: float) -> float:
        """The first sub-step of an interval after one that ended at ``h`` (None: the run's
        first): ``h`` within [floor, nominal]."""
        return nominal if h is None else min(max(h, self.floor(nominal)), nominal)

    def after_success(self, h: float, nominal: float, iterations: int) -> float:
        """The sub-step after ``h`` converged in ``iterations`` Newton iterations."""
        return h if iterations > self.hard_iterations else min(self.growth * h, nominal)

    def after_failure(self, h: float, nominal: float, planned: float | None = None) -> float | None:
        """The sub-step to try after ``h`` failed, or None where ``h`` was at the floor.
        ``planned``: the sub-step asked for when ``h`` is the clipped one (Splitting.clip);
        a sub-step at the floor stretched over a sliver before the target is at the floor
        too (the smaller of the two counts), else it would be tried again and again."""
        floor = self.floor(nominal)
        if min(h if planned is None else planned, h) <= floor * (1 + 1e-9):
            return None
        return max(self.factor * h, floor)


@dataclass
class IntervalRetry:
    """Up to ``retries`` times per interval, an interval whose sub-step failed at the
    floor is done again from its start at half the nominal sub-step; ``used``: how many
    times this interval has been (0 on its first pass)."""

    retries: int = INTERVAL_RETRIES
    used: int = 0

    def __post_init__(self):
        if self.retries < 0:
            raise ValueError(f"IntervalRetry needs retries >= 0: {self}")

    def begin(self) -> None:
        """A new interval: all retries available again."""
        self.used = 0

    def after_floor(self, nominal: float) -> float | None:
        """The nominal sub-step to do the interval again with, or None: no retry left."""
        if self.used >= self.retries:
            return None
        self.used += 1
        return 0.5 * nominal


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
class StiffeningControl:
    """Caps the next sub-step where the wall-force rate grew faster than F ~ strain^2
    (:func:`stiffening`) over each of the last two converged sub-steps: at that growth g, a
    sub-step of ln(limit) / g times the distance between the two sub-steps' middles sees
    the rate grow by ``limit``. Growth over one sub-step alone is left alone: a coarse
    contact's force rate jumps by +-50 % from one sub-step to the next, as facet quadrature
    points come into contact (hard cases 05, 06). ``limit`` 0: off.

    ``last`` = (rate, time, growth) of the last converged sub-step (N/s, s, -), what a
    checkpoint keeps (LoadingState.force_rate); None before the first and after a reversal
    of the walls."""

    limit: float = 0.0
    last: tuple[float, float, float] | None = None

    def __post_init__(self):
        if self.limit != 0 and not self.limit > 1:
            raise ValueError(f"StiffeningControl needs limit 0 (off) or > 1: {self}")

    @property
    def on(self) -> bool:
        return self.limit > 0

    def reset(self) -> None:
        """Nothing to compare the next rate with (the walls reverse)."""
        self.last = None

    def observe(self, rate: float, time: float) -> float | None:
        """Feed the force rate over the sub-step just converged (N/s) and the time of its
        middle (s); returns the cap on the next sub-step (s), or None: no cap."""
        growth = stiffening(self.last, (rate, time))
        cap = None
        if self.last is not None and self.last[2] > 0 and growth > 0:
            cap = math.log(self.limit) / growth * (time - self.last[1])
        self.last = (rate, time, growth)
        return cap


@dataclass
class Tally:
    """The work since the last record (StepRecord's counters)."""

    newton_iterations: int = 0  # of the kept sub-steps
    substeps: int = 0
    cutbacks: int = 0
    failed_iterations: int = 0  # of the failed attempts and of the redone sub-steps

    def converged(self, iterations: int) -> None:
        self.newton_iterations += iterations
        self.substeps += 1

    def failed(self, iterations: int) -> None:
        self.cutbacks += 1
        self.failed_iterations += iterations

    def redo_since(self, start: Tally) -> None:
        """The interval is done again from where the tally was ``start``: its converged
        sub-steps since are not kept, their iterations join the failed ones; cut-backs and
        failed iterations stay counted."""
        self.failed_iterations += self.newton_iterations - start.newton_iterations
        self.newton_iterations, self.substeps = start.newton_iterations, start.substeps


@dataclass
class Policies:
    """The policies of one run (IntervalRetry and StiffeningControl keep state: one each
    per run)."""

    splitting: Splitting
    cut_back: CutBack
    retry: IntervalRetry
    stiffening: StiffeningControl


def from_scene(scene, refine: int = 1, coarsen: int = 1) -> Policies:
    """The policies of a run of ``scene`` whose sub-steps are ``coarsen`` times the scene's
    largest and split ``refine`` times (stepping.run_loading): every scene key the stepping
    uses is read here."""
    stepping, newton = scene.stepping, scene.newton
    return Policies(
        splitting=Splitting(coarsen * stepping.max_strain_increment * scene.time_scale(), refine),
        cut_back=CutBack(
            factor=stepping.cutback_factor,
            max_cutbacks=stepping.max_cutbacks,
            hard_iterations=max(1, newton.max_iterations // 2),
        ),
        # max_cutbacks = 0: the scene wants no halving, nor a retry at half the sub-step
        retry=IntervalRetry(INTERVAL_RETRIES if stepping.max_cutbacks > 0 else 0),
        stiffening=StiffeningControl(stepping.stiffening_limit),
    )
