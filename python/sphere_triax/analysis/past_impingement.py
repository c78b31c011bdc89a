"""The contact law past impingement and through stage 4 (elastic volume reduction).

Units: mm, N, MPa.  Beyond the paper (Frenning 2013), whose truncated-sphere law ends at
contact impingement (two patches meet, r_i^2 + r_j^2 <= R^2).

Late in the loading the particle fills the box of its six walls (half-widths r_i, volume
V_box = 8 r_x r_y r_z, J_box = V_box / V0) and, once the box is full, can shrink only
elastically.  The law here leaves the paper's law at an onset at or before impingement and
ends on the bulk asymptote of the box.

1. Volumetric law: material.py's U(J) = kappa/2 [(J^2 - 1)/2 - ln J] gives the Kirchhoff
   volumetric stress J U'(J) = kappa/2 (J^2 - 1), i.e. the Cauchy mean pressure

       p(J) = kappa/2 (1/J - J)                                  (:func:`volumetric_pressure`)

   The paper's Eq. (6), kappa (1 - J), is its linearisation: 26 % low at J = 0.66.

2. Bulk asymptote (box filled): V = V_box, J = J_box, the contact of wall i is its whole box
   face 4 r_j r_k, so F_i = p(J_box) 4 r_j r_k                (:func:`bulk_asymptote_forces`).

3. Box confinement: one curve for every loading.  On the FEM runs (stage4_h08, four
   loadings) the void v = J_box - J left in the box edges is a single function of the mean
   pressure over H, and the virial pressure is p(J) to 1-2 %.  So, with two dimensionless
   parameters, the void amplitude A and the void pressure scale b:

       J_box = J_c + A exp(-p(J_c) / (b H)),    P_c = p(J_c)                     (a)

   (a) has one root J_c in (0, J_box) (its right side increases with J_c); it is solved by
   safeguarded Newton (:func:`confined_volume_ratio`).

4. Onset (history, recorded once; loading only; :func:`find_onset`).  Along the loading path
   (linear between its steps), searched from half the model's impingement strain s_imp: the
   first point where the confinement pressure P_c of (a) exceeds the paper law's virial
   pressure P = sum_6 F_i r_i / (3 V), the difference interpolated linearly between the
   path's points (the point at s_imp / 2, the steps between, the impingement point); at the
   latest the model's impingement.  At the onset half-widths r_on the paper's law gives
   J_on, P_on and the split w_on,i = F_i r_i / sum_j F_j r_j (:func:`impingement_state`),
   and (a) gives J_c,on and the void v_on = J_box(r_on) - J_c,on.

5. Past the onset, with the fill fraction phi = 1 - v / v_on (0 at the onset, -> 1 as the
   box fills; v = J_box - J_c of (a)):

       P = P_c + (1 - phi) (P_on - p(J_c,on))                                     (b)
       F_i r_i = w_i 3 P J_c V0 / 2,   w = (1 - phi) w_on + phi (1/3 + s / (3 P))  (c)

   (c) is the virial of the six wall forces, sum F r = 3 P V (exact for frictionless flat
   walls; the identity behind the paper's Eq. 5), split between the axes: w_on from the
   paper's law at the onset, 1/3 plus the deviator's share in the filled box (p 4 r_j r_k
   r_i = p V_box / 2 for every axis).  P is continuous at the onset (the offset in (b) is
   zero at a crossing and decays with 1 - phi when the onset is the impingement, as on
   1:1:0.25); the forces there differ from the paper's by the factor J_c,on / J_on (the
   volume of (a), not the truncated sphere's, in (c); on stage4_h08 below 0.05 %).  Deep
   in stage 4, phi -> 1 and (c) ends on the bulk asymptote (plus the deviator).

6. The deviator s (:func:`box_deviator`).  A filled box squeezed at unequal strain rates
   flows plastically: its faces carry t_i = P + s_i with s on the yield surface, |s| =
   sqrt(2/3) sy (Kirchhoff: sy / J in Cauchy terms), along dev(de) (associated flow), which
   gives the filled split 1/3 + s_i / (3 P) of (c) (the virial sum is unchanged: s is
   traceless).  The FEM reaches the full deviator about two steps of 0.02 after the box
   fills, so s builds up from 0 at the onset with the box's fill-weighted strain at a
   stiffness gamma G: gamma is the law's third parameter, fitted with A and b.

Measured (benchmarks/results/stage4.md; runs stage4_h08: 0.08 mm, steps 0.01,
sy 100, nu 0.3; H = 184.77 MPa fitted before impingement): A = 0.6593, b = 0.3323,
gamma = 0.2458; largest relative force error past the model's impingement 5.36 / 4.75 /
2.20 / 2.30 % (1:0.5:0.5 / 1:1:0.25 / 1:1:0.5 / 1:1:1), RMS 1.87 % over 84 points; each
loading predicted from a fit on the other three: 6.52 / 7.24 / 2.89 / 2.81 %.  A void closing
from the impingement state with one scale beta H gives 10.71 / 7.05 / 3.04 /
13.93 %, RMS 3.95 %.  **The 5 % target is missed**: by 0.36 points on 1:0.5:0.5 with
all four loadings fitted, and on 1:0.5:0.5 and 1:1:0.25 (by 1.5 and 2.2 points) when the
loading is left out of the fit.

History and range: the law past the onset depends on the state at the onset (r_on),
recorded once along a loading path and never re-entered (loading only; unloading is outside
its range).  It needs all three wall pairs (a closed box) and the model's impingement on the
path (which sets the search window): without a closed box it returns nan past impingement;
on a path that ends before the model's impingement it is the paper's law throughout.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .model_limit import model_limit
from .truncated_sphere import (
    _solve_increasing,
    mean_pressure,
    solve_contacts,
    truncated_sphere_volume,
    wall_response,
)

__all__ = [
    "ExtendedSolution",
    "ImpingementState",
    "box_deviator",
    "box_forces",
    "box_volume_ratio",
    "bulk_asymptote_forces",
    "confined_volume_ratio",
    "extended_forces",
    "extended_response",
    "extended_state",
    "find_onset",
    "impingement_state",
    "linear_volumetric_pressure",
    "volumetric_pressure",
]

_AXES = np.eye(3)
#: Starts of the fit (A, b, gamma): the values measured on stage4_h08 are 0.66, 0.33, 0.25.
VOID_AMPLITUDE0, VOID_PRESSURE_SCALE0, GAMMA0 = 0.6, 0.3, 0.25
#: Search window of the onset (4): from this fraction of the model's impingement strain.
ONSET_WINDOW = 0.5


# ------------------------------------------------------------------------- volumetric laws
def volumetric_pressure(J: ArrayLike, kappa: float) -> np.ndarray:
    """Cauchy mean pressure of material.py's neo-Hookean solid: p = kappa/2 (1/J - J)."""
    J = np.asarray(J, float)
    return 0.5 * kappa * (1.0 / J - J)


