"""The law past impingement (sphere_triax.analysis.past_impingement). Units: mm, N, MPa.

Truths used here, none made by the module under test:

* material.py's volumetric law (the FEM's) and hand derivations of the filled box;
* a synthetic FEM-like curve (extended_reference.py) written from the module docstring's
  Eqs. (a)-(c) and onset rule (4) with scipy's brentq, started from the onset state of
  ``independent_model`` (ball in box, volume and areas integrated numerically; no code
  shared with the package).  The package's fit must recover H, A, b and gamma from it.
"""

import numpy as np
import pytest
from scipy.optimize import brentq

import independent_model as ref
from extended_reference import (
    A_TRUE,
    B_TRUE,
    GAMMA_TRUE,
    H_TRUE,
    KAPPA,
    R0,
    SHEAR,
    STRAINS,
    V0,
    YIELD,
    paper_state,
    reference_extended,
    reference_onset,
    synthetic_run,
)
from sphere_triax.analysis import past_impingement as pi
from sphere_triax.analysis import past_impingement_fit as pif
from sphere_triax.analysis.hardness_fit import Run
from sphere_triax.analysis.model_limit import elastic_asymptote_force, model_limit
from sphere_triax.analysis.truncated_sphere import wall_response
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
    # the paper's elastic asymptote 4 r^2 kappa (1 - 8 r^3/V0) is that linear form for the cube
    a = (J * V0 / 8) ** (1 / 3)
    old = elastic_asymptote_force(a, KAPPA, R0)
    new = pi.bulk_asymptote_forces([a, a, a], R0, KAPPA)[0]
    assert new / old - 1 == pytest.approx(0.2576, abs=1e-4)
    assert abs(old - new) / new > 0.20  # a law built on it fails a 5 % target by far


def test_confinement_curve_by_hand():
    # (a) at A = 0.65, b = 0.33, H = 182.2 (b H = 60.126 MPa): J_c = 0.97 gives
    # p = 4166.667 (1/0.97 - 0.97) = 253.8660 MPa, v = 0.65 exp(-253.8660/60.126) = 0.0095328,
    # so J_box = 0.9795328 must give back J_c = 0.97
    Jb = 0.979532808696076
    J = pi.confined_volume_ratio(Jb, KAPPA, H_TRUE, A_TRUE, B_TRUE)
    assert J == pytest.approx(0.97, abs=1e-13)
    # one curve for every J_box: the void J_box - J_c grows with J_box (the box loosens)
    Jbs = np.linspace(0.9, 1.8, 19)
    v = Jbs - pi.confined_volume_ratio(Jbs, KAPPA, H_TRUE, A_TRUE, B_TRUE)
    assert (np.diff(v) > 0).all() and v[0] < 1e-3 and v[-1] > 0.5
    # a filled box: no void left (J_c = J_box to round-off)
    assert pi.confined_volume_ratio(0.5, KAPPA, H_TRUE, A_TRUE, B_TRUE) == pytest.approx(0.5)


def _path(rates, strains=STRAINS):
    c = np.asarray(rates, float) / max(rates)
    return strains[:, None] * R0 * c


def test_package_agrees_with_the_reference_for_one_state():
    # 1:1:0.5 at strain 0.22, from an onset at 0.2077, with a deviator s: the hand-written
    # Eqs. (a)-(c) (brentq, ball-in-box reference) against the package's
    c = np.array([1.0, 1.0, 0.5])
    r_on, r = R0 * (1 - 0.2077 * c), R0 * (1 - 0.22 * c)
    s = np.array([40.0, 40.0, -80.0])
    F_ref, phi_ref, J_ref = reference_extended(r, r_on, H_TRUE, A_TRUE, B_TRUE, s, full=True)
    state = pi.impingement_state(r_on, R0, H_TRUE, KAPPA)
    F, J, phi = pi.extended_forces(r, state, R0, KAPPA, H_TRUE, A_TRUE, B_TRUE, s)
    assert 0.3 < phi_ref < 0.7  # a box half filled (0.41): every term of (b), (c) counts
    assert J == pytest.approx(J_ref, rel=1e-12)
    assert phi == pytest.approx(phi_ref, rel=1e-9)
    assert F == pytest.approx(F_ref, rel=1e-9)


