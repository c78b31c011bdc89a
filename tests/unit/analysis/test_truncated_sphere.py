"""Tests of the analytic truncated-sphere model (Frenning 2013, Sec. 3-4). Units: mm, N, MPa."""

import numpy as np
import pytest

import independent_model as ref
from sphere_triax.analysis import truncated_sphere as ts
from sphere_triax.analysis.model_limit import (
    cavity_model_force,
    coalescence_force,
    elastic_asymptote_force,
    engineering_strain,
    model_limit,
)
from sphere_triax.analysis.truncated_sphere import (
    StrainDependentHardness,
    bulk_modulus,
    consistency_difference,
    consistency_epsilon,
    contact_forces,
    impingement_free,
    lateral_activation_distance,
    mean_pressure,
    solve_contacts,
    strain_dependent_hardness,
    truncated_sphere_radius,
    truncated_sphere_volume,
    wall_response,
)

R0 = 0.5
KAPPA = 10000.0 / (3 * (1 - 2 * 0.3))  # 8333.33 MPa
H = 182.2  # Table 1, sy = 100, nu = 0.3
V0 = 4 * np.pi * R0**3 / 3


def test_bulk_modulus_matches_paper():
    # E = 10 GPa: nu = 0.3 -> 1e4 / (3 * 0.4) = 8333.33; nu = 0.4 -> 1e4 / (3 * 0.2) = 16666.67
    assert bulk_modulus(1e4, [0.3, 0.4]) == pytest.approx([8333.333333, 16666.666667])


@pytest.mark.parametrize("consistency", ["first_order", "exact"])
@pytest.mark.parametrize("h", [0.0, 1e-3, 0.021864, 0.5, 5.0])
def test_undeformed_state_is_exactly_R0_with_zero_force(h, consistency):
    # All planes at r = R0: no contact has r < R0, so the active set is empty, no cap is cut,
    # eps = 0 and V = V0 -> R = R0 exactly (bitwise), for any H/kappa.
    r6 = np.full((4, 6), R0)
    R = truncated_sphere_radius(r6, R0, h, consistency=consistency)
    assert np.all(R == R0)
    F = contact_forces(r6, R, h * KAPPA)
    assert np.all(F == 0.0)
    sol = wall_response(
        np.zeros((2, 3)), [True, True, True], R0, h * KAPPA, KAPPA, consistency=consistency
    )
    assert np.all(sol.R == R0) and np.all(sol.forces == 0.0) and sol.valid.all()


@pytest.mark.parametrize("n", [2, 4, 6])
@pytest.mark.parametrize("h", [0.0, 0.021864, 0.5])
def test_R0_is_a_root_when_contacts_are_forced_active(n, h):
    # Forcing r_i = R0 active: 2(n-2) R0^3 - (3+h) n R0 R0^2 + 4 R0^3 + (1+h) n R0^3
    # = R0^3 [2n - 4 - 3n - hn + 4 + n + hn] = 0, so Eq. 12 / the n = 2 form must return R0
    # up to round-off.
    r = np.full(n, R0)
    R = truncated_sphere_radius(r, R0, h, active=np.ones(n, bool))
    assert R == pytest.approx(R0, rel=1e-13, abs=0)


def test_eq12_is_the_middle_root_of_the_cubic():
    rng = np.random.default_rng(12)
    m = 500
    r = rng.uniform(0.40, 0.5, (m, 6))
    h = rng.uniform(0.005, 0.05, m)
    # Eqs. (10)-(11) by hand with n = 6.
    A = (3 + h) * r.sum(-1) / (6 * 4)
    B = (4 * R0**3 + (1 + h) * (r**3).sum(-1)) / (4 * 4)
    R12 = truncated_sphere_radius(r, R0, h[:, None], active=np.ones((m, 6), bool))
    for k in range(m):
        roots = np.roots([1.0, -3 * A[k], 0.0, 2 * B[k]])
        if np.any(np.abs(roots.imag) > 1e-12):  # B/A^3 > 2: the physical root is gone
            assert np.isnan(R12[k])
            continue
        middle = np.sort(roots.real)[1]
        assert R12[k] == pytest.approx(middle, rel=1e-10)
    assert np.isfinite(R12).sum() > 0.9 * m


