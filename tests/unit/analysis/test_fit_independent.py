"""The model and its fit against data the package did not make. Units: mm, N, MPa.

Two independent sources of truth:

* closed forms derived by hand below (one wall pair, two wall pairs, the 1:1:1 impingement
  strain), from Eqs. (1)-(3) and the consistency condition with P = H/(3V) sum S_i r_i;
* ``independent_model``: the particle as ball(R) inside the box of the walls, volume and
  contact areas integrated numerically, R by brentq (no code or formula shared with
  ``sphere_triax.analysis``).

Synthetic FEM-like curves made by the reference at a known H are fitted by the package; the
fit must recover H and the curve.  The same checks run against the paper's literal Eq. (5)
(an extra pi in P, i.e. 3 + pi H/kappa and 1 + pi H/kappa in Eqs. 10-11), implemented here by
monkeypatching, and must fail: fitted to these curves that mutant is 7.4 % off in H and up to
13 % (triaxial) to 39 % (closed die) off in the forces above 1 N.

Notation: h = H/kappa, r_i = R0 - d_i, V0 = 4 pi R0^3 / 3, "pair" = the two walls of an axis
(two contacts, both at r_i).
"""

import math

import numpy as np
import pytest

import independent_model as ref
from sphere_triax.analysis import truncated_sphere as ts
from sphere_triax.analysis.hardness_fit import Run, fit_hardness, predict_forces

R0 = 0.5
KAPPA = 10000.0 / (3 * (1 - 2 * 0.3))  # E = 10 GPa, nu = 0.3: 8333.33 MPa
H_TRUE = 182.2  # MPa, Table 1 (sy 100, nu 0.3)
V0 = 4 * math.pi * R0**3 / 3
STRAINS = np.linspace(0.0, 0.3, 61)
LOADINGS = (  # (walls, rates, name): the Table 1 loadings, closed die, one and two pairs
    ((1, 1, 1), (1.0, 1.0, 1.0), "1:1:1"),
    ((1, 1, 1), (1.0, 1.0, 0.5), "1:1:0.5"),
    ((1, 1, 1), (1.0, 0.5, 0.5), "1:0.5:0.5"),
    ((1, 1, 1), (1.0, 1.0, 0.25), "1:1:0.25"),
    ((1, 1, 1), (1.0, 0.0, 0.0), "closed die 1:0:0"),
    ((1, 0, 0), (1.0, 0.0, 0.0), "one pair (uniaxial)"),
    ((1, 1, 0), (1.0, 0.5, 0.0), "two pairs 1:0.5 (z free)"),
)

# Tolerances.  The reference's volume and areas are exact to round-off (4e-15 relative,
# test_reference_geometry_is_exact) and its R is bracketed to 1e-15 mm, so its forces carry
# |dF| < 1e-11 N (measured max 1.6e-12 N against the package over these curves).  A
# least-squares H is a force-weighted mean of F_ref / F_model per unit H, so it inherits a
# relative error <= max|dF| / (typical fitted F ~ 10 N) ~ 1e-12, plus the optimiser's
# termination (xtol = ftol = 1e-12).  REL_H = 1e-8 keeps four orders of margin.  The model curve
# at the fitted H then moves by dF/F = (dH/H)(1 + 2 R H (dR/dH) / (R^2 - r^2)) <= 3 dH/H
# (R^2 - r^2 >= 0.0025 mm^2 at the first step, dR/dH ~ R0 h / (3 H)): REL_F = 1e-7, with
# ABS_F = 1e-9 N for contacts just joining (F -> 0, where round-off decides r_i < R).
REL_H = 1e-8
REL_F = 1e-7
ABS_F = 1e-9


def path(rates, strains=STRAINS):
    return strains[:, None] * R0 * np.asarray(rates, float) / max(rates)


