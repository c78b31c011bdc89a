"""The law past impingement (sphere_triax.analysis.past_impingement). Units: mm, N, MPa.

Truths used here, none made by the module under test:

* material.py's volumetric law (the FEM's) and hand derivations of the filled box;
* a synthetic FEM-like curve (extended_reference.py) written from the module docstring's
  Eqs. (a)-(c) with scipy's brentq, started from the impingement state of
  ``independent_model`` (ball in box, volume and areas integrated numerically; no code
  shared with the package).  The package's fit must recover H and beta from it.
"""

import independent_model as ref
import numpy as np
import pytest
from extended_reference import (
    BETA_TRUE,
    GAMMA_TRUE,
    H_TRUE,
    KAPPA,
    R0,
    SHEAR,
    STRAINS,
    V0,
    YIELD,
    synthetic_run,
)
from scipy.optimize import brentq

from sphere_triax.analysis import past_impingement as pi
from sphere_triax.analysis.hardness_fit import Run
from sphere_triax.analysis.truncated_sphere import elastic_asymptote_force, wall_response
from sphere_triax.material import NeoHookean


def test_volumetric_pressure_is_the_materials():
    # material.py: Kirchhoff volumetric stress J U'(J); Cauchy mean stress = that / J, and
    # the pressure is its negative.
    mat = NeoHookean(10000.0, 0.3)
    for J in (0.66, 0.81, 0.97, 1.0, 1.05):
        assert pi.volumetric_pressure(J, KAPPA) == pytest.approx(
            -mat.kirchhoff_volumetric(J) / J, rel=1e-14, abs=1e-10
        )


def test_bulk_asymptote_of_a_cube_by_hand():
    # Cube filled at J = 0.81: 8 a^3 = J V0 = 0.4241150 -> a = 0.3756625 mm, a^2 = 0.1411223;
    # p = kappa/2 (1/J - J) = 4166.667 (1.2345679 - 0.81) = 1769.0329 MPa;
    # F = p 4 a^2 = 1769.0329 * 0.5644894 = 998.6003 N on every wall.
    a = (0.81 * V0 / 8) ** (1 / 3)
    assert a == pytest.approx(0.3756625, abs=1e-7)
    F = pi.bulk_asymptote_forces([a, a, a], R0, KAPPA)
    assert F == pytest.approx([998.6003] * 3, abs=1e-4)


def test_bulk_asymptote_of_a_box_by_hand():
    # r = (0.35, 0.40, 0.45): V_box = 8 * 0.063 = 0.504 mm^3, J = 0.504 / 0.5235988 = 0.9625691;
    # p = 4166.667 (1.0388866 - 0.9625691) = 317.9890 MPa; faces 4 r_j r_k = 0.72, 0.63, 0.56:
    # F = 228.9521, 200.3331, 178.0738 N.
    assert pi.box_volume_ratio([0.35, 0.40, 0.45], R0) == pytest.approx(0.9625691, abs=1e-7)
    F = pi.bulk_asymptote_forces([0.35, 0.40, 0.45], R0, KAPPA)
    assert F == pytest.approx([228.9521, 200.3331, 178.0738], abs=1e-4)


def test_linear_volumetric_law_is_26_percent_low_at_J_066():
    # p/kappa: neo-Hookean (1/0.66 - 0.66)/2 = 0.4275758, linear 1 - 0.66 = 0.34:
    # the linear form is 0.4275758/0.34 - 1 = 25.76 % below.
    J = 0.66
    nh = pi.volumetric_pressure(J, KAPPA)
    lin = pi.linear_volumetric_pressure(J, KAPPA)
    assert nh / KAPPA == pytest.approx(0.4275758, abs=1e-7)
    assert nh / lin - 1 == pytest.approx(0.2576, abs=1e-4)
    # the code's former asymptote 4 r^2 kappa (1 - 8 r^3/V0) is that linear form for the cube
    a = (J * V0 / 8) ** (1 / 3)
    old = elastic_asymptote_force(a, KAPPA, R0)
    new = pi.bulk_asymptote_forces([a, a, a], R0, KAPPA)[0]
    assert new / old - 1 == pytest.approx(0.2576, abs=1e-4)
    assert abs(old - new) / new > 0.20  # a law built on it fails a 5 % target by far


