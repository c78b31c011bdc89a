"""The geometry-dependent hardness (analysis/geometric_hardness.py).

The model state with per-contact H_i is checked against the independent implementation's
geometry (numerical volume and clipped contact areas, independent_model.py): at the
returned R the first-order volume consistency V/V0 = 1 - sum_i H_i S_i r_i / (3 kappa V0)
(two contacts per axis) must hold and every force must be H_i S_i. The fit must recover
known parameters from curves of a known law (all six, the odd-contact amplitude b among
them), with q = c = x0 = b = 0 the law is the paper's, and the odd-contact factor must be
exp(b g) with g worked out by hand for the states of the loadings.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from independent_model import body_volume, contact_area
from sphere_triax.analysis.geometric_hardness import (
    GeometricHardness,
    fit_geometric_hardness,
    geometric_response,
    odd_contact,
)
from sphere_triax.analysis.hardness_fit import Run, fit_hardness
from sphere_triax.analysis.truncated_sphere import bulk_modulus, wall_response

R0 = 0.5
KAPPA = float(bulk_modulus(1.0e4, 0.3))
LAW = GeometricHardness(H0=140.0, q=0.4, c=0.02, m=4.0, x0=0.15, b=8.0)
LOADINGS = ((1.0, 1.0, 1.0), (1.0, 1.0, 0.5), (1.0, 0.5, 0.5), (1.0, 1.0, 0.25))


def _path(rates, strains):
    return np.outer(strains, np.asarray(rates) / max(rates)) * R0


@pytest.mark.parametrize("rates", LOADINGS)
def test_state_satisfies_consistency_with_independent_geometry(rates):
    d = _path(rates, [0.05, 0.1, 0.15])
    sol = geometric_response(d, [True] * 3, R0, LAW, KAPPA)
    assert np.all(sol.valid)
    V0 = 4.0 * math.pi * R0**3 / 3.0
    for k in range(len(d)):
        R, r = float(sol.R[k]), list(R0 - d[k])
        S = np.array([contact_area(R, r, i) for i in range(3)])
        H = LAW(np.asarray(r)[None, :], np.array([R]))[0]
        eps = 2.0 * np.sum(H * S * np.asarray(r)) / (3.0 * KAPPA * V0)
        assert body_volume(R, r) / V0 == pytest.approx(1.0 - eps, rel=1e-9)
        assert sol.forces[k] == pytest.approx(H * S, rel=1e-9)
        assert H[0] != pytest.approx(H[2], rel=1e-3) or rates == (1.0, 1.0, 1.0)


def test_no_size_and_no_overlap_is_the_constant_law():
    d = _path((1.0, 1.0, 0.5), np.linspace(0.01, 0.15, 8))
    neutral = GeometricHardness(180.0, 0, 0, 2, 0, 0)
    assert neutral == GeometricHardness(180.0)  # the defaults are the neutral parameters
    geometric = geometric_response(d, [True] * 3, R0, neutral, KAPPA)
    constant = wall_response(d, [True] * 3, R0, 180.0, KAPPA)
    assert np.allclose(geometric.forces, constant.forces, rtol=1e-12, atol=0.0)


def test_fit_recovers_the_law_that_made_the_curves():
    strains = np.arange(1, 11) * 0.02
    runs = []
    for rates in LOADINGS:
        d = _path(rates, strains)
        F = geometric_response(d, [True] * 3, R0, LAW, KAPPA).forces
        ok = np.isfinite(F).all(axis=1)
        runs.append(Run(d[ok], F[ok], np.ones(3, bool), ":".join(map(str, rates))))
    constant = fit_hardness(runs, R0, KAPPA, n_bootstrap=0)
    fit = fit_geometric_hardness(runs, R0, KAPPA, constant)
    assert constant.rms > 0.5  # the constant law cannot follow these curves
    assert fit.rms < 1e-6 * constant.rms
    got = fit.law
    assert (got.H0, got.q, got.c, got.m, got.x0, got.b) == pytest.approx(
        (LAW.H0, LAW.q, LAW.c, LAW.m, LAW.x0, LAW.b), rel=1e-4
    )


def test_odd_contact_factor_moves_force_to_the_odd_wall():
    """Along 1:1:0.25 the slow z contact is the odd one: b > 0 raises its force and lowers
    the two fast walls' (against the same law with b = 0), by more than 1 % somewhere."""
    d = _path((1.0, 1.0, 0.25), np.arange(1, 11) * 0.02)
    with_b = geometric_response(d, [True] * 3, R0, LAW, KAPPA).forces
    without = geometric_response(
        d, [True] * 3, R0, GeometricHardness(LAW.H0, LAW.q, LAW.c, LAW.m, LAW.x0), KAPPA
    ).forces
    ok = np.isfinite(with_b).all(axis=1)
    rel = with_b[ok] / without[ok] - 1.0
    assert np.max(np.abs(rel)) > 0.01
    assert np.all(rel[:, 2] > 0.0) and np.all(rel[:, :2] < 0.0)  # odd z harder, pair softer


