"""The load stepping's policies (step_policies.py) with plain numbers: no mesh, no DOLFINx.

Sub-step sizes are chosen as binary fractions where the policy only scales, clips or
compares them, so the expected values are exact and asserted with ``==``; where a log
enters, to a few ulps (``rel=1e-12``)."""

from __future__ import annotations

import math

import pytest

from sphere_triax.scene import scene_from_dict
from sphere_triax.step_policies import (
    GROWTH,
    INTERVAL_RETRIES,
    CutBack,
    IntervalRetry,
    Splitting,
    StiffeningControl,
    Tally,
    from_scene,
    stiffening,
)

# ------------------------------------------------------------------------------ Splitting


def test_splitting_gives_equal_sub_steps_no_larger_than_the_largest():
    split = Splitting(largest=0.25)
    assert split.nominal(1.0) == 0.25  # ceil(1 / 0.25) = 4 sub-steps of 0.25
    assert split.nominal(0.875) == 0.875 / 4  # ceil(3.5) = 4: 0.21875, not 0.25 and a rest
    assert split.nominal(0.125) == 0.125  # ceil(0.5) = 1: a short interval in one sub-step
    # refine = 2 halves each of those sub-steps exactly (Richardson's pair nests)
    assert Splitting(largest=0.25, refine=2).nominal(0.875) == 0.875 / 8


def test_splitting_does_not_split_a_whole_number_of_sub_steps_again():
    """0.1 + 0.2 = 0.30000000000000004, and that / 0.1 = 3.0000000000000004, whose ceil is 4;
    the 1e-9 allowance makes it the 3 sub-steps it is meant to be."""
    interval = 0.1 + 0.2
    assert Splitting(largest=0.1).nominal(interval) == interval / 3


@pytest.mark.parametrize(
    ("h", "expected"),
    [
        (0.25, 0.25),  # rest 0.75: far from the target
        (0.875, 0.875),  # rest 0.125 >= 0.0875, a tenth of the sub-step: kept
        (0.9375, 1.0),  # rest 0.0625 < 0.09375: stretched over the sliver to the target
        (2.0, 1.0),  # clipped at the target
    ],
)
def test_splitting_clips_at_the_target_and_leaves_no_sliver(h, expected):
    assert Splitting.clip(h, t=0.0, target=1.0) == expected


def test_splitting_validates():
    with pytest.raises(ValueError):
        Splitting(largest=0.0)
    with pytest.raises(ValueError):
        Splitting(largest=0.1, refine=0)


# ------------------------------------------------------------------------------ CutBack


def test_cut_back_by_the_factor_down_to_the_floor_then_gives_up():
    """factor 0.25, 3 halvings: floor = 1 / 2^3 = 0.125. From the nominal 1: 0.25, then
    max(0.0625, 0.125) = 0.125 (the floor is tried), then None (it failed at the floor)."""
    cut = CutBack(factor=0.25, max_cutbacks=3)
    assert cut.floor(1.0) == 0.125
    assert cut.after_failure(1.0, nominal=1.0) == 0.25
    assert cut.after_failure(0.25, nominal=1.0) == 0.125
    assert cut.after_failure(0.125, nominal=1.0) is None


@pytest.mark.parametrize(("factor", "count"), [(0.25, 3), (0.5, 4), (0.7, 7)])
def test_cut_back_tries_per_nominal(factor, count):
    """The attempts from the nominal 1 down to and including the floor 0.125 (3 halvings):
    0.25: 1, 0.25, 0.125 (0.0625 clamped up); 0.5: 1, 0.5, 0.25, 0.125; 0.7: 1, 0.7, 0.49,
    0.343, 0.2401, 0.16807, then 0.125 (0.117649 clamped up): what test_step_accuracy's
    test_cutback_tries_the_factor_then_the_floor sees in the log of a real run."""
    cut = CutBack(factor=factor, max_cutbacks=3)
    tried, h = [], 1.0
    while h is not None:
        tried.append(h)
        h = cut.after_failure(h, nominal=1.0)
    assert len(tried) == count and tried[-1] == 0.125
    assert tried == pytest.approx([max(factor**i, 0.125) for i in range(count)], rel=1e-12)


def test_cut_back_counts_a_clipped_or_stretched_sub_step_at_the_floor():
    """The smaller of the sub-step asked for and the one tried decides 'at the floor'
    (0.125 here): one at the floor stretched over a sliver before the target (tried 0.1875
    > planned 0.125) is at the floor, else the same attempt would come back again and
    again; one clipped at the target below the floor (0.0625) is too."""
    cut = CutBack(factor=0.25, max_cutbacks=3)
    assert cut.after_failure(0.1875, nominal=1.0, planned=0.125) is None
    assert cut.after_failure(0.0625, nominal=1.0, planned=0.5) is None
    # stretched from 0.5 to 0.75: not at the floor; the next try is 0.25 x the tried 0.75
    assert cut.after_failure(0.75, nominal=1.0, planned=0.5) == 0.1875