@pytest.mark.parametrize("h", [0.0, 0.021864, 0.3])
def test_two_contact_case_satisfies_first_order_volume(h):
    # n = 2: R^2 = (4 R0^3 + (1+h)(r1^3 + r2^3)) / ((3+h)(r1 + r2)); V from Eqs. (2)-(3) must
    # equal V0 (1 - eps) of Eq. (8), eps = h/(4 R0^3) sum (R^2 - r_i^2) r_i.
    rng = np.random.default_rng(2)
    r = rng.uniform(0.25, 0.499, (200, 2))
    R = truncated_sphere_radius(r, R0, h, active=np.ones(r.shape, bool))
    hand = np.sqrt((4 * R0**3 + (1 + h) * (r**3).sum(-1)) / ((3 + h) * r.sum(-1)))
    assert R == pytest.approx(hand, rel=1e-14)
    act = np.ones(r.shape, bool)
    V = truncated_sphere_volume(R, r, act)
    eps = consistency_epsilon(R, r, R0, h, act)
    assert V / V0 == pytest.approx(1 - eps, abs=1e-13)
    # and the symmetric per-axis form (multiplicity 2) gives the same radius
    Rsym = truncated_sphere_radius(
        np.c_[r[:, :1], np.full((200, 2), np.inf)], R0, h, multiplicity=2
    )
    Rdup = truncated_sphere_radius(np.repeat(r[:, :1], 2, 1), R0, h)
    assert Rsym == pytest.approx(Rdup, rel=1e-14)


def test_single_contact_case_satisfies_first_order_volume():
    # n = 1 (multiplicity 1, e.g. a half-particle): -2 R^3 - (3+h) r R^2 + 4R0^3 + (1+h) r^3 = 0,
    # solved by the bracketed Newton.
    h = 0.05
    r = np.linspace(0.3, 0.499, 20)[:, None]
    R = truncated_sphere_radius(r, R0, h)
    poly = -2 * R**3 - (3 + h) * r[:, 0] * R**2 + 4 * R0**3 + (1 + h) * r[:, 0] ** 3
    assert poly == pytest.approx(0.0, abs=1e-14)


@pytest.mark.parametrize("consistency", ["first_order", "exact"])
def test_radius_and_active_set_match_the_independent_reference(consistency):
    # Random states of up to three wall pairs, some fixed (d = 0), some missing.  The reference
    # (independent_model: ball inside the box of the walls, volume and areas integrated
    # numerically, R by brentq, no shared code) needs no active-set iteration: a wall joins once
    # R > r_i.  Before impingement both describe the same body, so R agrees to the reference's
    # round-off (V to ~4e-15 relative, xtol 1e-15 mm): rel 1e-11.  The active sets must agree
    # wherever r_i is not within 1e-12 of R (a fixed wall at R0 when nothing moves).
    rng = np.random.default_rng(3)
    m = 300
    d = rng.uniform(0, 0.2 * R0, (m, 3)) * (rng.random((m, 3)) < 0.7)
    walls = rng.random((m, 3)) < 0.8
    sol = wall_response(d, walls, R0, H, KAPPA, consistency=consistency)
    r = np.where(walls, R0 - d, np.inf)
    compared = 0
    for k in range(m):
        st = ref.solve_state(d[k], walls[k], R0, H, KAPPA, consistency)
        if not sol.valid[k]:  # the package says impinged or no root: so must the reference
            assert st.impinged or not np.isfinite(st.R), k
            continue
        assert not st.impinged, k
        assert sol.R[k] == pytest.approx(st.R, rel=1e-11), k
        clear = np.abs(r[k] - st.R) > 1e-12
        assert np.array_equal(sol.active[k][clear], (r[k] < st.R)[clear]), k
        compared += 1
    assert compared > 0.8 * m


def test_fixed_lateral_wall_activates_exactly_at_r_star():
    # Closed die 1:0:0. With only the x pair active (n = 2),
    # R^2 - R0^2 ~ (r - R0)((1+h) r^2 + (1+h) R0 r - 2 R0^2): R < R0 (elastic shrinkage) for
    # r* < r < R0 and R > R0 below r* = R0 (sqrt((1+h)(9+h)) - (1+h)) / (2(1+h)).
    # For h = 182.2/8333.33 = 0.021864: r* = 0.5 (sqrt(1.021864 * 9.021864) - 1.021864)/2.043728
    # = 0.4928337, close to R0 (1 - 2h/3) = 0.492712.
    h = H / KAPPA
    rstar = lateral_activation_distance(R0, h)
    assert rstar == pytest.approx(0.4928337, abs=1e-7)
    assert rstar == pytest.approx(R0 * (1 - 2 * h / 3), abs=R0 * h**2)
    d = np.array([[R0 - rstar * (1 + 1e-9), 0, 0], [R0 - rstar * (1 - 1e-9), 0, 0]])
    sol = wall_response(d, [True, True, True], R0, H, KAPPA)
    assert sol.active[0].tolist() == [True, False, False]
    assert sol.R[0] < R0 and sol.forces[0, 1] == 0.0
    assert sol.active[1].tolist() == [True, True, True]
    assert sol.R[1] > R0 and 0.0 < sol.forces[1, 1] < 1e-6
    # the x force is continuous across the switch (the new caps start with zero height)
    assert sol.forces[1, 0] == pytest.approx(sol.forces[0, 0], rel=1e-6)


