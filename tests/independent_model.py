"""An independent implementation of the truncated-sphere model, for the tests only.

Frenning, Mater. Lett. 92 (2013) 365-368, Eqs. 1-8, with P = H/(3V) sum_i S_i r_i (Eq. 5
without its stray pi).  Units: mm, N, MPa.

It shares no code and no formula with ``sphere_triax.analysis``:

* The particle between pairs of rigid walls at distances r = (r_x, r_y, r_z) from its centre
  (inf: no wall pair) is the intersection of a ball of radius R with the box |x| <= r_x,
  |y| <= r_y, |z| <= r_z.  Its volume V(R) is integrated numerically over z slices, each slice
  being a disc clipped by a rectangle; the contact area S_i(R) of wall i is the disc
  y^2 + z^2 <= R^2 - r_i^2 clipped by the other two wall pairs, integrated the same way.  No
  spherical-cap formula (Eqs. 2-3), no contact-area formula (Eq. 1), no cubic (Eqs. 9-12).
* The mean pressure is the virial of the contact forces F_i = H_i S_i acting at distance r_i:
  P = sum_i H_i S_i r_i / (3 V) over all contacts (two per wall pair).  With Eq. (6),
  P = kappa (1 - V/V0), multiplied by V/V0:

      V/V0 (1 - V/V0) = eps,   eps = sum_i H_i S_i r_i / (3 kappa V0)         (exact, Eq. 7)
      V/V0 = 1 - eps                                                        (first order, Eq. 8)

* g(R) = V/V0 - (1 - eps)  [exact: V/V0 - (1 + sqrt(1 - 4 eps))/2]  increases with R (V and
  every S_i grow with R), so its root is unique and found by scipy's brentq on a bracket.  A
  wall joins the contact set by itself once R exceeds r_i (its S_i starts at zero), so there is
  no active-set iteration.
* Before contact impingement (no two contact discs reach each other's wall plane) the body is
  exactly the paper's truncated sphere; after it the reference keeps the clipped geometry
  (that is what the FEM particle does), so its forces there are "FEM-like", not the paper's.

Accuracy: every quadrature piece is smooth or has t^(3/2) end points removed by a cosine map,
so V and S_i are accurate to round-off (checked in test_fit_independent.py against exact
volumes); brentq runs to xtol 1e-15 mm.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(40)
_U = 0.5 * (_GL_NODES + 1.0)  # Gauss-Legendre on [0, 1]
_W = 0.5 * _GL_WEIGHTS


def _clipped_disc_area(rho: np.ndarray, a: float, b: float) -> np.ndarray:
    """Area of the disc x^2 + y^2 <= rho^2 inside the rectangle |x| <= a, |y| <= b.

    With x = rho sin(t): area = 4 int_0^ta min(b, rho cos t) rho cos t dt, ta = asin(min(a/rho,
    1)); the min switches at tb = acos(min(b/rho, 1)).  Both pieces are trigonometric
    polynomials (b rho cos t and rho^2 cos^2 t): Gauss-Legendre is exact to round-off.
    """
    rho = np.atleast_1d(np.asarray(rho, float))
    out = np.zeros_like(rho)
    pos = rho > 0.0
    p = rho[pos]
    b = np.minimum(b, p)  # a side beyond the disc clips nothing (also b = inf)
    ta = np.arcsin(np.minimum(a / p, 1.0))
    tb = np.minimum(np.arccos(np.minimum(b / p, 1.0)), ta)
    t1 = tb[:, None] * _U  # [0, tb]: the rectangle's side y = b clips the disc
    i1 = tb * np.sum(_W * b * p[:, None] * np.cos(t1), axis=1)
    t2 = tb[:, None] + (ta - tb)[:, None] * _U  # [tb, ta]: the circle bounds it
    i2 = (ta - tb) * np.sum(_W * (p[:, None] * np.cos(t2)) ** 2, axis=1)
    out[pos] = 4.0 * (i1 + i2)
    return out


def _smooth_pieces(z_hi: float, kinks) -> list[tuple[float, float]]:
    cuts = sorted({0.0, z_hi, *(k for k in kinks if 0.0 < k < z_hi)})
    return list(zip(cuts[:-1], cuts[1:], strict=True))


def body_volume(R: float, r) -> float:
    """Volume of ball(R) inside the box |x_i| <= r_i: 2 int_0^c A(z) dz, c = min(r_z, R).

    The slice area A(z) = clipped disc of radius sqrt(R^2 - z^2) has kinks where that radius
    equals r_x, r_y or sqrt(r_x^2 + r_y^2); the integral is split there and every piece mapped
    by z = z0 + (z1 - z0)(1 - cos(pi u))/2, which turns the (z - z_k)^(3/2) end behaviour into a
    smooth integrand in u.
    """
    rx, ry, rz = (float(v) for v in r)
    c = min(rz, R)
    if c <= 0.0:
        return 0.0
    kinks = [math.sqrt(R * R - q * q) for q in (rx, ry, math.hypot(rx, ry)) if q < R]
    total = 0.0
    for z0, z1 in _smooth_pieces(c, kinks):
        z = z0 + (z1 - z0) * 0.5 * (1.0 - np.cos(np.pi * _U))
        dz = (z1 - z0) * 0.5 * np.pi * np.sin(np.pi * _U)
        rho = np.sqrt(np.maximum(R * R - z * z, 0.0))
        total += float(np.sum(_W * dz * _clipped_disc_area(rho, rx, ry)))
    return 2.0 * total


def contact_area(R: float, r, axis: int) -> float:
    """Area of the particle's face on wall ``axis``: the disc of radius sqrt(R^2 - r_axis^2)
    in that wall's plane, clipped by the two other wall pairs (0 if the wall misses the ball)."""
    r = [float(v) for v in r]
    if not r[axis] < R:
        return 0.0
    others = [r[j] for j in range(3) if j != axis]
    return float(_clipped_disc_area(math.sqrt(R * R - r[axis] ** 2), *others)[0])