def test_cut_back_grows_back_to_the_nominal_unless_newton_was_hard():
    """growth 2, hard_iterations 12: 0.25 -> 0.5; 0.75 -> min(1.5, 1) = 1; 13 iterations (>
    12) keep the sub-step; 12 do not."""
    cut = CutBack(factor=0.25, max_cutbacks=3, hard_iterations=12)
    assert GROWTH == 2.0
    assert cut.after_success(0.25, nominal=1.0, iterations=3) == 0.5
    assert cut.after_success(0.75, nominal=1.0, iterations=3) == 1.0
    assert cut.after_success(0.25, nominal=1.0, iterations=13) == 0.25
    assert cut.after_success(0.25, nominal=1.0, iterations=12) == 0.5


def test_cut_back_first_sub_step_of_an_interval_is_within_floor_and_nominal():
    """The sub-step the last interval ended on, within [0.125, 1]; the run's first: 1."""
    cut = CutBack(factor=0.25, max_cutbacks=3)
    assert cut.first(None, nominal=1.0) == 1.0
    assert cut.first(0.5, nominal=1.0) == 0.5
    assert cut.first(0.01, nominal=1.0) == 0.125
    assert cut.first(2.0, nominal=1.0) == 1.0


def test_no_cutbacks_means_the_nominal_is_the_floor():
    """max_cutbacks = 0: floor = nominal / 2^0 = nominal; the first failure gives up."""
    cut = CutBack(factor=0.25, max_cutbacks=0)
    assert cut.floor(0.5) == 0.5
    assert cut.after_failure(0.5, nominal=0.5) is None


def test_cut_back_validates():
    for bad in (dict(factor=1.0), dict(factor=0.0), dict(max_cutbacks=-1),
                dict(hard_iterations=0), dict(growth=0.5)):  # fmt: skip
        with pytest.raises(ValueError):
            CutBack(**bad)


# ------------------------------------------------------------------------------ IntervalRetry


def test_interval_retry_halves_the_nominal_up_to_its_count_per_interval():
    """Two retries: nominal 1 -> 0.5 -> 0.25, then None (stop); a new interval has both
    again. The floor of the halved nominal is the halved floor, bit for bit (scalings by
    powers of two): 0.5 / 2^3 = 0.0625 = 0.125 / 2."""
    assert INTERVAL_RETRIES == 2
    retry = IntervalRetry(INTERVAL_RETRIES)
    retry.begin()
    assert (retry.after_floor(1.0), retry.used) == (0.5, 1)
    assert (retry.after_floor(0.5), retry.used) == (0.25, 2)
    assert retry.after_floor(0.25) is None and retry.used == 2
    retry.begin()
    assert (retry.used, retry.after_floor(1.0)) == (0, 0.5)
    cut = CutBack(factor=0.25, max_cutbacks=3)
    assert cut.floor(0.5) == 0.5 * cut.floor(1.0) == 0.0625


def test_no_interval_retry():
    retry = IntervalRetry(0)
    retry.begin()
    assert retry.after_floor(1.0) is None
    with pytest.raises(ValueError):
        IntervalRetry(-1)


# ------------------------------------------------------------------------------ stiffening


def test_stiffening_is_the_growth_beyond_a_rate_proportional_to_the_time():
    """g = ln(r2 / r1) - ln(t2 / t1). F ~ strain^2 has a rate ~ strain: rates 1 and 3 at
    times 0.5 and 1.5 give ln 3 - ln 3 = 0 (3 / 1 and 1.5 / 0.5 are both 3.0 exactly); a
    rate four times larger at twice the time gives ln 4 - ln 2 = ln 2; nothing to compare
    (no rate before, or a rate or time of zero) gives 0."""
    assert stiffening((1.0, 0.5, 0.0), (3.0, 1.5)) == 0.0
    assert stiffening((1.0, 1.0, 0.0), (4.0, 2.0)) == pytest.approx(math.log(2.0), rel=1e-12)
    assert stiffening(None, (4.0, 2.0)) == 0.0
    assert stiffening((0.0, 1.0, 0.0), (4.0, 2.0)) == 0.0
    assert stiffening((1.0, 0.0, 0.0), (4.0, 2.0)) == 0.0
    assert stiffening((1.0, 1.0, 0.0), (0.0, 2.0)) == 0.0


