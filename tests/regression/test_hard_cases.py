"""Hard cases stay numerically stable: the solver is driven where finite-strain plasticity
with penalty contact breaks (distorted corners, bulk stiffness far above the hardness,
contact sets changing every iteration), and each case asserts what 'stable' means for it.

Run alone: ``pytest -m hard_cases``. Meshes are coarse (0.12-0.15 mm) to fit CI; the
same scenes at finer meshes are what benchmarks/ runs.
"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from dolfinx import fem
from mpi4py import MPI

from conftest import VENV_BIN, FaultPlan, mpirun, numerics, on_every_rank
from sphere_triax.mesh import build_octant
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate
from sphere_triax.solver import ParticleProblem

pytestmark = pytest.mark.hard_cases

SY, NU = 100.0, 0.3


#: The numerics the budgets were measured with, where a case does not name its own: the
#: patch zone on, sub-steps of 0.01 with the step control by stiffening at 1.25, Newton on
#: the exact tangent to atol alone.
HARD_NUMERICS = {
    "mesh": {"patch_refinement": True},
    "stepping": {"max_strain_increment": 0.01, "stiffening_limit": 1.25},
    "newton": {"force_rtol": 0.0, "tangent": "exact"},
}


def measured_scene(data: dict):
    """``data`` over :data:`HARD_NUMERICS` (the keys it names win)."""
    merged = {k: dict(v) for k, v in HARD_NUMERICS.items()}
    for section, table in data.items():
        merged[section] = {**merged.get(section, {}), **table}
    return scene_from_dict(merged)


def scene(material=None, mesh=None, numeric=None, **loading):
    """The hard cases' scene; ``numeric``: keys of conftest.numerics by name."""
    return measured_scene(
        {
            "material": {"yield_stress": SY, "poisson": NU, **(material or {})},
            "loading": loading,
            "mesh": {"size": 0.12, "pole_size": 0.12, **(mesh or {})},
            **numerics(**(numeric or {})),
        }
    )


def arrays(outcome):
    rec = outcome.records
    return (
        np.array([max(r.displacement) for r in rec]) / 0.5,
        np.array([r.force for r in rec]),
        rec,
    )


#: Newton iterations (of the converged sub-steps), load sub-steps and Newton iterations of
#: the failed attempts each case takes with the cut-back of a quarter (DOLFINx 0.11, these
#: tests, totals over the run; with halving, case01 fails 52 iterations' worth); a case may
#: cost 25 % more, so that a Newton or step-control change costing a quarter more turns it
#: red. case07: penalty x0.01 / x100.
#: Where a case has failed attempts, they may also exceed that by one attempt (the
#: scene's newton.max_iterations): failed iterations come in attempts of up to that many,
#: and a sub-step at the edge of converging within the cap converges on one platform and
#: fails on another (DOLFINx 0.9 in the container, benchmarks/results/container.md: case01
#: 50 failed iterations, two attempts, against 25; case04 12, two attempts of 6, against 6;
#: their converged iterations and sub-steps within 12 % of the budgets). A case without
#: failed attempts fails none on either platform, and must not start to.
BUDGETS = {
    "case01": (206, 30, 25),
    "case02": (20, 3, 0),
    "case03": (167, 26, 0),
    "case04": (81, 18, 6),
    "case05": (146, 39, 0),
    "case06": (125, 20, 0),
    "case07_x0.01": (29, 6, 0),
    "case07_x100": (102, 9, 31),
    "case10": (113, 20, 0),
    "case12": (136, 15, 166),  # the interval retry: failed tries + the converged ones it redid
    "case13": (225, 40, 0),  # stiffening_limit = 1.25, growth over two sub-steps (default)
}


def assert_within_budget(case, outcome, problem):
    """Cost at most BUDGETS[case] + 25 % (converged iterations, sub-steps, failed
    iterations; the last also + one failed attempt where there are any, see BUDGETS), and
    a finite final displacement on every rank (the state the run ended on, not only the
    recorded ones)."""
    its = sum(r.newton_iterations for r in outcome.records)
    substeps = sum(r.substeps for r in outcome.records)
    failed = sum(r.failed_iterations for r in outcome.records)
    limits = [int(np.ceil(1.25 * n)) for n in BUDGETS[case]]
    if BUDGETS[case][2] > 0:
        limits[2] += problem.scene.newton.max_iterations
    cost = (its, substeps, failed)
    assert all(c <= m for c, m in zip(cost, limits, strict=True)), (case, cost, BUDGETS[case])
    assert on_every_rank(np.all(np.isfinite(problem.u.x.array)))