def reference_runs(H=H_TRUE, consistency="first_order", kappa=KAPPA, loadings=LOADINGS):
    """Reference curves; like an FEM run that stops, each ends where the reference loses its
    root (the box of the walls too small for V0 (1 - eps): 1:1:1 beyond strain ~0.19)."""
    runs = []
    for walls, rates, name in loadings:
        d = path(rates)
        _, F, _ = ref.curves(d, walls, R0, H, kappa, consistency)
        keep = np.logical_and.accumulate(np.all(np.isfinite(F), axis=1))
        runs.append(Run(d[keep], F[keep], np.asarray(walls, bool), name))
    return runs


_CACHE: dict = {}


def cached_reference_runs(consistency):
    if consistency not in _CACHE:
        _CACHE[consistency] = reference_runs(consistency=consistency)
    return _CACHE[consistency]


@pytest.fixture
def literal_pi(monkeypatch):
    """The paper's literal Eq. (5), P = pi H/(3V) sum S_i r_i: every H/kappa in the volume
    consistency (Eqs. 7-11) is multiplied by pi; the forces F_i = H S_i are unchanged."""
    exact_R = ts.truncated_sphere_radius

    def mutant(r, R0_, H_over_kappa, *args, **kw):
        return exact_R(r, R0_, np.pi * np.asarray(H_over_kappa, float), *args, **kw)

    monkeypatch.setattr(ts, "truncated_sphere_radius", mutant)


# ------------------------------------------------------------------- the reference itself
def test_reference_geometry_is_exact():
    # whole ball: 4/3 pi R^3
    R = 0.57
    assert ref.body_volume(R, [math.inf] * 3) == pytest.approx(4 / 3 * math.pi * R**3, rel=1e-13)
    # one pair at r: the ball minus two caps of height R - r.  By slices, V = 2 int_0^r
    # pi (R^2 - z^2) dz = 2 pi (R^2 r - r^3/3)
    r = 0.45
    assert ref.body_volume(R, [r, math.inf, math.inf]) == pytest.approx(
        2 * math.pi * (R**2 * r - r**3 / 3), rel=1e-13
    )
    # a box inside the ball (R beyond the corner): V = 8 rx ry rz, each face 4 r_j r_k
    box = [0.3, 0.35, 0.4]
    assert ref.body_volume(0.7, box) == pytest.approx(8 * 0.3 * 0.35 * 0.4, rel=1e-13)
    assert ref.contact_area(0.7, box, 0) == pytest.approx(4 * 0.35 * 0.4, rel=1e-13)
    # three pairs before impingement (r_i^2 + r_j^2 > R^2): ball minus six caps, each by
    # slices int_r^R pi (R^2 - z^2) dz = pi (2 R^3 - 3 R^2 r + r^3) / 3, faces pi (R^2 - r^2)
    rs = [0.42, 0.45, 0.49]
    caps = sum(math.pi * (2 * R**3 - 3 * R**2 * x + x**3) / 3 for x in rs)
    assert ref.body_volume(R, rs) == pytest.approx(4 / 3 * math.pi * R**3 - 2 * caps, rel=1e-13)
    for i, x in enumerate(rs):
        assert ref.contact_area(R, rs, i) == pytest.approx(math.pi * (R**2 - x**2), rel=1e-13)


def test_volume_derivative_is_the_contact_area_without_pi():
    # The pi correction of Eq. (5): moving both walls of pair x out by dr adds 2 S_x dr of
    # volume (dV/dr_i = S_i per contact, S_i = pi (R^2 - r_i^2)), so P dV = sum F_i dr_i gives
    # P = H/(3V) sum S_i r_i, not pi H/(3V) sum S_i r_i.  Central difference, step 1e-5 mm:
    # truncation ~ step^2 V''' ~ 1e-10, round-off 1e-15 / 1e-5 = 1e-10 relative.
    R, rs, step = 0.57, [0.42, 0.45, 0.49], 1e-5
    for i in range(3):
        up, dn = list(rs), list(rs)
        up[i] += step
        dn[i] -= step
        dV = (ref.body_volume(R, up) - ref.body_volume(R, dn)) / (2 * step)
        assert dV == pytest.approx(2 * ref.contact_area(R, rs, i), rel=1e-8)
        assert dV == pytest.approx(2 * math.pi * (R**2 - rs[i] ** 2), rel=1e-8)