def linear_volumetric_pressure(J: ArrayLike, kappa: float) -> np.ndarray:
    """The paper's Eq. (6), p = kappa (1 - J): the linearisation of :func:`volumetric_pressure`."""
    return kappa * (1.0 - np.asarray(J, float))


def _pressure_slope(J, kappa):
    return -0.5 * kappa * (1.0 / J**2 + 1.0)


def box_volume_ratio(r: ArrayLike, R0: float) -> np.ndarray:
    """J_box = 8 r_x r_y r_z / V0 for half-widths r (..., 3)."""
    r = np.asarray(r, float)
    return 8.0 * np.prod(r, axis=-1) / (4.0 * np.pi * R0**3 / 3.0)


def _faces(r):
    """Full-particle face areas 4 r_j r_k of the box, (..., 3)."""
    r = np.asarray(r, float)
    return 4.0 * np.stack(
        [r[..., 1] * r[..., 2], r[..., 0] * r[..., 2], r[..., 0] * r[..., 1]], axis=-1
    )


def bulk_asymptote_forces(
    r: ArrayLike,
    R0: float,
    kappa: float,
    pressure: Callable[[np.ndarray, float], np.ndarray] = volumetric_pressure,
) -> np.ndarray:
    """Wall forces of the filled box: F_i = p(J_box) 4 r_j r_k, (..., 3).

    ``pressure`` is the volumetric law (default the material's; the paper's linear form gives
    its Fig. 2b asymptote for the cube).  Negative where the box is larger than V0.
    """
    r = np.asarray(r, float)
    return pressure(box_volume_ratio(r, R0), kappa)[..., None] * _faces(r)