DEEP_1_1_1 = dict(rates=[1.0, 1.0, 1.0], final_strain=0.26, steps=13)
PLAIN_STEPS = {"stiffening_limit": 0.0}  # the sub-steps as the budgets were measured


@pytest.fixture(scope="module")
def deep_triaxial_nu04():
    """Without the step control by stiffening (on by default), so that Newton fails at the
    stage-4 onset and the cut-backs must recover (case 13 has it on)."""
    return simulate(scene(material={"poisson": 0.4}, numeric=PLAIN_STEPS, **DEEP_1_1_1))


def test_case01_deep_stage4_nu04(deep_triaxial_nu04):
    """1:1:1 to strain 0.26 (stage 4), nu = 0.4, the step control by stiffening off.
    Stable: completes (every failed step recovered by cutback), finite, the force rises
    monotonically and steeply in stage 4 (slope at the end > 10 x the slope at strain 0.1),
    equal forces within 5 %."""
    outcome, problem = deep_triaxial_nu04
    assert outcome.completed, outcome.message
    assert_within_budget("case01", outcome, problem)
    e, F, _ = arrays(outcome)
    assert np.all(np.diff(F, axis=0) > 0)
    slope = np.diff(F[:, 0]) / np.diff(e)
    assert slope[-1] > 10 * slope[np.argmin(abs(e[1:] - 0.1))]
    spread = (F.max(axis=1) - F.min(axis=1))[2:] / F[2:].mean(axis=1)
    assert np.all(spread < 0.05), spread


def test_case02_near_incompressible_elastic():
    """nu = 0.49 (kappa = 83 GPa, 36 x E/3): no locking-driven breakdown of P2. Stable:
    converges without cutbacks, finite, 1:1:1 forces equal within 5 % (coarse mesh)."""
    outcome, problem = simulate(
        measured_scene(
            {
                "material": {"poisson": 0.49},
                "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": 0.03, "steps": 3},
                "mesh": {"size": 0.12, "pole_size": 0.04},
            }
        )
    )
    assert outcome.completed, outcome.message
    assert_within_budget("case02", outcome, problem)
    _, F, rec = arrays(outcome)
    assert all(r.cutbacks == 0 for r in rec)
    assert np.all((F.max(axis=1) - F.min(axis=1))[1:] < 0.05 * F[1:].mean(axis=1))
    assert rec[-1].volume_ratio < 1.0


def test_case03_high_yield_stress_transition():
    """sy = 200 MPa (E/sy = 50): the sharpest stage 2-3 transition. Stable: completes past
    coalescence, finite, monotone force, coalescence detected."""
    outcome, problem = simulate(scene(material={"yield_stress": 200.0}, **DEEP_1_1_1))
    assert outcome.completed, outcome.message
    assert_within_budget("case03", outcome, problem)
    _, F, rec = arrays(outcome)
    assert np.all(np.diff(F, axis=0) > 0)
    assert any(any(r.coalesced.values()) for r in rec)


def test_case04_single_step_to_strain_01():
    """One requested step to strain 0.1. Newton alone would take it in one go (19
    iterations) and be 13 % off the incremental answer: plasticity needs small increments,
    so sub-steps are capped at stepping.max_strain_increment = 0.01. With Newton capped at 6
    iterations the first sub-step (10 iterations from rest) fails: cutback and regrowth
    must recover. Stable: completes with cutbacks, finite, and the force matches the
    10-step run within 2 % (sub-steps of 0.005-0.01 instead of 0.01: the step-size effect
    in benchmarks/results/plastic_convergence.md is 1 % between 0.01 and 0.005)."""
    uni = dict(rates=[0.0, 0.0, 1.0], walls=["z"])
    one = scene(**uni, output_strains=[0.1])
    one = measured_scene(
        {
            "material": {"yield_stress": SY, "poisson": NU},
            "loading": {**uni, "output_strains": [0.1]},
            "mesh": {"size": 0.12, "pole_size": 0.12},
            "newton": {"max_iterations": 6},
        }
    )
    single, p1 = simulate(one)
    ten, _ = simulate(scene(**uni, final_strain=0.1, steps=10))
    assert single.completed, single.message
    assert_within_budget("case04", single, p1)
    last = single.records[-1]
    assert last.cutbacks > 0 and last.substeps >= 10
    f1, f10 = last.force[2], ten.records[-1].force[2]
    assert abs(f1 - f10) < 0.02 * f10, (f1, f10)