# ------------------------------------------------------------------------- closed forms
def one_pair_radius(r, h, consistency="first_order"):
    """One wall pair at r (z and y free), derived by hand.

    Slices: V = 2 pi (R^2 r - r^3/3); two faces S = pi (R^2 - r^2) at distance r, so
    eps = sum H S_i r_i / (3 kappa V0) = h 2 pi (R^2 - r^2) r / (3 V0).  With u = R^2 and
    x = V/V0 = (3 u r - r^3) / (2 R0^3), eps = h (u - r^2) r / (2 R0^3) = (h/3) x - h r^3/(3 R0^3).

    First order, x = 1 - eps:  (1 + h/3) x = 1 + h r^3/(3 R0^3)
        => u = (2 R0^3 x + r^3) / (3 r) = (2 R0^3 + (1 + h) r^3) / ((3 + h) r).
    Exact, x (1 - x) = eps:  x^2 - (1 - h/3) x - h r^3/(3 R0^3) = 0, physical root
        x = [(1 - h/3) + sqrt((1 - h/3)^2 + 4 h r^3 / (3 R0^3))] / 2  (x -> 1 as h -> 0).
    """
    if consistency == "first_order":
        u = (2 * R0**3 + (1 + h) * r**3) / ((3 + h) * r)
    else:
        q = 1 - h / 3
        x = 0.5 * (q + np.sqrt(q**2 + 4 * h * r**3 / (3 * R0**3)))
        u = (2 * R0**3 * x + r**3) / (3 * r)
    return np.sqrt(u)


def two_pair_radius(rx, ry, h):
    """Wall pairs x and y (z free), first order, derived by hand.

    V = 4/3 pi R^3 - 2 cap(rx) - 2 cap(ry), cap(r) = pi (2 R^3 - 3 R^2 r + r^3)/3, so
    V/V0 = [-4 R^3 + 6 R^2 (rx + ry) - 2 (rx^3 + ry^3)] / (4 R0^3) and
    eps = h [2 (R^2 - rx^2) rx + 2 (R^2 - ry^2) ry] / (4 R0^3).  x = 1 - eps gives

        4 R^3 - 2 (3 + h)(rx + ry) R^2 + 2 (1 + h)(rx^3 + ry^3) + 4 R0^3 = 0

    (R = R0 at rx = ry = R0: 4 - 4 (3 + h) + 4 (1 + h) + 4 = 0).  The cubic is -4 V0-scaled
    g(R) and g increases with R on the physical branch, so the root is the smallest positive
    one (f(0) > 0, f falls to its minimum at R = (3 + h)(rx + ry)/3 > R).
    """
    roots = np.roots(
        [4.0, -2 * (3 + h) * (rx + ry), 0.0, 2 * (1 + h) * (rx**3 + ry**3) + 4 * R0**3]
    )
    real = roots[np.abs(roots.imag) < 1e-12].real
    return float(np.min(real[real > 0]))


def triaxial_impingement_strain(h):
    """1:1:1, six contacts at r, first order, derived by hand.

    V/V0 = (-8 R^3 + 18 R^2 r - 6 r^3)/(4 R0^3) and eps = 6 h (R^2 - r^2) r / (4 R0^3);
    x = 1 - eps gives -8 R^3 + (18 + 6 h) r R^2 - 6 (1 + h) r^3 - 4 R0^3 = 0.  Perpendicular
    patches touch when r^2 + r^2 = R^2; inserting R = sqrt(2) r:
    r^3 (30 + 6 h - 16 sqrt 2) = 4 R0^3, so r = R0 (7.5 + 1.5 h - 4 sqrt 2)^(-1/3) and the
    strain is 1 - r/R0 (0.18917 for h = 0.021864).
    """
    return 1.0 - (7.5 + 1.5 * h - 4 * math.sqrt(2)) ** (-1.0 / 3.0)


