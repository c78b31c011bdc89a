"""Sub-incremented return mapping (solver.constitutive_substeps) at one material point,
against an independent numpy integration of the same law along a non-proportional path
with volume change (J != 1)."""

from __future__ import annotations

import numpy as np
import pytest

from material_point import MaterialPoint
from sphere_triax.material import J2Plasticity, NeoHookean

E, NU, SY = 1.0e4, 0.3, 100.0
MU = E / (2 * (1 + NU))
KAPPA = E / (3 * (1 - 2 * NU))
SQ23 = np.sqrt(2.0 / 3.0)


def numpy_return(F, G):
    """One trial-and-return of Simo's J2 law, written out in numpy (tr b_e kept)."""
    J = np.linalg.det(F)
    be_tr = J ** (-2 / 3) * F @ G @ F.T
    Ie = np.trace(be_tr) / 3
    s = MU * (be_tr - Ie * np.eye(3))
    norm = np.linalg.norm(s)
    if norm > SQ23 * SY:
        s *= SQ23 * SY / norm
    be = s / MU + Ie * np.eye(3)
    Finv = np.linalg.inv(F)
    G_new = J ** (2 / 3) * Finv @ be @ Finv.T
    tau = 0.5 * KAPPA * (J**2 - 1) * np.eye(3) + s
    return tau, G_new


def numpy_step(F0, F1, G, k):
    """k returns along F interpolated linearly from F0 to F1; stress at F1, new metric."""
    for j in range(1, k + 1):
        tau, G = numpy_return(F0 + j / k * (F1 - F0), G)
    return tau, G


def path(t):
    """Compression with shear that turns direction: non-proportional, J = det < 1."""
    return np.array(
        [
            [1.0 - 0.03 * t, 0.04 * t, 0.0],
            [0.0, 1.0 - 0.01 * t, 0.05 * t**2],
            [0.02 * t**2, 0.0, 1.0 - 0.02 * t],
        ]
    )


@pytest.mark.parametrize("substeps", [1, 3])
def test_ufl_substeps_match_numpy_along_a_loading_history(substeps):
    """Eight load steps of the path; after each, the UFL stress equals numpy's k returns
    (same law, independent code) to round-off; the history is advanced by numpy."""
    p = MaterialPoint(J2Plasticity(NeoHookean(E, NU), SY), substeps)
    G = np.eye(3)
    times = np.linspace(0.0, 1.0, 9)
    for t0, t1 in zip(times[:-1], times[1:], strict=True):
        F0, F1 = path(t0), path(t1)
        tau_ufl, _ = p.step(F0, F1, commit=False)
        # the metric before the last return: numpy's k-1 returns (identity path if k = 1)
        G_before = G
        for j in range(1, substeps):
            _, G_before = numpy_return(F0 + j / substeps * (F1 - F0), G_before)
        assert np.allclose(p.start_metric(), G_before, rtol=0, atol=1e-12)
        tau_np, G = numpy_step(F0, F1, G, substeps)
        assert np.allclose(tau_ufl, tau_np, rtol=0, atol=1e-10 * SY)
        p.G.x.array.reshape(-1, 9)[:] = G.ravel()  # advance the history (numpy's, independent)
    assert np.linalg.det(path(1.0)) < 0.95  # the path changes volume
    assert np.linalg.norm(tau_np - np.trace(tau_np) / 3 * np.eye(3)) == pytest.approx(SQ23 * SY)


def test_substeps_divide_the_error_of_one_large_step():
    """One step over the whole path (t = 0 -> 1, straight in F): the error against 4000
    returns along the same straight line falls like 1/k (first order in the sub-step):
    k = 8 must be below a quarter of the k = 1 error (1/8 expected)."""
    F0, F1 = path(0.0), path(1.0)
    tau_ref, _ = numpy_step(F0, F1, np.eye(3), 4000)
    errors = {}
    for k in (1, 8):
        p = MaterialPoint(J2Plasticity(NeoHookean(E, NU), SY), k)
        tau, _ = p.step(F0, F1, commit=False)
        errors[k] = np.linalg.norm(tau - tau_ref)
    assert errors[1] > 0.5  # MPa: a single return on this turning path is visibly off
    assert errors[8] < 0.25 * errors[1]