def test_starts_on_the_papers_pressure_and_ends_on_the_bulk_asymptote():
    # 1:1:0.5 from the paper's law at the onset r_on to a box at J_box = 0.7
    c = np.array([1.0, 1.0, 0.5])
    r_on = R0 * (1 - 0.2077 * c)
    state = pi.impingement_state(r_on, R0, H_TRUE, KAPPA)
    J, phi, P = pi.extended_state(r_on, state, R0, KAPPA, H_TRUE, A_TRUE, B_TRUE)
    J_on, P_on, _ = paper_state(r_on, H_TRUE)
    assert phi == pytest.approx(0.0, abs=1e-12)
    assert P == pytest.approx(P_on, rel=1e-9)  # the pressure is continuous at the onset
    F, _, _ = pi.extended_forces(r_on, state, R0, KAPPA, H_TRUE, A_TRUE, B_TRUE)
    paper = ref.solve_state(R0 - r_on, (1, 1, 1), R0, H_TRUE, KAPPA).F
    # the forces up to the volume of (a) in (c): F J_on / J_c = the paper's
    assert F * J_on / J == pytest.approx(paper, rel=1e-9)
    assert abs(J / J_on - 1) < 2e-3
    s = brentq(lambda s: pi.box_volume_ratio(R0 * (1 - s * c), R0) - 0.7, 0.21, 0.6)
    r = R0 * (1 - s * c)
    F, J, phi = pi.extended_forces(r, state, R0, KAPPA, H_TRUE, A_TRUE, B_TRUE)
    assert J == pytest.approx(0.7, rel=1e-6)
    assert F == pytest.approx(pi.bulk_asymptote_forces(r, R0, KAPPA), rel=1e-5)


# ------------------------------------------------------------------------- the onset (4)
def _onset(rates, A=A_TRUE, b=B_TRUE, d=None):
    d = _path(rates) if d is None else d
    lim = model_limit(d, np.ones(3, bool), R0, H_TRUE, KAPPA, extrapolate=False)
    return pi.find_onset(d, lim, R0, H_TRUE, KAPPA, A, b), lim


def test_onset_at_the_crossing_strictly_before_impingement():
    fine = np.linspace(0.01, 0.3, 30)  # steps of 0.01: one (0.18) between onset and impingement
    onset, lim = _onset((1, 1, 1), d=_path((1, 1, 1), fine))
    s_ref, rule, s_imp = reference_onset((1, 1, 1), H_TRUE, A_TRUE, B_TRUE, fine)
    assert rule == onset["rule"] == "crossing"
    assert onset["strain"] == pytest.approx(s_ref, abs=1e-10)
    assert onset["strain"] < lim["strain"] - 0.01  # 0.1734 against 0.1892
    assert lim["strain"] == pytest.approx(s_imp, abs=1e-10)
    # the steps from the onset on take the extended law, also those before impingement
    ext = pi.extended_response(
        _path((1, 1, 1), fine), np.ones(3, bool), R0, H_TRUE, KAPPA, A_TRUE, B_TRUE
    )
    early = ext.after & ~ext.past
    assert early.sum() >= 1
    assert np.flatnonzero(ext.after)[0] == onset["step"]
    paper = wall_response(_path((1, 1, 1), fine), np.ones(3, bool), R0, H_TRUE, KAPPA).forces
    assert (np.abs(ext.forces[early] / paper[early] - 1) > 1e-3).all()


def test_onset_is_the_impingement_without_a_crossing():
    # 1:1:0.25 at the law's parameters, and 1:1:1 with a small void amplitude (the
    # confinement pressure stays below the paper's until impingement)
    for rates, A in (((1, 1, 0.25), A_TRUE), ((1, 1, 1), 0.2)):
        onset, lim = _onset(rates, A)
        _, rule, _ = reference_onset(rates, H_TRUE, A, B_TRUE, STRAINS)
        assert rule == onset["rule"] == "impingement"
        assert onset["strain"] == lim["strain"]
        np.testing.assert_array_equal(onset["d"], lim["d"])


def test_onset_window_starts_at_half_the_impingement_strain():
    # a void amplitude so large that the confinement pressure is above the paper's from the
    # start: the onset is the window's start, s_imp / 2, not the path's first step
    onset, lim = _onset((1, 1, 1), A=1e-3, b=0.01)
    # A exp(-p/(bH)) -> J_c = J_box: P_c = p(J_box) < 0 while the box is larger than V0
    assert onset["rule"] == "impingement"
    onset, lim = _onset((1, 1, 1), A=10.0, b=3.0)
    assert onset["rule"] == "window_start"
    assert onset["strain"] == pytest.approx(0.5 * lim["strain"], rel=1e-12)