@pytest.mark.parametrize("consistency", ["first_order", "exact"])
def test_one_pair_closed_form(consistency):
    h = H_TRUE / KAPPA
    d = path((1.0, 0.0, 0.0))[1:]
    r = R0 - d[:, 0]
    R_hand = one_pair_radius(r, h, consistency)
    sol = ts.wall_response(d, [1, 0, 0], R0, H_TRUE, KAPPA, consistency=consistency)
    # Newton to 1e-13 R0 (exact) / closed form (first order) against the hand formula
    assert sol.R == pytest.approx(R_hand, rel=1e-12)
    assert sol.forces[:, 0] == pytest.approx(H_TRUE * np.pi * (R_hand**2 - r**2), rel=1e-9)
    assert np.all(sol.forces[:, 1:] == 0.0) and sol.valid.all()
    # the reference agrees with the hand formula as well (it never saw it)
    R_ref, F_ref, imp = ref.curves(d[::10], [1, 0, 0], R0, H_TRUE, KAPPA, consistency)
    assert R_ref == pytest.approx(R_hand[::10], rel=1e-13) and not imp.any()


def test_two_pair_closed_form():
    h = H_TRUE / KAPPA
    rng = np.random.default_rng(22)
    d = rng.uniform(0.0, 0.12 * R0, (60, 2))
    for dx, dy in d:
        rx, ry = R0 - dx, R0 - dy
        R_hand = two_pair_radius(rx, ry, h)
        sol = ts.wall_response([dx, dy, 0.0], [1, 1, 0], R0, H_TRUE, KAPPA)
        assert rx**2 + ry**2 > R_hand**2  # the range before impingement
        assert sol.R == pytest.approx(R_hand, rel=1e-11)
        assert sol.forces[:2] == pytest.approx(
            H_TRUE * np.pi * (R_hand**2 - np.array([rx, ry]) ** 2), rel=1e-10
        )


def test_triaxial_impingement_closed_form():
    h = H_TRUE / KAPPA
    s_hand = triaxial_impingement_strain(h)
    assert s_hand == pytest.approx(0.18917, abs=1e-5)
    s_ref = ref.impingement_strain((1, 1, 1), (1, 1, 1), R0, H_TRUE, KAPPA, s_hi=0.3)
    assert s_ref == pytest.approx(s_hand, abs=1e-11)
    # the package's validity switches exactly there (steps of 1e-9 on either side)
    d = np.array([[s_hand - 1e-9] * 3, [s_hand + 1e-9] * 3]) * R0
    assert ts.wall_response(d, [1, 1, 1], R0, H_TRUE, KAPPA).valid.tolist() == [True, False]


def test_literal_pi_mutant_is_the_claimed_model(literal_pi):
    # With the mutant the one-pair radius is the hand formula with h -> pi h, i.e.
    # 3 + pi H/kappa and 1 + pi H/kappa (literal Eqs. 5 and 7-11): the mutant is what we say.
    h = H_TRUE / KAPPA
    d = path((1.0, 0.0, 0.0))[1:]
    sol = ts.wall_response(d, [1, 0, 0], R0, H_TRUE, KAPPA)
    assert sol.R == pytest.approx(one_pair_radius(R0 - d[:, 0], np.pi * h), rel=1e-12)
    assert sol.R != pytest.approx(one_pair_radius(R0 - d[:, 0], h), rel=1e-3)


# ------------------------------------------------------------- fits to reference curves
def fit_deviation(runs, consistency):
    """Fit H to the runs; return (|H_fit/H - 1|, max excess of |F_fit - F_ref| over the
    curve tolerance REL_F F + ABS_F at the fitted points (<= 1 passes), the fit)."""
    fit = fit_hardness(runs, R0, KAPPA, consistency=consistency, n_bootstrap=0)
    excess = 0.0
    for run, mask in zip(runs, fit.masks, strict=True):
        F = predict_forces(run, R0, KAPPA, fit.H, consistency).forces[mask]
        tol = REL_F * np.abs(run.F[mask]) + ABS_F
        excess = max(excess, float(np.max(np.abs(F - run.F[mask]) / tol, initial=0.0)))
    return abs(fit.H / H_TRUE - 1.0), excess, fit