def test_impingement_switches_at_r_i2_plus_r_j2_equal_R2():
    # 0.3^2 + 0.4^2 = 0.5^2: perpendicular patches touch for R >= 0.5.
    R = np.array([0.5 * (1 - 1e-9), 0.5 * (1 + 1e-9)])
    r = np.array([[0.3, 0.4, np.inf], [0.3, 0.4, np.inf]])
    assert impingement_free(r, R).tolist() == [True, False]
    # an inactive contact never impinges, even with a large nominal patch
    assert impingement_free(r, R, active=[[True, False, False]] * 2).all()
    # the two walls of one axis (opposite normals) never meet: n = 6 default normals
    r6 = np.array([[0.3, 0.3, np.inf, np.inf, np.inf, np.inf]])
    assert impingement_free(r6, np.array([0.6])).all()
    # general angle: normals 60 deg apart touch when alpha_i + alpha_j >= 60 deg, i.e. for
    # r_i = r_j = R cos(30 deg)
    nrm = [[1, 0, 0], [0.5, np.sqrt(3) / 2, 0]]
    c30 = np.cos(np.pi / 6)
    r2 = np.array([[c30 * (1 + 1e-9)] * 2, [c30 * (1 - 1e-9)] * 2])
    assert impingement_free(r2, np.ones(2), normals=nrm).tolist() == [True, False]


def test_model_validity_ends_at_impingement_along_triaxial_path():
    # Proportional 1:1:1: impingement when 2 r^2 <= R^2; checked against the returned R.
    s = np.linspace(0.0, 0.3, 3001)
    d = np.repeat(s[:, None] * R0, 3, 1)
    sol = wall_response(d, [True, True, True], R0, H, KAPPA)
    r = R0 * (1 - s)
    expected = np.isfinite(sol.R) & (2 * r**2 > sol.R**2)
    assert np.array_equal(sol.valid, expected)
    first_bad = s[np.argmin(sol.valid)]
    assert 0.18 < first_bad < 0.20  # r ~ 0.405, R ~ 0.573 = sqrt(2) r
    assert np.all(np.isnan(sol.forces[~sol.solved]))
    # unconfined uniaxial never impinges (only opposite contacts)
    uni = wall_response(d * [1, 0, 0], [True, False, False], R0, H, KAPPA)
    assert uni.valid.all()


def test_exact_condition_matches_eqs_5_and_6():
    # The exact root satisfies P (Eq. 5 without the stray pi) = kappa (1 - V/V0) (Eq. 6).
    rng = np.random.default_rng(5)
    r = rng.uniform(0.43, 0.5, (300, 3))
    for h in (0.021864, 0.2):
        R = truncated_sphere_radius(r, R0, h, consistency="exact", multiplicity=2)
        P = mean_pressure(R, r, h * KAPPA, multiplicity=2)
        V = truncated_sphere_volume(R, r, multiplicity=2)
        assert P == pytest.approx(KAPPA * (1 - V / V0), rel=1e-9)


def test_exact_and_first_order_differ_at_order_h_squared():
    # x(1-x) = eps has x = 1 - eps - eps^2 - 2 eps^3 ..., so g_exact = g_first + eps^2 + O(eps^3)
    # and R_exact - R_first = -eps^2 / g'(R) (1 + O(eps)), g' = (dV/dR)/V0 + d eps/dR with
    # dV/dR = 4 pi R^2 - sum 2 pi R (R - r_i) (free surface) and d eps/dR = h R sum r_i/(2 R0^3).
    r = np.array([[0.45, 0.45, 0.45], [0.45, 0.48, np.inf], [0.46, 0.47, 0.49]])
    mult = 2
    for h in (0.02, 0.01):
        R1 = truncated_sphere_radius(r, R0, h, multiplicity=mult)
        dR = consistency_difference(r, R0, h, multiplicity=mult)
        act = r < R1[:, None]
        rs = np.where(act, r, 0.0)
        eps = consistency_epsilon(R1, r, R0, h, act, mult)
        dV = 4 * np.pi * R1**2 - mult * np.sum(
            np.where(act, 2 * np.pi * R1[:, None] * (R1[:, None] - rs), 0), -1
        )
        deps = h * R1 * mult * rs.sum(-1) / (2 * R0**3)
        assert np.all(dR < 0)
        assert dR == pytest.approx(-(eps**2) / (dV / V0 + deps), rel=0.05)
    ratio = consistency_difference(r, R0, 0.02, multiplicity=2) / consistency_difference(
        r, R0, 0.01, multiplicity=2
    )
    assert ratio == pytest.approx(4.0, rel=0.05)