def test_case05_unload_reload():
    """Walls to strain 0.1, back to 0.092, forward to 0.12 (uniaxial; a further retreat
    loses contact: the elastic springback is ~0.015 in strain). Stable: elastic
    unloading (no plastic flow while the force drops: plastic volume fraction 0 on the
    unloading branch), and the reloading curve rejoins the loading curve: the force at
    0.12 lies on the extrapolated monotone curve within 3 %, and reloading is stiffer
    than the first loading (elastic until the previous yield state)."""
    uni = dict(rates=[0.0, 0.0, 1.0], walls=["z"], steps=24)
    path = simulate(scene(**uni, path=[0.1, 0.092, 0.12]))
    mono = simulate(scene(**uni, final_strain=0.12))
    out, problem = path
    assert out.completed, out.message
    assert_within_budget("case05", out, problem)
    strain = np.array([r.displacement[2] for r in out.records]) / 0.5
    F = np.array([r.force[2] for r in out.records])
    pvf = np.array([r.plastic_volume_fraction for r in out.records])
    unloading = np.flatnonzero(np.diff(strain) < 0) + 1
    assert unloading.size > 0
    assert np.all(np.diff(F)[unloading - 1] < 0) and np.all(F[unloading] > 0)
    assert np.all(pvf[unloading] == 0.0), pvf[unloading]
    f_mono = mono[0].records[-1].force[2]
    assert abs(F[-1] - f_mono) < 0.03 * f_mono, (F[-1], f_mono)


def test_case06_fixed_wall_touched_by_bulging():
    """1:1:0 with all three walls: the z wall stays at R0 and carries only what the particle
    pushes against it by bulging (Poisson effect at first, then displaced plastic
    material). Stable: completes, finite; F_z is negligible at first (< 1 % of F_x at
    strain 0.02: 0.0036 N vs 5.7 N seen), then grows monotonically to a good part of F_x
    (48 % at strain 0.2 seen; asserted > 25 %)."""
    outcome, problem = simulate(scene(rates=[1.0, 1.0, 0.0], final_strain=0.2, steps=10))
    assert outcome.completed, outcome.message
    assert_within_budget("case06", outcome, problem)
    _, F, _ = arrays(outcome)
    assert F[1, 2] < 0.01 * F[1, 0]
    assert np.all(np.diff(F[1:, 2]) > 0)
    assert F[-1, 2] > 0.25 * F[-1, 0]


@pytest.mark.parametrize("factor", [0.01, 100.0])
def test_case07_penalty_scaling(factor):
    """Penalty x0.01 and x100 of the default (k = 100 E / h), 1:1:1 to strain 0.06. Stable:
    converges; the force-weighted penetration g = int k g^2 / int k g falls as k grows,
    between 1/k (pressure unchanged) and 1/sqrt(k) (a soft penalty spreads the contact and
    lowers the pressure: x0.01 gave 39 g at g/d = 10 %). Forces: x0.01 is softer by the
    penetration (8 % seen, below 20 % asserted); x100 is 2.9 % stiffer although the default's
    penetration costs only 0.25 % of the force: pinning every facet quadrature point to the
    plane over-constrains the P2 surface (penalty locking); below 5 % asserted, and the
    default factor 100 is kept for that reason. The nodal maximum does
    not scale (x100: 3.0e-4 vs 1.8e-4 mm): P2 facet nodes overshoot between the quadrature
    points where the penalty acts; it is reported, not asserted."""
    loading = {"rates": [1.0, 1.0, 1.0], "final_strain": 0.06, "steps": 3}
    runs = {}
    for name, f in (("base", 1.0), ("other", factor)):
        runs[name] = simulate(
            measured_scene(
                {
                    "material": {"yield_stress": SY, "poisson": NU},
                    "loading": loading,
                    "mesh": {"size": 0.12, "pole_size": 0.12},
                    "contact": {"penalty_factor": 100.0 * f},
                }
            )
        )
    (base, _), (other, po) = runs["base"], runs["other"]
    assert other.completed, other.message
    assert_within_budget(f"case07_x{factor:g}", other, po)
    g0, g1 = base.records[-1].mean_penetration, other.records[-1].mean_penetration
    lo, hi = sorted((0.5 / factor, factor**-0.5))
    assert lo <= g1 / g0 <= hi, (g0, g1)
    f0, f1 = base.records[-1].force[0], other.records[-1].force[0]
    assert abs(f1 - f0) / f0 < (0.05 if factor > 1 else 0.20), (f0, f1)
    its = sum(r.newton_iterations for r in other.records)
    print(f"penalty x{factor}: F_x {f1:.3f} N vs {f0:.3f} N, mean penetration {g1:.3g} vs "
          f"{g0:.3g} mm, nodal max {other.records[-1].max_penetration:.3g} vs "
          f"{base.records[-1].max_penetration:.3g} mm, {its} Newton iterations")  # fmt: skip