# --------------------------------------------------------------------- box confinement (a)
def confined_volume_ratio(
    J_box: ArrayLike, kappa: float, H: float, void_amplitude: float, void_pressure_scale: float
) -> np.ndarray:
    """Root J_c in (0, J_box) of (a): J_c + A exp(-p(J_c) / (b H)) = J_box (nan if J_box <= 0).

    A = ``void_amplitude``, b = ``void_pressure_scale``; the left side increases with J_c, so
    the module's safeguarded Newton (bisection where a step leaves the bracket) converges.
    """
    Jb = np.asarray(J_box, float)
    scale = void_pressure_scale * H

    def g(J):
        v = void_amplitude * np.exp(-volumetric_pressure(J, kappa) / scale)
        return J + v - Jb, 1.0 - v * _pressure_slope(J, kappa) / scale

    todo = np.isfinite(Jb) & (Jb > 0.0)
    lo = np.full(Jb.shape, 1e-9)
    hi = np.where(todo, Jb, 1.0)
    with np.errstate(over="ignore", invalid="ignore"):
        J, ok = _solve_increasing(g, lo, hi, np.minimum(hi, 1.0), todo, 1e-15)
    return np.where(todo & ok, J, np.nan)


# ----------------------------------------------------------------- the paper law's state
@dataclass(frozen=True)
class ImpingementState:
    """The paper's law at given half-widths, all walls (batch shapes (...) and (..., 3)):
    the state the law past impingement starts from (at the onset, 4).

    r: half-widths; J = V/V0 and P (virial mean pressure sum F r / (3 V)) of the truncated
    sphere; weights w_i = F_i r_i / sum F_j r_j.
    """

    r: np.ndarray
    J: np.ndarray
    P: np.ndarray
    weights: np.ndarray


def impingement_state(
    r: ArrayLike, R0: float, H: float, kappa: float, consistency: str = "first_order"
) -> ImpingementState:
    """State of the paper's law at the half-widths r (..., 3) (the onset's), all walls."""
    r = np.asarray(r, float)
    sol = solve_contacts(r, R0, H, kappa, consistency=consistency, multiplicity=2, normals=_AXES)
    V0 = 4.0 * np.pi * R0**3 / 3.0
    J = truncated_sphere_volume(sol.R, r, sol.active, 2) / V0
    P = mean_pressure(sol.R, r, H, sol.active, 2)
    Fr = np.where(sol.active, sol.forces * r, 0.0)
    w = Fr / np.sum(Fr, axis=-1, keepdims=True)
    return ImpingementState(r, J, P, w)


# ------------------------------------------------------------------------------ onset (4)
def find_onset(
    d: ArrayLike,
    limit: dict,
    R0: float,
    H: float,
    kappa: float,
    void_amplitude: float,
    void_pressure_scale: float,
    consistency: str = "first_order",
) -> dict | None:
    """The onset (4) on a path d (steps, 3) of a closed box, from its :func:`model_limit`.

    Searched in the path's order, from its first passage over ONSET_WINDOW x the impingement
    strain s_imp (linear between steps) through the steps after it up to the impingement
    point: the first point where the confinement pressure of (a) exceeds the paper law's
    virial pressure, linear between the search points.  Returns {"d" (3,), "strain",
    "step" (the first step after the onset), "rule"}: rule "crossing", "window_start" (it
    already does at the window's start) or "impingement" (it never does before the model's
    impingement).  None if the path does not reach the model's impingement.
    """
    if limit.get("d") is None:
        return None
    d = np.atleast_2d(np.asarray(d, float))
    s_imp = float(limit["strain"])
    d_imp = np.asarray(limit["d"], float)
    strain = d.max(axis=-1) / R0
    s0 = ONSET_WINDOW * s_imp
    k0 = int(np.argmax(strain > s0))  # the limit is on the path, so a step passes s0
    beyond = np.flatnonzero(strain > s_imp + 1e-12)
    k_imp = int(beyond[0]) if beyond.size else len(d)
    start = d[0]
    if k0 > 0:
        t = (s0 - strain[k0 - 1]) / (strain[k0] - strain[k0 - 1])
        start = d[k0 - 1] + t * (d[k0] - d[k0 - 1])
    pts = np.vstack([start[None, :], d[k0:k_imp], d_imp[None, :]])
    steps = np.concatenate([[k0], np.arange(k0, k_imp), [k_imp]])  # first step after each
    r = R0 - pts
    paper = impingement_state(r, R0, H, kappa, consistency).P
    Jc = confined_volume_ratio(
        box_volume_ratio(r, R0), kappa, H, void_amplitude, void_pressure_scale
    )
    diff = volumetric_pressure(Jc, kappa) - paper
    above = np.flatnonzero(diff > 0.0)
    if not above.size:
        return {"d": d_imp, "strain": s_imp, "step": k_imp, "rule": "impingement"}
    k = int(above[0])
    if k == 0:
        d_on, rule = pts[0], "window_start"
    else:
        t = diff[k - 1] / (diff[k - 1] - diff[k])
        d_on, rule = pts[k - 1] + t * (pts[k] - pts[k - 1]), "crossing"
    return {"d": d_on, "strain": float(d_on.max() / R0), "step": int(steps[k]), "rule": rule}


