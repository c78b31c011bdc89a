"""The midpoint return (constitutive.return_map = "midpoint") at one material point: the UFL law
against an independent numpy transcription, and its order of accuracy along a turning
finite-strain path against a reference made by a different method (radial return at 16000
steps, Richardson-extrapolated). Last, a midpoint run resumed from its checkpoint (serial
and at 2 ranks)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import coarse_uniaxial, stop_halfway_and_resume
from material_point import MaterialPoint
from sphere_triax.material import MIDPOINT_BLEND, J2Plasticity, NeoHookean

E, NU, SY = 1.0e4, 0.3, 100.0
MU = E / (2 * (1 + NU))
KAPPA = E / (3 * (1 - 2 * NU))
R = np.sqrt(2.0 / 3.0) * SY
I3 = np.eye(3)


def dev(A):
    return A - np.trace(A) / 3 * I3


def unimodular(s):
    """b_e = s / mu + x I with det b_e = 1: Newton on the cubic in x (not Cardano)."""
    A, x = s / MU, 1.0
    for _ in range(50):
        f = np.linalg.det(A + x * I3) - 1.0
        df = np.trace(np.linalg.inv(A + x * I3)) * (f + 1.0)
        x -= f / df
        if abs(f) < 1e-15:
            break
    return A + x * I3


def numpy_step(F0, F1, G, method, floors=None):
    """One load step F0 -> F1 of Simo's J2 law: the Kirchhoff stress at F1 and the new
    metric. ``method``: "radial" or "midpoint" (written from material.py's docstring; the
    convected start is formed as dev(fbar s_n fbar^T) itself). ``floors``, a list, gets
    which term set alpha in a midpoint step: "blend", "reversal" or "outside"."""
    J, J0 = np.linalg.det(F1), np.linalg.det(F0)
    be_tr = J ** (-2 / 3) * F1 @ G @ F1.T
    s_tr = MU * dev(be_tr)
    n_tr = np.linalg.norm(s_tr)
    s = s_tr
    if n_tr > R:
        s = R / n_tr * s_tr
        be0 = J0 ** (-2 / 3) * F0 @ G @ F0.T
        on_surface = MU**2 * np.sum(dev(be0) ** 2) >= (1 - 1e-6) * R**2
        if method == "midpoint" and on_surface:
            fbar = (J / J0) ** (-1 / 3) * F1 @ np.linalg.inv(F0)
            s0 = dev(fbar @ (MU * dev(be0)) @ fbar.T)
            x2 = np.sum((s_tr - s0) ** 2) / R**2
            p, n0 = np.sum(s_tr * s0) / R**2, np.linalg.norm(s0)
            terms = {
                "blend": 0.5 + 0.5 * x2 / (MIDPOINT_BLEND**2 + x2),
                "reversal": (0.5 - p) / (1 - p) if p < 0 else 0.5,
                "outside": n0 / (R + n0),
            }
            al = max(terms.values())
            if floors is not None:
                floors.append(max(terms, key=terms.get))
            # |s_tr - c (1 - al) s0|^2 = R^2 (1 + al c)^2, the smaller positive root
            coeffs = [
                (1 - al) ** 2 * np.sum(s0**2) - al**2 * R**2,
                -2 * ((1 - al) * np.sum(s_tr * s0) + al * R**2),
                n_tr**2 - R**2,
            ]
            roots = np.roots(coeffs) if abs(coeffs[0]) > 1e-12 * R**2 else [-coeffs[2] / coeffs[1]]
            c = min(np.real(x) for x in roots if abs(np.imag(x)) < 1e-12 and np.real(x) > 0)
            s = (s_tr - (1 - al) * c * s0) / (1 + al * c)
    Finv = np.linalg.inv(F1)
    G_new = J ** (2 / 3) * Finv @ unimodular(s) @ Finv.T
    tau = 0.5 * KAPPA * (J**2 - 1) * I3 + s
    return tau, G_new


def turning_path(t):
    """Compression along an axis that turns by 1.5 rad, with shear and volume change: the
    stress direction keeps turning while the point flows (non-proportional)."""
    th = 1.5 * t
    Q = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    U = np.diag([1 - 0.15 * t, 1 + 0.05 * t, 1 + 0.04 * t * t])
    S = np.eye(3)
    S[0, 2] = 0.05 * np.sin(2 * t)
    return Q @ U @ Q.T @ S


def integrate(step, n):
    """Stress at t = 1 after n equal steps of the turning path."""
    G, F0 = I3, turning_path(0.0)
    for k in range(1, n + 1):
        F1 = turning_path(k / n)
        tau, G = step(F0, F1, G)
        F0 = F1
    return tau


@pytest.fixture(scope="module")
def reference():
    """Radial return at 8000 and 16000 steps, extrapolated: a method the midpoint code
    does not share. The two runs differ by 9e-6 of |tau| (first order), the extrapolated
    value by far less; the midpoint's error at 40 steps is 3e-5."""
    coarse, fine = (
        integrate(lambda a, b, G: numpy_step(a, b, G, "radial"), n) for n in (8000, 16000)
    )
    return 2 * fine - coarse