def test_stiffening_control_caps_after_growth_over_two_sub_steps():
    """F = strain^3 over sub-steps [0, 1], [1, 2], [2, 3]: rates (b^3 - a^3) / (b - a) =
    a^2 + ab + b^2 = 1, 7, 19 at the middles 0.5, 1.5, 2.5. The first has nothing to compare
    with; the second grows by g1 = ln 7 - ln 3 > 0, once only: no cap; the third by
    g2 = ln(19 / 7) - ln(2.5 / 1.5) = 0.4877 > 0, the second growth running: the next
    sub-step at most ln(1.25) / g2 x (2.5 - 1.5) = 0.22314 / 0.4877 = 0.4576 (the same
    numbers, in units of 0.01 strain, as test_step_control's n = 3 run)."""
    control = StiffeningControl(limit=1.25)
    assert control.on
    assert control.observe(1.0, 0.5) is None
    assert control.last == (1.0, 0.5, 0.0)
    assert control.observe(7.0, 1.5) is None
    g1 = math.log(7.0) - math.log(3.0)
    assert control.last == pytest.approx((7.0, 1.5, g1), rel=1e-12)
    g2 = math.log(19.0 / 7.0) - math.log(2.5 / 1.5)
    cap = control.observe(19.0, 2.5)
    assert cap == pytest.approx(math.log(1.25) / g2 * 1.0, rel=1e-12)
    assert cap == pytest.approx(0.4576, abs=1e-4)
    assert control.last == pytest.approx((19.0, 2.5, g2), rel=1e-12)


def test_stiffening_control_leaves_a_jumpy_rate_alone():
    """Rates 1.5, 0.5, 1.5, 0.5 at 0.5, 1.5, 2.5, 3.5 (a coarse contact's +-50 %): the
    growths are ln(1/3) - ln 3 < 0, ln 3 - ln(5/3) > 0, ln(1/3) - ln(7/5) < 0: never two
    in a row, so never a cap."""
    control = StiffeningControl(limit=1.25)
    caps = [control.observe(r, t) for r, t in ((1.5, 0.5), (0.5, 1.5), (1.5, 2.5), (0.5, 3.5))]
    assert caps == [None] * 4
    assert control.last[2] < 0


def test_stiffening_control_starts_again_after_a_reset():
    """A reset (the walls reverse) forgets the rate: the next sub-step has nothing to compare
    with and the one after grows once only, so no cap before a third."""
    control = StiffeningControl(limit=1.25)
    for r, t in ((1.0, 0.5), (7.0, 1.5)):
        control.observe(r, t)
    control.reset()
    assert control.last is None
    assert control.observe(19.0, 2.5) is None and control.last == (19.0, 2.5, 0.0)


def test_stiffening_control_resumes_from_its_last_rate():
    """Built with the saved ``last`` (a checkpoint's force_rate), the third sub-step of the
    F = strain^3 sequence gets the same cap as in the uninterrupted sequence."""
    g1 = math.log(7.0) - math.log(3.0)
    control = StiffeningControl(limit=1.25, last=(7.0, 1.5, g1))
    g2 = math.log(19.0 / 7.0) - math.log(2.5 / 1.5)
    assert control.observe(19.0, 2.5) == pytest.approx(math.log(1.25) / g2, rel=1e-12)


def test_stiffening_control_validates():
    assert not StiffeningControl(limit=0.0).on
    for bad in (1.0, 0.5, -2.0):
        with pytest.raises(ValueError):
            StiffeningControl(limit=bad)


# ------------------------------------------------------------------------------ Tally


def test_tally_counts_kept_and_failed_work_and_what_a_retry_discards():
    """An interval: a sub-step converges in 3 iterations (the retry's start is taken here:
    3 iterations, 1 sub-step), another in 4, one fails at the cap of 25. Then the interval
    is done again from that start: the 4 iterations of the sub-step it discards join the
    failed ones (25 + 4 = 29), the kept ones go back to (3, 1), the cut-back stays counted.
    Every iteration is counted once: 3 + 29 = 3 + 4 + 25."""
    tally = Tally()
    tally.converged(3)
    start = Tally(**vars(tally))
    tally.converged(4)
    tally.failed(25)
    assert tally == Tally(newton_iterations=7, substeps=2, cutbacks=1, failed_iterations=25)
    tally.redo_since(start)
    assert tally == Tally(newton_iterations=3, substeps=1, cutbacks=1, failed_iterations=29)


# ------------------------------------------------------------------------------ from_scene


def test_from_scene_reads_the_scene_once():
    """Largest sub-step = coarsen x max_strain_increment x time_scale; hard_iterations =
    newton.max_iterations // 2 = 20 // 2 = 10; max_cutbacks = 0 turns the retry off too."""
    scene = scene_from_dict(
        {"newton": {"max_iterations": 20},
         "stepping": {"max_strain_increment": 0.02, "max_cutbacks": 0, "cutback_factor": 0.5,
                      "stiffening_limit": 1.5}}
    )  # fmt: skip
    policies = from_scene(scene, refine=2, coarsen=2)
    assert policies.splitting == Splitting(2 * 0.02 * scene.time_scale(), refine=2)
    assert policies.cut_back == CutBack(factor=0.5, max_cutbacks=0, hard_iterations=10)
    assert policies.retry.retries == 0
    assert policies.stiffening.limit == 1.5 and policies.stiffening.last is None
    assert from_scene(scene_from_dict({})).retry.retries == INTERVAL_RETRIES