def test_forces_follow_hardness_times_patch_area():
    # Triaxial r = 0.45 (strain 0.1): F_i = H pi (R^2 - r^2) on all six contacts.
    sol = wall_response(np.full(3, 0.05), [True] * 3, R0, H, KAPPA)
    assert sol.forces == pytest.approx(H * np.pi * (sol.R**2 - 0.45**2))
    assert sol.R > R0  # material displaced into the free space bulges the sphere
    per_contact = solve_contacts(np.full(6, 0.45), R0, H, KAPPA)
    assert per_contact.R == pytest.approx(sol.R, rel=1e-14)


def test_strain_dependent_variant():
    # H(delta) = H_inf (a exp(-b delta/R0) + 1): at delta = 0 it is 2.75 H_inf (defaults),
    # at delta = 0.1 = R0/5: H_inf (1.75 e^-0.88 + 1) = 1.72586 H_inf.
    assert strain_dependent_hardness(R0, R0, 100.0) == pytest.approx(275.0)
    assert strain_dependent_hardness(0.4, R0, 100.0) == pytest.approx(
        100 * (1.75 * np.exp(-0.88) + 1)
    )
    d = np.array([[0.04, 0.02, 0.0], [0.05, 0.05, 0.05]])
    # a = 0 reduces exactly to the constant model
    const = wall_response(d, [True] * 3, R0, 150.0, KAPPA)
    var0 = wall_response(d, [True] * 3, R0, StrainDependentHardness(150.0, a=0.0), KAPPA)
    assert np.array_equal(const.R, var0.R) and np.array_equal(const.forces, var0.forces)
    # a != 0: consistency uses sum H_i S_i r_i and F_i = H_i pi (R^2 - r_i^2)
    law = StrainDependentHardness(80.0)
    sol = wall_response(d, [True] * 3, R0, law, KAPPA)
    r = R0 - d
    Hi = law(r, R0)
    act = sol.active
    V = truncated_sphere_volume(sol.R, r, act, 2)
    eps = consistency_epsilon(sol.R, r, R0, Hi / KAPPA, act, 2)
    assert V / V0 == pytest.approx(1 - eps, abs=1e-13)
    assert sol.forces == pytest.approx(np.where(act, Hi * np.pi * (sol.R[:, None] ** 2 - r**2), 0))


def test_out_of_range_states_do_not_raise():
    # Triaxial strain 0.3 (r = 0.35): 8 r^3 = 0.343 < V0 = 0.524, the particle no longer fits a
    # truncated sphere without impingement; the first-order cubic has B/A^3 > 2 -> nan.
    sol = wall_response(np.full(3, 0.15), [True] * 3, R0, H, KAPPA)
    assert np.isnan(sol.R) and not sol.valid
    with pytest.raises(ValueError):
        truncated_sphere_radius(np.full(3, 0.4), R0, 0.02, consistency="second_order")


def test_cavity_model_coalescence_forces():
    # Uniaxial, strain 0.1 -> r = 0.5 (1 - 0.1) = 0.45 = c:
    #   F = 2 pi 100 0.45^2 / 3 = 2 pi 100 0.2025 / 3 = 42.41 N  (paper: ~42 N)
    assert coalescence_force(0.45, 100.0) == pytest.approx(42.4115, abs=1e-4)
    assert round(float(coalescence_force(0.45, 100.0))) == 42
    # Triaxial, strain 0.05 -> r = 0.475, c = r/sqrt(2), c^2 = 0.1128125:
    #   F = 2 pi 100 0.1128125 / 3 = 23.63 N  (paper: ~24 N)
    assert coalescence_force(0.475, 100.0, "triaxial") == pytest.approx(23.6274, abs=1e-4)
    assert round(float(coalescence_force(0.475, 100.0, "triaxial"))) == 24
    assert cavity_model_force(0.1, 200.0) == pytest.approx(2 * np.pi * 200 * 0.01 / 3)
    with pytest.raises(ValueError):
        coalescence_force(0.45, 100.0, "biaxial")