Hardness = float | Callable[[float], float]


def _hardness_at(H: Hardness, r_i: float) -> float:
    return float(H(r_i)) if callable(H) else float(H)


def _epsilon(R, r, H, kappa, V0):
    """eps = P V / (kappa V0) = sum over the 2 contacts of each wall pair of H_i S_i r_i / 3."""
    s = 0.0
    for i in range(3):
        if math.isfinite(r[i]):
            s += 2.0 * _hardness_at(H, r[i]) * contact_area(R, r, i) * r[i]
    return s / (3.0 * kappa * V0)


def _g(R, r, R0, H, kappa, consistency):
    V0 = 4.0 * math.pi * R0**3 / 3.0
    x = body_volume(R, r) / V0
    eps = _epsilon(R, r, H, kappa, V0)
    if consistency == "first_order":
        return x - (1.0 - eps)
    if 4.0 * eps > 1.0:  # no real V/V0 on the physical branch; g is then above any root
        return 1.0
    return x - 0.5 * (1.0 + math.sqrt(1.0 - 4.0 * eps))


@dataclass(frozen=True)
class State:
    """Reference state: R, per-axis forces F (N, one wall of each pair), impinged (bool)."""

    R: float
    F: np.ndarray
    impinged: bool


def solve_state(d, walls, R0: float, H: Hardness, kappa: float, consistency="first_order"):
    """Reference state of a particle whose wall pair i (if present) has moved in by d_i."""
    r = [R0 - float(di) if w else math.inf for di, w in zip(d, walls, strict=True)]

    def g(R):
        return _g(R, r, R0, H, kappa, consistency)

    lo, hi = 1e-3 * R0, 2.0 * R0
    while g(hi) < 0.0:  # a particle with a free axis can always bulge further
        hi *= 2.0
        if hi > 1e3 * R0:
            return State(math.nan, np.full(3, math.nan), True)
    R = brentq(g, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
    F = np.array([_hardness_at(H, r[i]) * contact_area(R, r, i) for i in range(3)])
    active = [r[i] < R for i in range(3)]
    # the contact disc of wall i (radius sqrt(R^2 - r_i^2)) reaches the plane of wall j
    impinged = any(
        active[i] and active[j] and R * R - r[i] ** 2 >= r[j] ** 2
        for i in range(3)
        for j in range(3)
        if i != j
    )
    return State(R, F, impinged)


def curves(d_path, walls, R0, H, kappa, consistency="first_order"):
    """(R (steps,), F (steps, 3), impinged (steps,)) along a path of wall displacements."""
    states = [solve_state(d, walls, R0, H, kappa, consistency) for d in np.asarray(d_path)]
    return (
        np.array([s.R for s in states]),
        np.array([s.F for s in states]),
        np.array([s.impinged for s in states]),
    )


def impingement_strain(rates, walls, R0, H, kappa, s_hi, consistency="first_order"):
    """Strain s = max d / R0 of the first contact impingement on the proportional path
    d = s R0 rates / max(rates), found by bisection to 1e-13 (None if none up to s_hi)."""
    direction = np.asarray(rates, float) / max(rates)

    def impinged(s):
        return solve_state(s * R0 * direction, walls, R0, H, kappa, consistency).impinged

    if not impinged(s_hi):
        return None
    lo, hi = 0.0, s_hi
    while hi - lo > 1e-13:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if impinged(mid) else (mid, hi)
    return 0.5 * (lo + hi)