def test_ufl_midpoint_matches_numpy_along_a_loading_history():
    """Ten steps through first yield and on: after each, the UFL stress and metric equal
    the numpy transcription to round-off; the history is advanced by numpy's metric."""
    p = MaterialPoint(J2Plasticity(NeoHookean(E, NU), SY), return_map="midpoint")
    G = I3
    times = np.linspace(0.0, 0.6, 11)
    flowed = 0
    for t0, t1 in zip(times[:-1], times[1:], strict=True):
        F0, F1 = turning_path(t0), turning_path(t1)
        p.G.x.array.reshape(-1, 9)[:] = G.ravel()
        tau_ufl, G_ufl = p.step(F0, F1, commit=False)
        tau_np, G = numpy_step(F0, F1, G, "midpoint")
        assert np.allclose(tau_ufl, tau_np, rtol=0, atol=1e-9 * SY)
        assert np.allclose(G_ufl, G, rtol=0, atol=1e-12)
        flowed += np.linalg.norm(dev(tau_np)) > (1 - 1e-9) * R
    assert flowed >= 6  # most of the steps are plastic (on the yield surface)


def test_ufl_midpoint_matches_numpy_where_alpha_is_floored():
    """The two floors of alpha (a reversing step; a convected start outside the surface,
    which tension gives at every small step) against numpy: stretch along x to 4 % in
    steps of 0.1 %, then one step back to 3 % compression. Both floors must set alpha."""
    p = MaterialPoint(J2Plasticity(NeoHookean(E, NU), SY), return_map="midpoint")
    G, floors = I3, []
    stretch = [
        np.diag([1 + e, 1 / np.sqrt(1 + e), 1 / np.sqrt(1 + e)]) for e in np.linspace(0, 0.04, 41)
    ]
    path = stretch + [np.diag([0.97, 1.0, 1.0])]
    for F0, F1 in zip(path[:-1], path[1:], strict=True):
        p.G.x.array.reshape(-1, 9)[:] = G.ravel()
        tau_ufl, G_ufl = p.step(F0, F1, commit=False)
        tau_np, G = numpy_step(F0, F1, G, "midpoint", floors)
        assert np.allclose(tau_ufl, tau_np, rtol=0, atol=1e-9 * SY)
        assert np.allclose(G_ufl, G, rtol=0, atol=1e-12)
    assert floors[-1] == "reversal"
    assert "outside" in floors[:-1]


def test_midpoint_is_second_order_where_radial_return_is_first(reference):
    """Along the turning path, the UFL law's stress error against the reference: the
    midpoint's observed order from 10/20/40 steps is at least 1.7 and its error at 20
    steps is below a tenth of radial return's; radial return's observed order is 0.8-1.2
    (the path does turn the stress)."""
    errors = {}
    for method in ("radial", "midpoint"):
        for n in (10, 20, 40):
            p = MaterialPoint(J2Plasticity(NeoHookean(E, NU), SY), return_map=method)
            tau = integrate(lambda a, b, _G, p=p: p.step(a, b), n)
            errors[method, n] = np.linalg.norm(tau - reference) / np.linalg.norm(reference)
    order = {
        m: np.log2([errors[m, 10] / errors[m, 20], errors[m, 20] / errors[m, 40]])
        for m in ("radial", "midpoint")
    }
    assert np.all(order["midpoint"] >= 1.7), (order, errors)
    assert np.all((order["radial"] > 0.8) & (order["radial"] < 1.2)), (order, errors)
    assert errors["midpoint", 20] < 0.1 * errors["radial", 20]


def test_a_midpoint_run_resumes_on_its_uninterrupted_curve(shared_tmp, signal_after):
    """The midpoint return reads the last converged displacement (u_start) besides the
    history: a run stopped by a signal inside its second reported step and resumed from
    its checkpoint ends on the uninterrupted run's forces (a u_start not restored would
    return from the undeformed state, several percent off)."""
    scene = coarse_uniaxial(0.06, 3, max_strain_increment=0.01, return_map="midpoint")
    reference, stopped, resumed = stop_halfway_and_resume(
        scene, shared_tmp / "midpoint", signal_after
    )
    assert 1 <= stopped.records[-1].step < 3
    got = np.array([r.force[2] for r in resumed.records])
    want = np.array([r.force[2] for r in reference.records])
    assert got.shape == want.shape
    assert np.allclose(got, want, rtol=1e-9, atol=1e-9)