def test_onset_is_recorded_once_and_never_re_entered():
    # load past the onset (0.1696), back off to 0.12 (below it, before impingement), reload
    # past impingement, back off to 0.15: the onset is the first loading's, and every step
    # after it keeps the extended law, also where the paper's law would be valid again
    s = np.array([0.02, 0.06, 0.1, 0.14, 0.16, 0.18, 0.15, 0.12, 0.16, 0.2, 0.26, 0.15])
    d = _path((1, 1, 1), s)
    first, _ = _onset((1, 1, 1), d=d)
    mono, _ = _onset((1, 1, 1), d=_path((1, 1, 1), np.append(s[:6], [0.2, 0.26])))
    assert first["strain"] == pytest.approx(mono["strain"], abs=1e-14)
    assert first["step"] == 5
    ext = pi.extended_response(d, np.ones(3, bool), R0, H_TRUE, KAPPA, A_TRUE, B_TRUE)
    np.testing.assert_array_equal(ext.after, np.arange(len(s)) >= 5)
    np.testing.assert_array_equal(ext.past, np.arange(len(s)) >= 9)
    paper = wall_response(d, np.ones(3, bool), R0, H_TRUE, KAPPA)
    assert paper.valid[[6, 7, 8, 11]].all()  # the paper's law has a value there ...
    back = [6, 7, 8, 11]
    state = pi.impingement_state(R0 - first["d"], R0, H_TRUE, KAPPA)
    F, _, _ = pi.extended_forces(R0 - d[back], state, R0, KAPPA, H_TRUE, A_TRUE, B_TRUE)
    np.testing.assert_allclose(ext.forces[back], F, rtol=1e-12)  # ... but is not used
    assert (np.abs(ext.forces[back] / paper.forces[back] - 1) > 1e-3).all()


# ----------------------------------------------------------- synthetic curve, fit recovers it
LOADS = ((1, 1, 1), (1, 1, 0.5), (1, 0.5, 0.5), (1, 1, 0.25))


@pytest.fixture(scope="module")
def synthetic():
    return [synthetic_run(L, H_TRUE, A_TRUE, B_TRUE, STRAINS) for L in LOADS]


def test_synthetic_curve_goes_deep_into_stage_4(synthetic):
    run = synthetic[0]  # 1:1:1 to strain 0.36: J_box = 1.9099 (0.64)^3 = 0.50
    assert pi.box_volume_ratio(R0 - run.d[-1], R0) < 0.55
    assert run.F[-1, 0] > 10 * run.F[7, 0]


def test_fit_recovers_A_and_b_at_known_H(synthetic):
    fit = pif.fit_extended(synthetic, R0, KAPPA, H_TRUE, start=(0.4, 0.5, 0.25))
    # the reference and the package agree to ~1e-12 relative (areas, volume, brentq/Newton at
    # 1e-15); A and b are recovered to the optimiser's termination
    assert fit.void_amplitude == pytest.approx(A_TRUE, rel=1e-6)
    assert fit.void_pressure_scale == pytest.approx(B_TRUE, rel=1e-6)
    assert fit.gamma is None and set(fit.stderr) == {"H", "void_amplitude", "void_pressure_scale"}
    assert fit.max_rel_error_past < 1e-8
    assert fit.n_points_past > 30
    # the onset of each run, recorded: three crossings before impingement, 1:1:0.25 at it
    assert fit.onset_rule_per_run == ("crossing", "crossing", "crossing", "impingement")
    per_run = zip(fit.onset_strain_per_run, fit.impingement_strain_per_run, LOADS, strict=True)
    for s_on, s_imp, L in per_run:
        assert s_on == pytest.approx(reference_onset(L, H_TRUE, A_TRUE, B_TRUE, STRAINS)[0])
        assert s_on <= s_imp


def test_fit_recovers_H_A_and_b_together(synthetic):
    fit = pif.fit_extended(synthetic, R0, KAPPA, None, start=(0.5, 0.4, 0.25))
    assert fit.H == pytest.approx(H_TRUE, rel=1e-6)
    assert fit.void_amplitude == pytest.approx(A_TRUE, rel=1e-5)
    assert fit.void_pressure_scale == pytest.approx(B_TRUE, rel=1e-5)
    assert fit.rel_rms < 1e-7


# --------------------------------------------------- the deviator of the flowing box (6)
@pytest.fixture(scope="module")
def with_deviator():
    return [
        synthetic_run(L, H_TRUE, A_TRUE, B_TRUE, STRAINS, GAMMA_TRUE, SHEAR, YIELD) for L in LOADS
    ]


def test_fit_recovers_A_b_and_gamma(with_deviator):
    fit = pif.fit_extended(
        with_deviator,
        R0,
        KAPPA,
        H_TRUE,
        start=(0.5, 0.4, 0.4),
        yield_stress=YIELD,
        shear_modulus=SHEAR,
    )
    assert fit.void_amplitude == pytest.approx(A_TRUE, rel=1e-5)
    assert fit.void_pressure_scale == pytest.approx(B_TRUE, rel=1e-5)
    assert fit.gamma == pytest.approx(GAMMA_TRUE, rel=1e-4)
    assert fit.max_rel_error_past < 1e-7
    assert all(np.isfinite(v) and v > 0 for k, v in fit.stderr.items() if k != "H")