def test_ratio_is_undefined_when_the_constant_law_fits_exactly():
    """A constant-H RMS of 0 (curves made by the constant law, as test_sweep's synthetic
    ones): the ratio is NaN, not a division error, and the report prints n/a."""
    from sphere_triax.analysis.geometric_hardness import GeometricFit

    exact = GeometricFit(GeometricHardness(180.0), rms=0.0, rms_constant=0.0, n_points=10)
    assert np.isnan(exact.rms_ratio)
    usual = GeometricFit(GeometricHardness(180.0), rms=1.0, rms_constant=4.0, n_points=10)
    assert usual.rms_ratio == 0.25


def test_onset_factor_softens_only_small_contacts():
    """tanh(a / (x0 R)): a contact far below x0 R is softer in proportion to its size, one
    far above is not touched (against the same law without the factor)."""
    r = np.array([[0.4999, 0.3, 0.45]])  # a/R ~ 0.02, 0.8, 0.44 at R = 0.5
    R = np.array([0.5])
    with_onset = GeometricHardness(180.0, 0.2, 0.01, 3.0, x0=0.15)(r, R)[0]
    without = GeometricHardness(180.0, 0.2, 0.01, 3.0)(r, R)[0]
    a = np.sqrt(0.25 - r[0] ** 2) / 0.5
    assert with_onset / without == pytest.approx(np.tanh(a / 0.15), rel=1e-12)
    assert with_onset[0] / without[0] < 0.15 and with_onset[1] / without[1] > 0.999


@pytest.mark.parametrize(
    ("x", "g"),
    [
        ((0.5, 0.5, 0.5), (0.0, 0.0, 0.0)),  # 1:1:1: no odd contact
        # axisymmetric, odd one larger by delta = 0.3: +2 delta^2/9, -delta^2/9, -delta^2/9
        ((0.6, 0.3, 0.3), (0.02, -0.01, -0.01)),
        # axisymmetric, odd one smaller by delta = 0.3 (1:1:0.25-like): the same numbers
        ((0.6, 0.6, 0.3), (-0.01, -0.01, 0.02)),
        # three different sizes: u = (0.2, 0, -0.2), mean u^2 = 0.08/3
        ((0.6, 0.4, 0.2), (0.04 - 0.08 / 3, -0.08 / 3, 0.04 - 0.08 / 3)),
        ((1.0, 0.0, 0.0), (2 / 9, -1 / 9, -1 / 9)),  # a single wall pair
    ],
)
def test_odd_contact_measure_by_hand(x, g):
    assert odd_contact(np.array(x)) == pytest.approx(g, abs=1e-14)


def test_odd_contact_factor_is_exp_b_g():
    """H with b against H with b = 0 (the other factors alike) on states of the four
    loadings: the ratio is exp(b g) with g from a_i/R by hand; 1 for 1:1:1."""
    R = np.array([0.5])
    for r in ([0.45, 0.45, 0.45], [0.40, 0.46, 0.46], [0.42, 0.42, 0.48], [0.40, 0.44, 0.47]):
        r = np.array([r])
        with_b = LAW(r, R)[0]
        without = GeometricHardness(LAW.H0, LAW.q, LAW.c, LAW.m, LAW.x0)(r, R)[0]
        x = np.sqrt(0.25 - r[0] ** 2) / 0.5
        u = x - x.mean()
        g = u**2 - np.mean(u**2)
        assert with_b / without == pytest.approx(np.exp(LAW.b * g), rel=1e-12)
        assert np.prod(with_b / without) == pytest.approx(1.0, rel=1e-12)  # g sums to 0
    same = np.array([[0.45, 0.45, 0.45]])
    assert LAW(same, R)[0] == pytest.approx(
        GeometricHardness(LAW.H0, LAW.q, LAW.c, LAW.m, LAW.x0)(same, R)[0], rel=1e-15
    )