def test_starts_on_the_papers_law_and_ends_on_the_bulk_asymptote():
    # 1:1:0.5 from the paper's law at its impingement to a box at J_box = 0.7
    c = np.array([1.0, 1.0, 0.5])
    s_imp = ref.impingement_strain(c, (1, 1, 1), R0, H_TRUE, KAPPA, 0.3)
    r_imp = R0 * (1 - s_imp * c)
    state = pi.impingement_state(r_imp, R0, H_TRUE, KAPPA)
    F, J, phi = pi.extended_forces(r_imp, state, R0, KAPPA, H_TRUE, BETA_TRUE)
    paper = ref.solve_state(R0 - r_imp, (1, 1, 1), R0, H_TRUE, KAPPA).F
    assert F == pytest.approx(paper, rel=1e-9)  # continuous at impingement
    assert phi == pytest.approx(0.0, abs=1e-12)
    # deep in stage 4 the box is full: J -> J_box, F -> p(J_box) 4 r_j r_k
    s = brentq(lambda s: pi.box_volume_ratio(R0 * (1 - s * c), R0) - 0.7, s_imp, 0.6)
    r = R0 * (1 - s * c)
    F, J, phi = pi.extended_forces(r, state, R0, KAPPA, H_TRUE, BETA_TRUE)
    assert J == pytest.approx(0.7, rel=1e-6)
    assert F == pytest.approx(pi.bulk_asymptote_forces(r, R0, KAPPA), rel=1e-5)


# ----------------------------------------------------------- synthetic curve, fit recovers it
@pytest.fixture(scope="module")
def synthetic():
    strains = STRAINS
    loads = ((1, 1, 1), (1, 1, 0.5), (1, 0.5, 0.5), (1, 1, 0.25))
    return [synthetic_run(L, H_TRUE, BETA_TRUE, strains) for L in loads]


def test_synthetic_curve_goes_deep_into_stage_4(synthetic):
    run = synthetic[0]  # 1:1:1 to strain 0.36: J_box = 1.9099 (0.64)^3 = 0.50
    assert pi.box_volume_ratio(R0 - run.d[-1], R0) < 0.55
    assert run.F[-1, 0] > 10 * run.F[7, 0]


def test_fit_recovers_beta_at_known_H(synthetic):
    fit = pi.fit_extended(synthetic, R0, KAPPA, H_TRUE)
    # the reference and the package agree to ~1e-12 relative (areas, volume, brentq/Newton at
    # 1e-15); beta is recovered to the optimiser's termination
    assert fit.beta == pytest.approx(BETA_TRUE, rel=1e-6)
    assert fit.max_rel_error_past < 1e-8
    assert fit.n_points_past > 60


def test_fit_recovers_H_and_beta_together(synthetic):
    fit = pi.fit_extended(synthetic, R0, KAPPA, None, beta0=0.2)
    assert fit.H == pytest.approx(H_TRUE, rel=1e-6)
    assert fit.beta == pytest.approx(BETA_TRUE, rel=1e-5)
    assert fit.rel_rms < 1e-7


# --------------------------------------------------- the deviator of the flowing box (d)
LOADS = ((1, 1, 1), (1, 1, 0.5), (1, 0.5, 0.5), (1, 1, 0.25))


@pytest.fixture(scope="module")
def with_deviator():
    return [synthetic_run(L, H_TRUE, BETA_TRUE, STRAINS, GAMMA_TRUE, SHEAR, YIELD) for L in LOADS]


def test_fit_recovers_beta_and_gamma(with_deviator):
    fit = pi.fit_extended(with_deviator, R0, KAPPA, H_TRUE, yield_stress=YIELD, shear_modulus=SHEAR)
    assert fit.beta == pytest.approx(BETA_TRUE, rel=1e-5)
    assert fit.gamma == pytest.approx(GAMMA_TRUE, rel=1e-4)
    assert fit.max_rel_error_past < 1e-7