@pytest.mark.parametrize("consistency", ["first_order", "exact"])
def test_fit_recovers_hardness_and_curves_from_reference(consistency):
    runs = cached_reference_runs(consistency)
    dH, excess, fit = fit_deviation(runs, consistency)
    assert dH < REL_H, dH
    assert excess <= 1.0, excess
    assert fit.points_converged and fit.rms < 1e-6
    assert np.all(fit.n_points_per_run > 0)
    if consistency == "first_order":
        # 1:1:1 points: every wall at every step with 0 < s < the hand-derived impingement
        s_imp = triaxial_impingement_strain(H_TRUE / KAPPA)
        s = STRAINS[: fit.masks[0].shape[0]]
        expected = np.repeat((s < s_imp)[:, None], 3, axis=1)
        # step 0 (r = R0) carries F = 0 up to the reference's round-off (~1e-13 N): a point or
        # not depending on the last bit
        assert np.array_equal(fit.masks[0][1:], expected[1:])
        assert s[-1] > s_imp  # the curve reaches past the impingement


@pytest.mark.parametrize("consistency", ["first_order", "exact"])
def test_literal_pi_model_fails_the_reference_fit(consistency, literal_pi):
    # Mutation test: the same check as above against the literal-pi model.  Measured: H off by
    # 7.4 % (first order) / 7.9 % (exact), i.e. 7e6 x REL_H; forces 1e7 x the curve tolerance.
    runs = cached_reference_runs(consistency)
    dH, excess, _ = fit_deviation(runs, consistency)
    assert dH > 1e3 * REL_H, dH
    assert dH > 0.03  # a model that is ~3 % wrong in H
    assert excess > 1e3, excess


def noisy(runs, level, seed):
    rng = np.random.default_rng(seed)
    return [
        Run(r.d, r.F * (1 + level * rng.standard_normal(r.F.shape)), r.walls, r.name) for r in runs
    ]


def noise_sd(fit, clean_runs):
    """sd of the least-squares H under multiplicative noise sigma_i = 0.01 F_i.

    F_i ~ H g_i (R depends on H only at O(H/kappa)), so H_hat = sum g_i F_i / sum g_i^2 and
    var(H_hat) = sum g_i^2 (0.01 F_i)^2 / (sum g_i^2)^2 = (0.01 H)^2 sum F^4 / (sum F^2)^2.
    """
    F = np.concatenate([r.F[m] for r, m in zip(clean_runs, fit.masks, strict=True)])
    return 0.01 * H_TRUE * np.sqrt(np.sum(F**4)) / np.sum(F**2)


def noisy_reference_runs():
    return noisy(cached_reference_runs("first_order"), 0.01, seed=11)


def test_fit_of_noisy_reference_curves():
    # FEM-like: the reference curves with 1 % multiplicative noise (fixed seed); the fit must
    # land within 3 sd of H.
    fit = fit_hardness(noisy_reference_runs(), R0, KAPPA, n_bootstrap=0)
    assert abs(fit.H - H_TRUE) < 3 * noise_sd(fit, cached_reference_runs("first_order"))


def test_literal_pi_model_fails_the_noisy_reference_fit(literal_pi):
    # The literal-pi model on the same noisy curves: measured 13.5 MPa off, 135 sd (sd 0.10 MPa);
    # the package's own fit is 0.018 MPa (0.17 sd) off.
    fit = fit_hardness(noisy_reference_runs(), R0, KAPPA, n_bootstrap=0)
    sd = noise_sd(fit, cached_reference_runs("first_order"))
    assert abs(fit.H - H_TRUE) > 10 * sd, (fit.H, sd)