def test_case08_contact_impingement(deep_triaxial_nu04):
    """1:1:1 past the strain where the contact patches reach the octant's edges (model:
    r_i^2 + r_j^2 <= R^2 near strain 0.19): the free surface shrinks to a few % and the
    solver keeps converging; forces stay equal across walls (checked in case 1)."""
    outcome, _ = deep_triaxial_nu04
    free = np.array([r.free_surface_fraction for r in outcome.records])
    assert free[-1] < 0.15
    assert np.all(np.diff(free[1:]) < 0.02)  # shrinks (up to contact-node snapping)


def test_case09_undeformed_first_newton_step_is_finite():
    """At u = 0 the trial deviator is 0. The return map normalises it (s / |s|) only where
    the trial state yields, which needs |s| >= sqrt(2/3) sy > 0, so no 0/0 can arise from
    it (removing material.py's 1e-12 mu regularisation leaves this test green: it is
    defensive). What the test guards: the residual, tangent, yield indicator and plastic
    increment of the undeformed state, and the first Newton step from it, are finite:
    a flow direction computed outside the yield condition would make them NaN."""
    sc = scene(rates=[1.0, 1.0, 1.0], final_strain=0.01, steps=1)
    p = ParticleProblem(sc, build_octant(sc))
    b = fem.assemble_vector(p.residual)
    A = fem.assemble_matrix(p.jacobian)
    assert on_every_rank(np.all(np.isfinite(b.array)) and np.allclose(b.array, 0.0))
    assert on_every_rank(np.all(np.isfinite(A.data)))
    G = p.history["plastic_metric"]
    for expr in (p.material.yielding(p.F, G), p.material.plastic_strain_increment(p.F, G)):
        total = p.comm.allreduce(fem.assemble_scalar(fem.form(expr * p.dx)), op=MPI.SUM)
        assert total == 0.0  # finite, and nothing yields at rest
    p.set_time(0.01 * 0.5)
    result = p.solve()
    assert result.converged and np.all(np.isfinite(result.residual_norms))


def test_case10_asymmetric_2_1_05():
    """2:1:0.5 to strain 0.2. Stable: completes, finite; the forces keep the order of the
    rates (F_x > F_y > F_z) once all contacts are established."""
    outcome, problem = simulate(scene(rates=[2.0, 1.0, 0.5], final_strain=0.2, steps=10))
    assert outcome.completed, outcome.message
    assert_within_budget("case10", outcome, problem)
    _, F, _ = arrays(outcome)
    assert np.all(F[2:, 0] > F[2:, 1]) and np.all(F[2:, 1] > F[2:, 2])


