"""The geometry-dependent hardness (analysis/geometric_hardness.py).

The model state with per-contact H_i is checked against the independent implementation's
geometry (numerical volume and clipped contact areas, independent_model.py): at the
returned R the first-order volume consistency V/V0 = 1 - sum_i H_i S_i r_i / (3 kappa V0)
(two contacts per axis) must hold and every force must be H_i S_i. The fit must recover
known parameters from curves of a known law, and with q = c = 0 the law is the paper's.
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
)
from sphere_triax.analysis.hardness_fit import Run, fit_hardness
from sphere_triax.analysis.truncated_sphere import bulk_modulus, wall_response

R0 = 0.5
KAPPA = float(bulk_modulus(1.0e4, 0.3))
LAW = GeometricHardness(H0=140.0, q=0.4, c=0.02, m=4.0, x0=0.15)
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
    geometric = geometric_response(d, [True] * 3, R0, GeometricHardness(180.0, 0, 0, 2, 0), KAPPA)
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
    assert (got.H0, got.q, got.c, got.m, got.x0) == pytest.approx(
        (LAW.H0, LAW.q, LAW.c, LAW.m, LAW.x0), rel=1e-4
    )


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