# ------------------------------------------------------------------------- the extended law
def box_deviator(
    r: ArrayLike,
    phi: ArrayLike,
    shear_modulus: float,
    yield_stress: float,
    J: ArrayLike,
    yield_measure: str = "kirchhoff",
) -> np.ndarray:
    """Deviatoric traction s_i (steps, 3), MPa, of the box along a path past the onset (6).

    ``r`` (steps, 3): half-widths of consecutive steps, the first at the onset; ``phi``
    and ``J`` (steps,) from (a).  The deviator builds up elastically with the box's
    logarithmic strain increments de_i = ln(r_i,prev / r_i), counted in proportion to the
    fill (the mean phi of the increment: a box with open edges does not confine), and is
    capped at the yield radius: s = 2 G dev(e) min(1, sqrt(2/3) sigma_y / |2 G dev(e)|),
    compression positive (the faster axis carries more).  sigma_y bounds the Kirchhoff
    stress J sigma (material.py's default: sigma_y / J in Cauchy terms) or the Cauchy one.
    Zero for equal strain rates (1:1:1).  Path-dependent: loading only, like the rest of
    the law past the onset.
    """
    r = np.asarray(r, float)
    phi = np.asarray(phi, float)
    de = np.zeros_like(r)
    de[1:] = np.log(r[:-1] / r[1:]) * (0.5 * (phi[:-1] + phi[1:]))[:, None]
    e = np.cumsum(de, axis=0)
    trial = 2.0 * shear_modulus * (e - e.mean(axis=-1, keepdims=True))
    radius = np.sqrt(2.0 / 3.0) * yield_stress
    if yield_measure == "kirchhoff":
        radius = radius / np.asarray(J, float)
    norm = np.linalg.norm(trial, axis=-1)
    scale = np.minimum(1.0, np.divide(radius, norm, out=np.ones_like(norm), where=norm > 0.0))
    return trial * scale[:, None]