def test_elastic_asymptote():
    # r = 0.35: 4 r^2 = 0.49, 8 r^3 = 0.343, V0 = 0.5235988 -> 1 - 0.343/0.5235988 = 0.344920
    #   F = 0.49 * 8333.33 * 0.344920 = 1408.42 N
    assert elastic_asymptote_force(0.35, KAPPA, R0) == pytest.approx(1408.42, abs=0.01)
    # zero where the cube (2r)^3 equals the particle volume:
    #   r = (V0/8)^(1/3) = 0.065450^(1/3) = 0.402998
    r0 = (V0 / 8) ** (1 / 3)
    assert r0 == pytest.approx(0.402998, abs=1e-6)
    assert elastic_asymptote_force(r0, KAPPA, R0) == pytest.approx(0.0, abs=1e-9)


def test_private_solver_handles_batches_with_mixed_contact_counts():
    # one batch with n = 0, 2, 4, 6 active contacts must match the states solved one by one
    r = np.array([[R0, R0, R0], [0.45, np.inf, np.inf], [0.45, 0.47, np.inf], [0.45, 0.47, 0.49]])
    batch = truncated_sphere_radius(r, R0, 0.03, multiplicity=2)
    single = [truncated_sphere_radius(x, R0, 0.03, multiplicity=2) for x in r]
    assert batch == pytest.approx(np.array(single), rel=1e-15)
    assert ts.CONSISTENCY_MODES == ("first_order", "exact")


def proportional_path(rates, s_max, n):
    return np.linspace(0.0, s_max, n)[:, None] * R0 * np.asarray(rates, float) / max(rates)


def test_model_limit_extrapolates_beyond_the_data():
    # 1:1:1, first order, derived by hand (test_fit_independent.triaxial_impingement_strain):
    # R = sqrt(2) r in the cubic -8 R^3 + (18 + 6 h) r R^2 - 6 (1 + h) r^3 - 4 R0^3 = 0 gives
    # r = R0 (7.5 + 1.5 h - 4 sqrt 2)^(-1/3); model_limit locates it to ~1e-12 of a step.
    h = H / KAPPA
    s_hand = 1.0 - (7.5 + 1.5 * h - 4 * np.sqrt(2)) ** (-1.0 / 3.0)
    short = proportional_path((1, 1, 1), 0.05, 11)
    inside = model_limit(short, [True] * 3, R0, H, KAPPA, extrapolate=False)
    assert inside["strain"] is None
    ext = model_limit(short, [True] * 3, R0, H, KAPPA)
    full = model_limit(proportional_path((1, 1, 1), 0.3, 61), [True] * 3, R0, H, KAPPA)
    assert ext["extrapolated"] and not full["extrapolated"]
    assert ext["strain"] == pytest.approx(s_hand, abs=1e-9)
    assert full["strain"] == pytest.approx(s_hand, abs=1e-9)
    assert ext["reason"] == full["reason"] == "impingement"


def test_model_limit_says_extrapolated_only_for_a_limit_on_the_continuation():
    # unconfined uniaxial (one wall pair) never impinges: the continuation to 0.999 finds no
    # limit, so no reported value is extrapolated
    walls = [True, False, False]
    uni = model_limit(proportional_path((1, 0, 0), 0.3, 61), walls, R0, H, KAPPA)
    assert uni["strain"] is None and uni["extrapolated"] is False
    assert uni["searched_to_strain"] == pytest.approx(0.999)
    # a run that never moved has no direction to continue in
    still = model_limit(np.zeros((3, 3)), [True] * 3, R0, H, KAPPA)
    assert still["strain"] is None and still["extrapolated"] is False
    assert still["searched_to_strain"] == 0.0
    # without extrapolation the search ends with the data
    short = proportional_path((1, 1, 1), 0.05, 11)
    inside = model_limit(short, [True] * 3, R0, H, KAPPA, extrapolate=False)
    assert inside["extrapolated"] is False and inside["searched_to_strain"] == pytest.approx(0.05)


def test_engineering_strain_is_the_largest_closure_of_existing_walls():
    # d = (0.1, 0.2, 0.3) mm on R0 = 0.5: 0.6 with all walls, 0.4 without the z pair
    d = np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]])
    assert engineering_strain(d, [True] * 3, R0).tolist() == pytest.approx([0.6, 0.0])
    assert engineering_strain(d, [True, True, False], R0).tolist() == pytest.approx([0.4, 0.0])
