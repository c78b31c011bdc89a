"""Load-step accuracy on a coarse mesh: the observed order of the plain run, of the
sub-incremented and the midpoint return and of Richardson extrapolation, and the step
control's recovery.

The reference numbers are the runs themselves at other step sizes (an observed order needs
nothing else); the claims tested are the orders and ratios the methods promise."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mpi4py import MPI

from conftest import FaultPlan, coarse_uniaxial, numerics
from sphere_triax.scene import load_scene, scene_from_dict
from sphere_triax.simulation import simulate
from sphere_triax.step_policies import INTERVAL_RETRIES

STRAIN = 0.06  # uniaxial, one wall, well into the plastic stage (yield ~0.001)


def uniaxial(steps: int, **keys):
    """The uniaxial scene at ``steps`` sub-steps, with the conftest.numerics ``keys``."""
    return scene_from_dict(
        {
            "material": {"yield_stress": 100.0, "poisson": 0.3},
            "loading": {"rates": [0, 0, 1.0], "walls": ["z"], "final_strain": STRAIN,
                        "steps": 3},
            "mesh": {"size": 0.15, "pole_size": 0.05},
            **numerics(max_strain_increment=STRAIN / steps, **keys),
            "output": {"field_interval": 0},
        }
    )  # fmt: skip


def force(scene, estimate=False):
    outcome, _ = simulate(scene)
    assert outcome.completed
    r = outcome.records[-1]
    return (r.force_estimate if estimate else r.force)[2], outcome


@pytest.fixture(scope="module")
def plain():
    return {n: force(uniaxial(n))[0] for n in (3, 6, 12, 24)}


def test_plain_load_step_error_converges_at_first_order_at_best(plain):
    """Forces rise as the step halves (larger steps give lower forces) and the observed
    order p = log2(d_k / d_k+1) of successive differences is positive and at most 1.5 for
    each pair: the step error converges, and backward-Euler return maps are first order
    at best (perfect plasticity's sharp yield and contact onset can lower it)."""
    d = np.diff([plain[n] for n in (3, 6, 12, 24)])
    assert np.all(d > 0)
    orders = np.log2(d[:-1] / d[1:])
    assert np.all(orders > 0) and np.all(orders <= 1.5)


def test_richardson_pair_and_columns(plain):
    """richardson = true at 6 steps runs 3 then 6 steps: the raw force is the plain 6-step
    force, the estimate is 2 F6 - F3 and the error column is estimate - raw. Against the
    extrapolation of the finest pair (12, 24) the estimate is at least 3 times closer than
    the raw force (a first-order error removed)."""
    est, outcome = force(uniaxial(6, richardson=True), estimate=True)
    r = outcome.records[-1]
    # equal to Newton's tolerance (1e-6 N residual): serial, or the fine half of 2 ranks
    assert r.force[2] == pytest.approx(plain[6], rel=1e-7)
    assert est == pytest.approx(2 * plain[6] - plain[3], rel=1e-7)
    assert r.force_error[2] == pytest.approx(est - r.force[2], rel=1e-12)
    reference = 2 * plain[24] - plain[12]
    assert abs(est - reference) < abs(r.force[2] - reference) / 3


def coarse_half_fails():
    """Newton 'fails' every sub-step of more than 0.015 strain: the coarse run of
    ``uniaxial(3, richardson=True)`` (sub-steps of 0.02) fails its first one, the fine run
    (0.01) is the real run, at the default cap of 25 Newton iterations. (A real Newton at a
    cap of 12 would make the coarse run fail on DOLFINx 0.11 only: on 0.9 the fine run's
    first sub-step takes 13 iterations and the coarse run's 14; 0.11: 8 and 24.)"""
    return FaultPlan(lambda a, b, retried: b - a > 0.015)


def test_richardson_run_says_where_its_estimates_end(shared_tmp):
    """A coarse run that stops (its first sub-step fails, and the scene allows no
    cut-back) leaves the fine run complete with NaN estimates past the coarse run's last
    strain, and the fine run's message and run.json say so instead of a bare
    "completed"."""
    rule = coarse_half_fails()
    scene = uniaxial(3, richardson=True, max_cutbacks=0)
    outcome, _ = simulate(scene, shared_tmp / "run", solve=rule)
    assert MPI.COMM_WORLD.allreduce(rule.failures, op=MPI.MAX) == 1  # the coarse run's
    assert outcome.completed and not outcome.companion.completed
    assert np.all(np.isnan(outcome.records[-1].force_estimate))
    assert np.isfinite(outcome.records[-1].force).all()
    summary = json.loads((shared_tmp / "run" / "run.json").read_text())
    assert summary["status"] == "completed"
    assert "Richardson estimates only to strain 0:" in summary["message"]
    assert "twice the sub-step stopped at strain 0 " in summary["message"]


def test_a_stopped_companion_s_failed_work_is_counted():
    """The sweep's cost of that pair (sweep.run_cost) counts the coarse run's failed attempt
    (one cut-back, newton.max_iterations, after its last record at strain 0), and its time:
    the front would show the pair cheaper than it was."""
    from sphere_triax.sweep import run_cost  # noqa: PLC0415

    scene = uniaxial(3, richardson=True, max_cutbacks=0)
    outcome, problem = simulate(scene, solve=coarse_half_fails())
    coarse, n = outcome.companion, scene.newton.max_iterations
    assert len(coarse.records) == 1 and coarse.state.failed_iterations == n
    cost = run_cost(scene, outcome, problem, 1e3, MPI.COMM_WORLD)
    fine_failed = sum(r.failed_iterations for r in outcome.records)
    assert cost["failed_newton_iterations"] == fine_failed + n
    assert cost["cutbacks"] == sum(r.cutbacks for r in outcome.records) + 1
    assert cost["stepping_s"] >= outcome.records[-1].wall_time + coarse.state.wall_time


def test_midpoint_return_is_of_higher_order(plain):
    """constitutive.return_map = "midpoint" at 6, 12 and 24 steps: the forces rise as the step
    halves, the observed order of successive differences is at least 1.5 (radial return's
    is at most 1.5, first test; measured 3.0 here), and at 12 steps the force is at least 3
    times nearer the radial runs' own extrapolated force than radial return at 24 steps
    (measured 0.08 % against 0.88 %): the reference is made by the other method. Not 3
    steps: there one sub-step takes 24 of the 25 Newton iterations allowed, and at 2 ranks
    round-off once tipped it into a cut-back (another sub-step sequence)."""
    mid = {n: force(uniaxial(n, return_map="midpoint"))[0] for n in (6, 12, 24)}
    d = np.diff([mid[n] for n in (6, 12, 24)])
    assert np.all(d > 0)
    assert np.log2(d[0] / d[1]) >= 1.5
    reference = 2 * plain[24] - plain[12]
    assert abs(mid[12] - reference) < abs(plain[24] - reference) / 3


def test_elastic_scene_has_no_load_step_error(shared_tmp):
    """Hyperelasticity is path-independent: Richardson's error column vanishes (up to the
    Newton tolerance), whatever the sub-step; curves.csv carries the estimate columns."""
    scene = scene_from_dict(
        {
            "loading": {"rates": [0, 0, 1.0], "walls": ["z"], "final_strain": 0.004,
                        "steps": 2},
            "mesh": {"size": 0.15, "pole_size": 0.05},
            # tight Newton tolerances: the claim is about the load path, not Newton
            "stepping": {"max_strain_increment": 0.002, "richardson": True},
            "newton": {"rtol": 1e-12, "atol": 1e-11, "force_rtol": 0.0},
            "output": {"field_interval": 0},
        }
    )  # fmt: skip
    outcome, _ = simulate(scene, shared_tmp / "out")
    r = outcome.records[-1]
    # the folder records the scene as given (not its fine run at 2h refined twice)
    assert load_scene(shared_tmp / "out" / "scene.toml") == scene
    assert r.force[2] > 1.0
    assert np.all(np.abs(r.force_error) <= 1e-8 * r.force[2] + 1e-12)
    csv = np.genfromtxt(shared_tmp / "out" / "curves.csv", delimiter=",", names=True)
    assert np.array_equal(csv["F_z_err"], csv["F_z_est"] - csv["F_z"])
    assert csv["F_z_est"][-1] == pytest.approx(r.force_estimate[2], rel=1e-15)


def test_step_floor_stops_a_crawl():
    """With Newton unable to converge (one iteration), the step is halved max_cutbacks times
    and the run stops at the floor with its reason, instead of crawling on."""
    scene = coarse_uniaxial(0.02, 2, max_iterations=1, max_cutbacks=3)
    outcome, problem = simulate(scene)
    assert not outcome.completed
    assert "floor of 3 halvings" in outcome.message
    assert len(outcome.records) == 1  # only the undeformed state
    assert problem.newton.snes.getConvergedReason() < 0


@pytest.mark.parametrize("factor", [0.25, 0.5, 0.7])
def test_cutback_tries_the_factor_then_the_floor(caplog, factor):
    """A failed sub-step is tried again at cutback_factor of itself, clamped to the floor
    nominal / 2**max_cutbacks, and the floor itself is tried before the interval is done
    again at half the nominal sub-step. Newton given one iteration fails every attempt, so
    the attempted strains follow from the rule alone (derived here by hand, one reported
    step of 0.04, no sub-step converging: at a sub-step of 0.000625 the first one converges
    in the predictor, so every attempt stays above it)."""
    import logging
    import re

    scene = scene_from_dict(
        {
            "material": {"yield_stress": 100.0},
            "loading": {"rates": [0, 0, 1.0], "walls": ["z"], "final_strain": 0.04,
                        "steps": 1},
            "mesh": {"size": 0.15, "pole_size": 0.15},
            "newton": {"max_iterations": 1},
            "stepping": {"max_cutbacks": 3, "cutback_factor": factor,
                         "max_strain_increment": 0.04},
            "output": {"field_interval": 0},
        }
    )  # fmt: skip
    with caplog.at_level(logging.INFO):
        outcome, _ = simulate(scene)
    assert not outcome.completed
    tried = [float(s) for s in re.findall(r"strain ([0-9.]+): diverged", caplog.text)]
    assert "floor of 3 halvings" in outcome.message
    expected = []
    for retry in range(INTERVAL_RETRIES + 1):  # the interval, then its retries at half
        nominal = 0.04 / 2**retry
        dt, floor = nominal, nominal / 8
        while True:
            expected.append(dt)
            if dt <= floor * (1 + 1e-9):
                break
            dt = max(factor * dt, floor)
    # per nominal n: 0.25: n, n/4, n/8 (clamped); 0.5: n, n/2, n/4, n/8; 0.7: n, 0.7 n, ...,
    # 0.168 n, then n/8 (0.1176 n clamped)
    assert len(expected) == {0.25: 9, 0.5: 12, 0.7: 21}[factor]
    assert tried == pytest.approx(expected, rel=1e-5, abs=1e-6)  # the log prints 6 decimals