def extended_state(
    r: ArrayLike,
    state: ImpingementState,
    R0: float,
    kappa: float,
    H: float,
    void_amplitude: float,
    void_pressure_scale: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """J_c, the fill fraction phi and the mean pressure P (MPa) past the onset, Eqs. (a),
    (b); ``state`` is the paper's law at the onset (:func:`impingement_state`, broadcast
    against r).  They do not depend on the deviator, which only redistributes P."""
    r = np.asarray(r, float)
    Jb = box_volume_ratio(r, R0)
    J = confined_volume_ratio(Jb, kappa, H, void_amplitude, void_pressure_scale)
    Jb_on = box_volume_ratio(state.r, R0)
    J_on = confined_volume_ratio(Jb_on, kappa, H, void_amplitude, void_pressure_scale)
    phi = 1.0 - (Jb - J) / (Jb_on - J_on)
    P = volumetric_pressure(J, kappa) + (1.0 - phi) * (state.P - volumetric_pressure(J_on, kappa))
    return J, phi, P


def box_forces(
    r: ArrayLike,
    state: ImpingementState,
    R0: float,
    J: ArrayLike,
    phi: ArrayLike,
    P: ArrayLike,
    deviator: ArrayLike | None = None,
) -> np.ndarray:
    """Eq. (c): the faces' shares of 1.5 P J V0 / r, blended from the onset's weights to
    the filled box's (1/3 each, plus s_i / 3P with the deviator)."""
    V0 = 4.0 * np.pi * R0**3 / 3.0
    P = np.asarray(P, float)
    filled = np.full(np.shape(r), 1.0 / 3.0)
    if deviator is not None:
        filled = filled + np.asarray(deviator, float) / (3.0 * P[..., None])
    phi = np.asarray(phi, float)
    w = (1.0 - phi)[..., None] * state.weights + phi[..., None] * filled
    return w * (1.5 * P * np.asarray(J, float) * V0)[..., None] / r


def extended_forces(
    r: ArrayLike,
    state: ImpingementState,
    R0: float,
    kappa: float,
    H: float,
    void_amplitude: float,
    void_pressure_scale: float,
    deviator: ArrayLike | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forces (..., 3) past the onset at half-widths r, with J_c and phi (...).

    ``state``: the paper's law at the onset (:func:`impingement_state`, broadcast against
    r); Eqs. (a)-(c) of the module docstring.  ``deviator``: the deviatoric traction s_i
    (..., 3), MPa (:func:`box_deviator`); without it the filled box carries the mean
    pressure alone on every face.
    """
    r = np.asarray(r, float)
    J, phi, P = extended_state(r, state, R0, kappa, H, void_amplitude, void_pressure_scale)
    return box_forces(r, state, R0, J, phi, P, deviator), J, phi


@dataclass(frozen=True)
class ExtendedSolution:
    """The extended law along a path (steps, 3): forces, J = V/V0 (the truncated sphere's
    before the onset, J_c of (a) after), fill fraction phi (0 before the onset), ``after``
    (steps beyond the onset), ``past`` (steps beyond the model's impingement: the target's
    range), ``limit`` (the :func:`model_limit` dict of the path) and ``onset`` (the
    :func:`find_onset` dict, None without a closed box or impingement on the path).  Forces
    are nan where the law has no value."""

    forces: np.ndarray
    J: np.ndarray
    phi: np.ndarray
    after: np.ndarray
    past: np.ndarray
    limit: dict
    onset: dict | None


class _PathCache:
    """The paper law's response and limit along a path, kept for the last few (path, H):
    fit_extended evaluates them with the same H for every A, b, gamma it tries (and for the
    numerical Jacobian's columns), and they were most of its time. Read-only arrays, so a
    caller cannot change what a later one gets."""

    def __init__(self, size: int = 64):
        self.size, self.entries = size, {}

    def __call__(self, d, walls, R0, H, kappa, consistency):
        key = (d.shape, d.tobytes(), walls.tobytes(), R0, float(H), kappa, consistency)
        hit = self.entries.pop(key, None)
        if hit is None:
            sol = wall_response(d, walls, R0, H, kappa, consistency=consistency)
            for a in vars(sol).values():
                a.setflags(write=False)
            lim = model_limit(d, walls, R0, H, kappa, consistency, extrapolate=False)
            if isinstance(lim.get("d"), np.ndarray):
                lim["d"].setflags(write=False)
            hit = (sol, lim)
            if len(self.entries) >= self.size:
                self.entries.pop(next(iter(self.entries)))  # the oldest
        self.entries[key] = hit
        return hit[0], dict(hit[1])


_paper_law_on_path = _PathCache()


def extended_response(
    d: ArrayLike,
    walls: ArrayLike,
    R0: float,
    H: float,
    kappa: float,
    void_amplitude: float,
    void_pressure_scale: float,
    consistency: str = "first_order",
    yield_stress: float | None = None,
    shear_modulus: float | None = None,
    yield_measure: str = "kirchhoff",
) -> ExtendedSolution:
    """The paper's law up to the onset, the extended law past it, along a path d (steps, 3).

    The model's impingement is found on the path by :func:`model_limit` (linear between
    steps), the onset by :func:`find_onset` (never re-entered); every step after the onset
    takes the extended law from the paper law's state there.  With ``yield_stress`` and
    ``shear_modulus`` the box also carries the deviator (6) built up along the path
    (:func:`box_deviator`).
    """
    d = np.atleast_2d(np.asarray(d, float))
    walls = np.asarray(walls, bool)
    sol, lim = _paper_law_on_path(d, walls, R0, H, kappa, consistency)
    V0 = 4.0 * np.pi * R0**3 / 3.0
    r = np.where(walls, R0 - d, np.inf)
    before = np.logical_and.accumulate(sol.valid)
    F = np.where(before[:, None], sol.forces, np.nan)
    J = np.where(before, truncated_sphere_volume(sol.R, r, sol.active, 2) / V0, np.nan)
    phi = np.zeros(len(d))
    past = ~before
    onset = None
    if walls.all():
        onset = find_onset(d, lim, R0, H, kappa, void_amplitude, void_pressure_scale, consistency)
    after = np.zeros(len(d), bool)
    if onset is not None:
        after = np.arange(len(d)) >= onset["step"]  # never re-entered
        state = impingement_state(R0 - onset["d"], R0, H, kappa, consistency)
        ra = r[after]
        Je, ph, P = extended_state(ra, state, R0, kappa, H, void_amplitude, void_pressure_scale)
        s = None
        if yield_stress is not None and shear_modulus is not None:
            # (6) along the path from the onset (phi = 0 there)
            J_on = confined_volume_ratio(
                box_volume_ratio(state.r, R0), kappa, H, void_amplitude, void_pressure_scale
            )
            s = box_deviator(
                np.vstack([state.r[None, :], ra]),
                np.concatenate([[0.0], ph]),
                shear_modulus,
                yield_stress,
                np.concatenate([[J_on], Je]),
                yield_measure,
            )[1:]
        F[after] = box_forces(ra, state, R0, Je, ph, P, s)
        J[after], phi[after] = Je, ph
    return ExtendedSolution(F, J, phi, after, past, lim, onset)