@pytest.mark.mpi
@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="launches its own mpirun")
def test_case11_deep_triaxial_np2_equals_np1(tmp_path):
    """Case 1's scene (shorter: strain 0.22) serially and with mpirun -n 2: same forces
    to 1e-8 relative (Newton converged to 1e-10; the partitions differ by round-off)."""
    (tmp_path / "s.toml").write_text(
        "[material]\nyield_stress = 100.0\npoisson = 0.4\n[loading]\nrates = [1.0, 1.0, 1.0]\n"
        "final_strain = 0.22\nsteps = 11\n[mesh]\nsize = 0.12\npole_size = 0.12\n"
        "[output]\nfield_interval = 0\n"
    )
    cli = [str(VENV_BIN / "sphere-triax")]
    for n, out in ((1, "a"), (2, "b")):
        cmd = [*cli, "run", "s.toml", "--out", out, "-q"]
        cmd = cmd if n == 1 else [*mpirun(), "-n", "2", *cmd]
        proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=1800)
        assert proc.returncode == 0, proc.stderr[-2000:]
    a = np.genfromtxt(tmp_path / "a" / "curves.csv", delimiter=",", names=True)
    b = np.genfromtxt(tmp_path / "b" / "curves.csv", delimiter=",", names=True)
    for col in ("F_x", "F_y", "F_z"):
        assert np.abs(a[col] - b[col]).max() <= 1e-8 * np.abs(a[col]).max(), col


CASE12 = dict(rates=[1.0, 1.0, 1.0], final_strain=0.1, steps=2)
#: the mesh of front point h0.12_pole0.03_de0.01, which has no patch zone
CASE12_MESH = {"pole_size": 0.03, "patch_refinement": False}


@pytest.fixture(scope="module")
def case12_reference():
    """Case 12's scene at sub-steps of 0.005 from the start (it never meets the barrier)."""
    fine = measured_scene(
        {
            "material": {"yield_stress": SY, "poisson": NU},
            "loading": CASE12,
            "mesh": {"size": 0.12, **CASE12_MESH},
            "stepping": {"max_strain_increment": 0.005},
        }
    )
    outcome, _ = simulate(fine)
    assert outcome.completed, outcome.message
    return outcome


def test_case12_barrier_state_recovered_by_an_interval_retry(case12_reference):
    """1:1:1 at 0.12 mm with the default pole zone (0.03 mm) and sub-steps of 0.01: on
    DOLFINx 0.11 the path of those sub-steps reaches a state at strain 0.0725 that no
    smaller sub-step gets past (Newton cycles at 1e-3 N down to the floor of 8 halvings;
    without step_policies.INTERVAL_RETRIES the run stops there, front point
    h0.12_pole0.03_de0.01, benchmarks/results/newton.md); the interval is done again from
    strain 0.05 at half the sub-step. On DOLFINx 0.9 (the container) the path passes that
    state: where Newton cycles depends on the last digits. Stable, whichever path the
    platform takes: the run completes within its budget, and its forces at 0.1 are within
    2 % of a run at sub-steps of 0.005 from the start: the path is sub-steps of 0.01
    throughout (0.9: measured 1.2 % below, 1.4 % on the z wall: the first-order load-step
    error of the larger sub-step) or, after the retry, 0.005 from strain 0.05 (0.11:
    within 0.05 %). That the retry itself recovers is case 12b's test, on a barrier that
    does not depend on the platform. Converged to atol alone (force_rtol = 0), where the
    barrier shows: at the default force_rtol of 1e-4 of the ~10 N wall force, the cycling
    at 1e-3 N counts as converged."""
    coarse = scene(mesh=CASE12_MESH, numeric={"force_rtol": 0.0}, **CASE12)
    outcome, problem = simulate(coarse)
    assert outcome.completed, outcome.message
    assert_within_budget("case12", outcome, problem)
    ratio = outcome.records[-1].force / case12_reference.records[-1].force
    print(f"case12: forces at 0.1 / the 0.005-sub-step run's: {ratio}")
    assert np.all(np.abs(ratio - 1.0) < 0.02), ratio


