"""The truncated-sphere model's limit and its Sec. 4 asymptotes (Frenning 2013): where the
model stops holding along a loading path (contact impingement, a lost root), and the
cavity, coalescence and elastic-asymptote forces the paper compares with. Units: mm, N, MPa.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .truncated_sphere import (
    StrainDependentHardness,
    wall_response,
)

__all__ = [
    "cavity_model_force",
    "coalescence_force",
    "elastic_asymptote_force",
    "engineering_strain",
    "model_limit",
]


def engineering_strain(d: ArrayLike, walls: ArrayLike, R0: float) -> np.ndarray:
    """max_i d_i / R0 over the existing wall pairs (closure 2 d over diameter 2 R0), per state.

    The strain coordinate of every curve, fit range and limit in this package.
    """
    d = np.asarray(d, float)
    return np.max(np.where(np.broadcast_to(walls, d.shape), d, 0.0), axis=-1) / R0


SECTIONS = 64  # model_limit's multisection: samples per round


def model_limit(
    d: ArrayLike,
    walls: ArrayLike,
    R0: float,
    H: float | ArrayLike | StrainDependentHardness,
    kappa: float,
    consistency: str = "first_order",
    *,
    extrapolate: bool = True,
) -> dict:
    """Strain at which the model leaves its range (impingement or no root) along a path.

    ``d`` (steps, 3), ``walls`` as in :func:`wall_response`; the path is linear between
    steps and the first crossing is located by multisection (to 1e-12 of a step).  If the model
    stays valid over the whole path and ``extrapolate``, the path is continued proportionally,
    d = s R0 d_last / max(d_last), up to s = 0.999.  Returns {"strain", "d" (3,), "reason"
    ("impingement"/"no_solution"), "extrapolated", "searched_to_strain"}: strain None if no
    limit is found up to ``searched_to_strain``; ``extrapolated`` is True only for a limit
    found on the continuation beyond the data.
    """
    d = np.atleast_2d(np.asarray(d, float))
    walls = np.asarray(walls, bool)

    def response(dd):
        return wall_response(dd, walls, R0, H, kappa, consistency=consistency)

    def state(dd):
        sol = response(np.atleast_2d(dd))
        return bool(sol.valid[0]), bool(sol.solved[0])

    def bisect(a, b):  # state(a) valid, state(b) invalid; returns the last valid point, reason
        # Multisection: SECTIONS - 1 points of the bracket per model call (vectorised), the
        # bracket shrinking SECTIONS-fold per round, so 7 calls reach 1e-12 where halving
        # took 40 (the fits call this thousands of times: most of their time).
        lo, hi = 0.0, 1.0
        while hi - lo >= 1e-12:
            t = lo + (hi - lo) * np.arange(1, SECTIONS) / SECTIONS
            ok = response(a + t[:, None] * (b - a)).valid
            k = t.size if ok.all() else int(np.argmin(ok))  # the first invalid sample
            lo, hi = (t[k - 1] if k > 0 else lo), (t[k] if k < t.size else hi)
        solved = state(a + hi * (b - a))[1]
        return a + lo * (b - a), ("impingement" if solved else "no_solution")

    def found(dd, reason, extrapolated, searched):
        return {
            "strain": float(engineering_strain(dd, walls, R0)),
            "d": dd,
            "reason": reason,
            "extrapolated": extrapolated,
            "searched_to_strain": searched,
        }

    valid = np.logical_and.accumulate(response(d).valid)
    s_data = float(np.max(engineering_strain(d, walls, R0), initial=0.0))
    if not valid.all():
        k = int(np.argmin(valid))
        if k == 0:
            return found(d[0], "no_solution", False, s_data)
        dl, reason = bisect(d[k - 1], d[k])
        return found(dl, reason, False, s_data)
    searched = s_data
    if extrapolate:
        last = np.where(walls, d[-1], 0.0)
        top = float(np.max(last))
        if top > 0.0 and top / R0 < 0.999:
            s = np.linspace(top / R0, 0.999, 1000)
            path = s[:, None] * R0 * (last / top)
            ok = np.logical_and.accumulate(response(path).valid)
            searched = 0.999
            k = int(np.argmin(ok))
            if not ok.all() and k > 0:
                dl, reason = bisect(path[k - 1], path[k])
                return found(dl, reason, True, searched)
    return {
        "strain": None,
        "d": None,
        "reason": None,
        "extrapolated": False,
        "searched_to_strain": searched,
    }


# ----------------------------------------------------------- Sec. 4: cavity model, asymptote
def cavity_model_force(c: ArrayLike, sy: float) -> np.ndarray:
    """Johnson's cavity model: F = 2 pi sy c^2 / 3 for a plastic hemisphere of radius c."""
    return 2.0 * np.pi * sy * np.asarray(c, float) ** 2 / 3.0


def coalescence_force(r: ArrayLike, sy: float, loading: str = "uniaxial") -> np.ndarray:
    """Cavity-model force when neighbouring plastic zones meet (paper Sec. 4).

    Uniaxial: the two zones meet at the centre, c = r.  Proportional triaxial (1:1:1): zones
    centred on perpendicular contacts at distance r meet at c = r / sqrt(2).
    """
    r = np.asarray(r, float)
    if loading == "uniaxial":
        c = r
    elif loading == "triaxial":
        c = r / np.sqrt(2.0)
    else:
        raise ValueError(f"loading must be 'uniaxial' or 'triaxial', got {loading!r}")
    return cavity_model_force(c, sy)


def elastic_asymptote_force(r: ArrayLike, kappa: float, R0: float) -> np.ndarray:
    """The paper's elastic asymptote (Fig. 2b) of 1:1:1 loading: F = 4 r^2 kappa (1 - 8 r^3 / V0).

    The particle fills the cube of half-width r: contact area 4 r^2, volume 8 r^3 in Eq. (6).
    Linearised and cube-only: 26 % below the material's own volumetric law at J = 0.66; the
    law past impingement uses ``past_impingement.bulk_asymptote_forces`` (any box).
    Only meaningful for r < (V0/8)^(1/3) = (pi/6)^(1/3) R0 ~ 0.806 R0 (cube smaller than the
    particle); the raw (negative) value is returned beyond that.
    """
    r = np.asarray(r, float)
    V0 = 4.0 * np.pi * R0**3 / 3.0
    return 4.0 * r**2 * kappa * (1.0 - 8.0 * r**3 / V0)