def test_the_deviator_splits_the_filled_box_by_the_yield_stress(with_deviator):
    """Deep in the filled box (J_box ~ 0.5), on 1:1:0.5: the faces' tractions differ by
    the von Mises bound, t_x - t_z = sqrt(2/3) sy (n_x - n_z) / J with n = (1, 1, -2) /
    sqrt(6), i.e. sy / J (hand: sqrt(2/3) * 3 / sqrt(6) = 1), while without (d) they are
    equal; 1:1:1 has no deviator at all."""
    run = with_deviator[1]
    ext = pi.extended_response(
        run.d, run.walls, R0, H_TRUE, KAPPA, BETA_TRUE, "first_order", YIELD,
        GAMMA_TRUE * SHEAR,
    )  # fmt: skip
    r = R0 - run.d[-1]
    faces = 4 * np.array([r[1] * r[2], r[0] * r[2], r[0] * r[1]])
    J = ext.J[-1]
    assert ext.phi[-1] == pytest.approx(1.0, abs=1e-6)
    t = ext.forces[-1] / faces
    assert t[0] - t[2] == pytest.approx(YIELD / J, rel=1e-3)
    plain = pi.extended_response(run.d, run.walls, R0, H_TRUE, KAPPA, BETA_TRUE)
    t0 = plain.forces[-1] / faces
    assert abs(t0[0] - t0[2]) < 1e-3 * YIELD
    cube = with_deviator[0]
    both = [
        pi.extended_response(cube.d, cube.walls, R0, H_TRUE, KAPPA, BETA_TRUE, "first_order", *dev)
        for dev in ((YIELD, GAMMA_TRUE * SHEAR), (None, None))
    ]
    assert np.allclose(both[0].forces, both[1].forces, rtol=1e-12, equal_nan=True)


def test_a_wrong_beta_misses_the_curve(synthetic):
    # the synthetic points past impingement are sensitive to beta: 20 % off -> > 5 % error
    run = synthetic[1]
    ext = pi.extended_response(run.d, run.walls, R0, H_TRUE, KAPPA, 1.2 * BETA_TRUE)
    rel = np.abs(ext.forces - run.F)[ext.past] / run.F[ext.past]
    assert rel.max() > 0.05


def test_extended_response_equals_the_papers_law_before_impingement(synthetic):
    run = synthetic[2]
    ext = pi.extended_response(run.d, run.walls, R0, H_TRUE, KAPPA, BETA_TRUE)
    paper = wall_response(run.d, run.walls, R0, H_TRUE, KAPPA)
    before = ~ext.past
    assert before.sum() >= 8 and ext.past.sum() >= 3
    np.testing.assert_array_equal(ext.forces[before], paper.forces[before])
    assert (ext.phi[ext.past] > 0).all() and (np.diff(ext.phi[ext.past]) > 0).all()


def test_missing_wall_pair_has_no_law_past_impingement():
    # two pairs (z free): impingement exists but no closed box -> nan past it, never made up
    d = np.linspace(0, 0.3, 31)[:, None] * R0 * np.array([1.0, 1.0, 0.0])  # impinges at 0.23
    walls = np.array([True, True, False])
    ext = pi.extended_response(d, walls, R0, H_TRUE, KAPPA, BETA_TRUE)
    assert ext.past.any()
    assert np.isnan(ext.forces[ext.past]).all()


def test_fit_without_points_past_impingement_says_so():
    d = np.linspace(0, 0.1, 11)[:, None] * R0 * np.ones(3)
    F = wall_response(d, np.ones(3, bool), R0, H_TRUE, KAPPA).forces
    with pytest.raises(ValueError, match="too few points past impingement"):
        pi.fit_extended([Run(d, F, np.ones(3, bool))], R0, KAPPA, H_TRUE)