def test_case12b_interval_retry_restores_the_interval_start(caplog):
    """Case 12's scene, reported every 0.025 to 0.075, with a barrier that holds on every
    platform: Newton 'fails' (conftest.FaultPlan) every sub-step ending past strain 0.0625
    until the interval is done again (below the real barrier, which this scene meets near
    0.0707 on DOLFINx 0.11 at the default force_rtol). The first pass
    converges up to 0.0625 and fails from there down to the floor, every cut-back an injected
    failure; the interval is done again once, from strain 0.05 at half the nominal
    sub-step, and the run completes. The retry must restore the whole state at 0.05
    (displacement, plastic history, time, the predictor's previous state): it needs one
    retry and no real Newton failure, the forces at 0.05 equal those of the run without a
    barrier (same path, to 1e-9), and at 0.075 they match the run at half the sub-step
    from the start to 0.5 %. With the plastic history not restored (solver.py) the run
    takes two retries and 7 real failures besides the 10 injected ones, and its forces at
    0.075 are 0.47-0.65 % high: the retry and cut-back counts are what catch it, the force
    check only just."""
    import logging

    loading = dict(rates=[1.0, 1.0, 1.0], final_strain=0.075, steps=3)
    rule = FaultPlan(lambda a, b, retried: b > 0.0625 + 1e-12 and not retried)
    with caplog.at_level(logging.INFO):
        outcome, problem = simulate(scene(mesh=CASE12_MESH, **loading), solve=rule)
    assert outcome.completed, outcome.message
    assert caplog.text.count("the floor was reached; the interval again") == 1
    assert "the interval again from strain 0.050000" in caplog.text
    assert rule.failures > 0 and sum(r.cutbacks for r in outcome.records) == rule.failures
    assert on_every_rank(np.all(np.isfinite(problem.u.x.array)))
    plain, _ = simulate(scene(mesh=CASE12_MESH, **{**loading, "final_strain": 0.05, "steps": 2}))
    assert np.allclose(outcome.records[2].force, plain.records[2].force, rtol=1e-9)
    half = scene(mesh=CASE12_MESH, numeric={"max_strain_increment": 0.025 / 6}, **loading)
    reference, _ = simulate(half)
    expected = reference.records[-1].force
    assert np.allclose(outcome.records[-1].force, expected, rtol=5e-3), (
        outcome.records[-1].force,
        expected,
    )


def interval_costs(outcome):
    """Newton iterations of each reported interval, failed attempts included."""
    return np.array([r.newton_iterations + r.failed_iterations for r in outcome.records[1:]])


def test_case13_stiffening_control_keeps_the_stage4_onset_cheap(deep_triaxial_nu04):
    """Case 1's scene (to stage 4, reported every 0.02) with the default
    stepping.stiffening_limit = 1.25. Without it the stage-4 onset (0.18-0.20: the force
    triples) takes a failed attempt of the full 25 iterations and 5.2 times the median
    interval's iterations (the fixture's run, asserted below so that this test shows what
    the control changes); with it, no sub-step fails, no interval costs more than 5 times
    the median (the bound of benchmarks/step_cost.py, stated there for wall time: here by
    Newton iterations, which the wall time follows), and the run keeps to its budget. Its
    forces are no further from a run at sub-steps of 0.0025 than the plain run's, or within
    1 % of it, at every reported strain
    (benchmarks/results/hard.md, F_x: the same to 0.14, where the control does not act; -1.8 %
    against -2.7 % at 0.16, -2.2 % against -3.4 % at 0.18, -0.50 % against +0.29 % at 0.20:
    the smaller sub-steps carry less of the first-order load-step error; the largest
    interval 2.5 x the median; 225 Newton iterations in 40 sub-steps)."""
    plain, _ = deep_triaxial_nu04
    costs = interval_costs(plain)
    assert sum(r.failed_iterations for r in plain.records) > 0
    assert costs.max() > 5 * np.median(costs)
    outcome, problem = simulate(scene(material={"poisson": 0.4}, **DEEP_1_1_1))
    assert problem.scene.stepping.stiffening_limit == 1.25
    assert outcome.completed, outcome.message
    assert_within_budget("case13", outcome, problem)
    costs = interval_costs(outcome)
    assert sum(r.failed_iterations for r in outcome.records) == 0
    assert costs.max() <= 5 * np.median(costs), costs
    fine, _ = simulate(
        scene(
            material={"poisson": 0.4},
            numeric={"max_strain_increment": 0.0025, **PLAIN_STEPS},
            **DEEP_1_1_1,
        )
    )
    F_ref, F_plain, F = (np.array([r.force for r in o.records[1:]]) for o in (fine, plain, outcome))
    error, error_plain = np.abs(F / F_ref - 1), np.abs(F_plain / F_ref - 1)
    assert np.all((error <= error_plain + 1e-9) | (error <= 0.01)), (error, error_plain)