def test_the_deviator_splits_the_filled_box_by_the_yield_stress(with_deviator):
    """Deep in the filled box (J_box ~ 0.5), on 1:1:0.5: the faces' tractions differ by
    the von Mises bound, t_x - t_z = sqrt(2/3) sy (n_x - n_z) / J with n = (1, 1, -2) /
    sqrt(6), i.e. sy / J (hand: sqrt(2/3) * 3 / sqrt(6) = 1), while without (6) they are
    equal; 1:1:1 has no deviator at all."""
    run = with_deviator[1]
    law = (R0, H_TRUE, KAPPA, A_TRUE, B_TRUE)
    ext = pi.extended_response(run.d, run.walls, *law, "first_order", YIELD, GAMMA_TRUE * SHEAR)
    r = R0 - run.d[-1]
    faces = 4 * np.array([r[1] * r[2], r[0] * r[2], r[0] * r[1]])
    J = ext.J[-1]
    assert ext.phi[-1] == pytest.approx(1.0, abs=1e-6)
    t = ext.forces[-1] / faces
    assert t[0] - t[2] == pytest.approx(YIELD / J, rel=1e-3)
    plain = pi.extended_response(run.d, run.walls, *law)
    t0 = plain.forces[-1] / faces
    assert abs(t0[0] - t0[2]) < 1e-3 * YIELD
    cube = with_deviator[0]
    both = [
        pi.extended_response(cube.d, cube.walls, *law, "first_order", *dev)
        for dev in ((YIELD, GAMMA_TRUE * SHEAR), (None, None))
    ]
    assert np.allclose(both[0].forces, both[1].forces, rtol=1e-12, equal_nan=True)


def test_a_wrong_void_curve_misses_the_curve(synthetic):
    # the synthetic points past impingement are sensitive to A and b: 20 % off -> > 5 % error
    run = synthetic[1]
    for A, b in ((1.2 * A_TRUE, B_TRUE), (A_TRUE, 1.2 * B_TRUE)):
        ext = pi.extended_response(run.d, run.walls, R0, H_TRUE, KAPPA, A, b)
        rel = np.abs(ext.forces - run.F)[ext.past] / run.F[ext.past]
        assert rel.max() > 0.05


def test_extended_response_equals_the_papers_law_before_the_onset(synthetic):
    run = synthetic[2]
    ext = pi.extended_response(run.d, run.walls, R0, H_TRUE, KAPPA, A_TRUE, B_TRUE)
    paper = wall_response(run.d, run.walls, R0, H_TRUE, KAPPA)
    before = ~ext.after
    assert before.sum() >= 8 and ext.past.sum() >= 3
    assert not (ext.past & ~ext.after).any()  # the onset is at or before impingement
    np.testing.assert_array_equal(ext.forces[before], paper.forces[before])
    assert (ext.phi[ext.after] > 0).all() and (np.diff(ext.phi[ext.after]) > 0).all()


def test_missing_wall_pair_has_no_law_past_impingement():
    # two pairs (z free): impingement exists but no closed box -> nan past it, never made up
    d = np.linspace(0, 0.3, 31)[:, None] * R0 * np.array([1.0, 1.0, 0.0])  # impinges at 0.23
    walls = np.array([True, True, False])
    ext = pi.extended_response(d, walls, R0, H_TRUE, KAPPA, A_TRUE, B_TRUE)
    assert ext.past.any() and ext.onset is None and not ext.after.any()
    assert np.isnan(ext.forces[ext.past]).all()


def test_fit_without_points_past_impingement_says_so():
    d = np.linspace(0, 0.1, 11)[:, None] * R0 * np.ones(3)
    F = wall_response(d, np.ones(3, bool), R0, H_TRUE, KAPPA).forces
    with pytest.raises(ValueError, match="too few points past impingement"):
        pif.fit_extended([Run(d, F, np.ones(3, bool))], R0, KAPPA, H_TRUE)


def test_dem_text_describes_the_law():
    text = pif.extended_law_text()
    for part in (
        "J_c + A exp(-p(J_c)/(b H)) = J_box",
        "p(J) = kappa/2 (1/J - J)",
        "half the model's impingement strain",
        "r_on, recorded once, never re-entered",
        "at the latest the impingement",
        "P = P_c + (1 - phi)(P_on - p(J_c,on))",
        "3 P J_c V0 / (2 r_i)",
        "sqrt(2/3) yield_stress / (J_c |s_trial|)",
    ):
        assert part in text, part
    assert "beta" not in text and "v_imp" not in text
