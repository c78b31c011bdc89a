"""The contact law past impingement and through stage 4 (elastic volume reduction).

Units: mm, N, MPa.  Beyond the paper (Frenning 2013), whose truncated-sphere law ends at
contact impingement (two patches meet, r_i^2 + r_j^2 <= R^2).

After impingement the particle fills the box of its six walls (half-widths r_i, volume
V_box = 8 r_x r_y r_z) and, once the box is full, can shrink only elastically.  The law here
starts from the paper's law at impingement and ends on the bulk asymptote of the box:

1. Volumetric law: material.py's U(J) = kappa/2 [(J^2 - 1)/2 - ln J] gives the Kirchhoff
   volumetric stress J U'(J) = kappa/2 (J^2 - 1), i.e. the Cauchy mean pressure

       p(J) = kappa/2 (1/J - J)                                  (:func:`volumetric_pressure`)

   The paper's Eq. (6), kappa (1 - J), is its linearisation: 26 % low at J = 0.66.

2. Bulk asymptote (box filled): V = V_box, J = V_box/V0, the contact of wall i is its whole
   box face 4 r_j r_k, so F_i = p(J_box) 4 r_j r_k           (:func:`bulk_asymptote_forces`).

3. Blend, from the impingement state (J_imp, P_imp, force split, void v_imp =
   (V_box - V)/V0 at impingement) to the filled box.  The void left in the box edges closes
   as the pressure rises above its impingement value, a fraction per pressure rise beta H:

       v = v_imp exp(-(p(J) - p(J_imp)) / (beta H)),   J_box = J + v            (a)

   (a) has one root J in (0, J_box) (its left side increases with J).  Then, with the fill
   fraction phi = 1 - v / v_imp (0 at impingement, -> 1 as the box fills),

       P = p(J) + (1 - phi) (P_imp - p(J_imp))                                  (b)
       F_i r_i = w_i 3 P V / 2,   w = (1 - phi) w_imp + phi / 3,   V = J V0      (c)

   (c) is the virial of the six wall forces, sum F r = 3 P V (exact for frictionless flat
   walls; the identity behind the paper's Eq. 5), split between the axes: w_imp = F_i r_i /
   sum_j F_j r_j of the paper's law at impingement, 1/3 in the filled box (p 4 r_j r_k r_i =
   p V_box / 2 for every axis).  The offset in (b) is O((H/kappa)^2) kappa and only makes
   the start exact.

   Why this blend: it starts exactly on the paper's law (J, P, forces continuous at
   impingement) and ends exactly on the bulk asymptote; its volume J can be checked against
   the FEM's volume_ratio; and the pressure needed to fill the last free edges of the box
   is what the FEM shows: the ci runs' virial pressure 3 P V = sum F r, one step past
   impingement, lies 30-140 MPa above the paper's law while V is still 1-5 % below V_box.
   beta is dimensionless; it is a fit parameter (:func:`fit_extended`).

4. The deviator (optional: :func:`box_deviator`).  A filled box that is squeezed at
   unequal strain rates flows plastically: its faces carry t_i = P + s_i with the deviator
   s on the yield surface, |s| = sqrt(2/3) sy, along dev(de) (associated flow), so that
   the filled split is w_i = 1/3 + s_i / (3 P)                                  (d)
   (the virial sum is unchanged: s is traceless).  On the stage-4 runs (benchmarks/stage4,
   1:1:0.5 and 1:1:0.25 at strain 0.28-0.30) it takes the slow wall from +5-6 % to
   within 1 %, where a split of 1/3 cannot.  The FEM reaches the full deviator only about
   two steps of 0.02 after the box fills, so s builds up from the fill with the box's
   strain at a stiffness gamma G (elastic build-up would be gamma = 1, which overshoots the
   first filled steps): gamma is the law's second parameter, fitted with beta.

History and range: the law past impingement depends on the state at impingement (r_imp),
recorded once along a loading path and never re-entered (loading only; unloading is outside
its range).  It needs all three wall pairs (a closed box); with a missing pair it returns
nan past impingement.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize

from .truncated_sphere import (
    _solve_increasing,
    mean_pressure,
    model_limit,
    solve_contacts,
    truncated_sphere_volume,
    wall_response,
)

__all__ = [
    "ExtendedFit",
    "ExtendedSolution",
    "ImpingementState",
    "box_forces",
    "box_volume_ratio",
    "bulk_asymptote_forces",
    "extended_forces",
    "extended_law_text",
    "extended_response",
    "extended_state",
    "fit_extended",
    "impingement_state",
    "linear_volumetric_pressure",
    "volumetric_pressure",
]

_AXES = np.eye(3)
#: Start of the beta fit; the ci preset's 16 runs give 0.37-0.45 per material.
BETA0 = 0.4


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


# -------------------------------------------------------------------- impingement state
@dataclass(frozen=True)
class ImpingementState:
    """The paper's law at impingement (batch shapes (...) and (..., 3)).

    r: half-widths at impingement; J = V/V0 and P (virial mean pressure) of the truncated
    sphere; weights w_i = F_i r_i / sum F_j r_j; void = J_box - J.
    """

    r: np.ndarray
    J: np.ndarray
    P: np.ndarray
    weights: np.ndarray
    void: np.ndarray


def impingement_state(
    r_imp: ArrayLike, R0: float, H: float, kappa: float, consistency: str = "first_order"
) -> ImpingementState:
    """State of the paper's law at the impingement half-widths r_imp (..., 3), all walls."""
    r = np.asarray(r_imp, float)
    sol = solve_contacts(r, R0, H, kappa, consistency=consistency, multiplicity=2, normals=_AXES)
    V0 = 4.0 * np.pi * R0**3 / 3.0
    J = truncated_sphere_volume(sol.R, r, sol.active, 2) / V0
    P = mean_pressure(sol.R, r, H, sol.active, 2)
    Fr = np.where(sol.active, sol.forces * r, 0.0)
    w = Fr / np.sum(Fr, axis=-1, keepdims=True)
    return ImpingementState(r, J, P, w, box_volume_ratio(r, R0) - J)


# ------------------------------------------------------------------------- the extended law
def _void_J(J_box, state, kappa, H, beta):
    """Root J of (a): J + v_imp exp(-(p(J) - p(J_imp)) / (beta H)) = J_box."""
    J_box = np.asarray(J_box, float)
    shape = np.broadcast_shapes(J_box.shape, state.J.shape)
    Jb = np.broadcast_to(J_box, shape)
    v0 = np.broadcast_to(state.void, shape)
    p_imp = volumetric_pressure(np.broadcast_to(state.J, shape), kappa)
    scale = beta * H

    def g(J):
        v = v0 * np.exp(-(volumetric_pressure(J, kappa) - p_imp) / scale)
        return J + v - Jb, 1.0 - v * _pressure_slope(J, kappa) / scale

    todo = np.isfinite(Jb) & (Jb > 0.0) & (v0 > 0.0)
    lo = np.full(shape, 1e-9)
    hi = np.where(todo, Jb, 1.0)
    x0 = np.clip(np.minimum(np.broadcast_to(state.J, shape), Jb), lo, hi)
    with np.errstate(over="ignore", invalid="ignore"):
        J, ok = _solve_increasing(g, lo, hi, x0, todo, 1e-15)
    return np.where(todo & ok, J, np.nan)


def box_deviator(
    r: ArrayLike,
    phi: ArrayLike,
    shear_modulus: float,
    yield_stress: float,
    J: ArrayLike,
    yield_measure: str = "kirchhoff",
) -> np.ndarray:
    """Deviatoric traction s_i (steps, 3), MPa, of the box along a path past impingement (d).

    ``r`` (steps, 3): half-widths of consecutive steps, the first at impingement; ``phi``
    and ``J`` (steps,) from (a).  The deviator builds up elastically with the box's
    logarithmic strain increments de_i = ln(r_i,prev / r_i), counted in proportion to the
    fill (the mean phi of the increment: a box with open edges does not confine), and is
    capped at the yield radius: s = 2 G dev(e) min(1, sqrt(2/3) sigma_y / |2 G dev(e)|),
    compression positive (the faster axis carries more).  sigma_y bounds the Kirchhoff
    stress J sigma (material.py's default: sigma_y / J in Cauchy terms) or the Cauchy one.
    Zero for equal strain rates (1:1:1).  Path-dependent: loading only, like the rest of
    the law past impingement.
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


def extended_forces(
    r: ArrayLike,
    state: ImpingementState,
    R0: float,
    kappa: float,
    H: float,
    beta: float,
    deviator: ArrayLike | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forces (..., 3) of the law past impingement at half-widths r, with J and phi (...).

    ``state`` from :func:`impingement_state` (broadcast against r); Eqs. (a)-(d) of the
    module docstring.  ``deviator``: the deviatoric traction s_i (..., 3) of (d), MPa
    (:func:`box_deviator`); without it the filled box carries the mean pressure alone on
    every face.
    """
    r = np.asarray(r, float)
    J, phi, P = extended_state(r, state, R0, kappa, H, beta)
    return box_forces(r, state, R0, J, phi, P, deviator), J, phi


def extended_state(
    r: ArrayLike, state: ImpingementState, R0: float, kappa: float, H: float, beta: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """J, the fill fraction phi and the mean pressure P (MPa) past impingement, Eqs. (a)-(c):
    they do not depend on the deviator (d), which only redistributes P over the faces."""
    r = np.asarray(r, float)
    J = _void_J(box_volume_ratio(r, R0), state, kappa, H, beta)
    v = box_volume_ratio(r, R0) - J
    phi = 1.0 - v / state.void
    P = volumetric_pressure(J, kappa) + (1.0 - phi) * (
        state.P - volumetric_pressure(state.J, kappa)
    )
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
    """Eq. (d): the faces' shares of 1.5 P J V0 / r, blended from the impingement weights
    to the filled box's (1/3 each, plus s_i / 3P with the deviator)."""
    V0 = 4.0 * np.pi * R0**3 / 3.0
    filled = np.full(np.shape(r), 1.0 / 3.0)
    if deviator is not None:
        filled = filled + np.asarray(deviator, float) / (3.0 * P[..., None])
    w = (1.0 - phi)[..., None] * state.weights + phi[..., None] * filled
    return w * (1.5 * P * J * V0)[..., None] / r


@dataclass(frozen=True)
class ExtendedSolution:
    """The extended law along a path (steps, 3): forces, J = V/V0, fill fraction phi (0
    before impingement), ``past`` (steps beyond the model's impingement) and ``limit`` (the
    :func:`model_limit` dict of the path).  Forces are nan where the law has no value."""

    forces: np.ndarray
    J: np.ndarray
    phi: np.ndarray
    past: np.ndarray
    limit: dict


def extended_response(
    d: ArrayLike,
    walls: ArrayLike,
    R0: float,
    H: float,
    kappa: float,
    beta: float,
    consistency: str = "first_order",
    yield_stress: float | None = None,
    shear_modulus: float | None = None,
    yield_measure: str = "kirchhoff",
) -> ExtendedSolution:
    """The paper's law up to impingement, the extended law past it, along a path d (steps, 3).

    The impingement point is found on the path by :func:`model_limit` (linear between steps,
    never re-entered); every step after it takes the extended law from that state.  With
    ``yield_stress`` and ``shear_modulus`` the box also carries the deviator (d) built up
    along the path (:func:`box_deviator`).
    """
    d = np.atleast_2d(np.asarray(d, float))
    walls = np.asarray(walls, bool)
    sol = wall_response(d, walls, R0, H, kappa, consistency=consistency)
    V0 = 4.0 * np.pi * R0**3 / 3.0
    r = np.where(walls, R0 - d, np.inf)
    before = np.logical_and.accumulate(sol.valid)
    F = np.where(before[:, None], sol.forces, np.nan)
    J = np.where(before, truncated_sphere_volume(sol.R, r, sol.active, 2) / V0, np.nan)
    phi = np.zeros(len(d))
    lim = model_limit(d, walls, R0, H, kappa, consistency, extrapolate=False)
    past = ~before
    if past.any() and lim["d"] is not None and walls.all():
        state = impingement_state(R0 - np.asarray(lim["d"], float), R0, H, kappa, consistency)
        Je, ph, P = extended_state(r[past], state, R0, kappa, H, beta)
        s = None
        if yield_stress is not None and shear_modulus is not None:
            # (d) along the path from impingement (phi = 0 there, J its J)
            rr = np.vstack([state.r[None, :], r[past]])
            s = box_deviator(
                rr,
                np.concatenate([[0.0], ph]),
                shear_modulus,
                yield_stress,
                np.concatenate([[state.J], Je]),
                yield_measure,
            )[1:]
        F[past] = box_forces(r[past], state, R0, Je, ph, P, s)
        J[past], phi[past] = Je, ph
    return ExtendedSolution(F, J, phi, past, lim)


# ------------------------------------------------------------------------------------ fit
@dataclass(frozen=True)
class ExtendedFit:
    """beta (and H when fitted) of the extended law; relative residuals (F_model - F_FEM) /
    F_FEM over the fitted points.  ``max_rel_error_past`` is the target quantity (<= 5 %)."""

    beta: float
    H: float
    fit_H: bool
    stderr: dict[str, float]
    #: the deviator's build-up stiffness as a fraction of G (None: no deviator fitted)
    n_points: int
    rel_rms: float
    n_points_past: int
    rel_rms_past: float
    max_rel_error_past: float
    run_names: tuple[str, ...] = ()
    max_rel_error_past_per_run: tuple[float, ...] = field(default=())
    gamma: float | None = None


def _points(run, sol, fit_H, force_floor):
    """(steps, 3) mask: existing walls with FEM force above the floor; past impingement only
    unless H is fitted too."""
    m = run.walls[None, :] & (run.F > force_floor)
    return m if fit_H else m & sol.past[:, None]


def fit_extended(
    runs: Sequence,
    R0: float,
    kappa: float,
    H: float | None = None,
    *,
    beta0: float = BETA0,
    consistency: str = "first_order",
    force_floor: float = 1.0,
    yield_stress: float | None = None,
    shear_modulus: float | None = None,
    yield_measure: str = "kirchhoff",
) -> ExtendedFit:
    """Fit beta (H given: points past impingement) or (H, beta) (H None: every point),
    and with ``yield_stress`` and ``shear_modulus`` (the material's G) also gamma, the
    deviator's build-up stiffness gamma G (:func:`box_deviator`, in (1e-3, 1]).

    Residuals are relative, (F_model - F_FEM) / F_FEM, over walls carrying more than
    ``force_floor`` N in the FEM: past impingement the forces grow by an order of magnitude,
    and the target is a relative error.  Raises ValueError without usable points.
    """
    runs = list(runs)
    fit_H = H is None
    H_start = float(np.median([_crude_H(r, R0) for r in runs])) if fit_H else float(H)

    with_dev = yield_stress is not None and shear_modulus is not None
    nH = 1 if fit_H else 0

    def unpack(p):
        Hh = float(p[0]) if fit_H else H_start
        gamma = float(np.exp(p[nH + 1])) if with_dev else None
        return Hh, float(np.exp(p[nH])), gamma

    def solutions(p):
        Hh, b, gamma = unpack(p)
        G = None if gamma is None else gamma * shear_modulus
        return [
            extended_response(
                r.d, r.walls, R0, Hh, kappa, b, consistency, yield_stress, G, yield_measure
            )
            for r in runs
        ]

    x0 = ([H_start] if fit_H else []) + [np.log(beta0)] + ([np.log(0.3)] if with_dev else [])
    masks = [_points(r, s, fit_H, force_floor) for r, s in zip(runs, solutions(x0), strict=True)]
    if sum(int(m.sum()) for m in masks) <= len(x0):
        raise ValueError("too few points past impingement to fit the extended law")

    def fun(p):
        out = [
            _relative(s.forces, r.F)[m] for r, s, m in zip(runs, solutions(p), masks, strict=True)
        ]
        res = np.concatenate(out)
        return np.where(np.isfinite(res), res, 10.0)

    lb = ([0.0] if fit_H else []) + [np.log(1e-3)] + ([np.log(1e-3)] if with_dev else [])
    ub = ([np.inf] if fit_H else []) + [np.log(1e3)] + ([0.0] if with_dev else [])
    sol = optimize.least_squares(fun, x0, bounds=(lb, ub), xtol=1e-12, ftol=1e-12, gtol=1e-12)
    Hf, beta, gamma = unpack(sol.x)
    dof = max(sol.fun.size - len(x0), 1)
    cov = float(np.sum(sol.fun**2)) / dof * np.linalg.pinv(sol.jac.T @ sol.jac)
    se = np.sqrt(np.diag(cov))
    stderr = {"beta": float(beta * se[nH])}  # d beta = beta d(ln beta)
    stderr["H"] = float(se[0]) if fit_H else float("nan")
    if with_dev:
        stderr["gamma"] = float(gamma * se[nH + 1])
    sols = solutions(sol.x)
    past_rel, per_run = [], []
    for r, s in zip(runs, sols, strict=True):
        m = r.walls[None, :] & (r.F > force_floor) & s.past[:, None]
        rel = _relative(s.forces, r.F)[m]
        past_rel.append(rel)
        per_run.append(float(np.max(np.abs(rel))) if rel.size else float("nan"))
    past_all = np.concatenate(past_rel)
    return ExtendedFit(
        beta=beta,
        H=Hf,
        fit_H=fit_H,
        stderr=stderr,
        n_points=int(sol.fun.size),
        rel_rms=float(np.sqrt(np.mean(sol.fun**2))),
        n_points_past=int(past_all.size),
        rel_rms_past=float(np.sqrt(np.mean(past_all**2))) if past_all.size else float("nan"),
        max_rel_error_past=float(np.max(np.abs(past_all))) if past_all.size else float("nan"),
        run_names=tuple(r.name for r in runs),
        max_rel_error_past_per_run=tuple(per_run),
        gamma=gamma,
    )


def _relative(model, fem):
    """(model - fem) / fem where fem > 0, else nan."""
    out = np.full(np.shape(fem), np.nan)
    np.divide(model - fem, fem, out=out, where=fem > 0.0)
    return out


def _crude_H(run, R0):
    r = R0 - run.d
    load = run.walls & (run.d > 0.01 * R0) & (run.d < 0.1 * R0) & (run.F > 0.0)
    vals = run.F[load] / (np.pi * (R0**2 - r[load] ** 2))
    return float(np.median(vals)) if vals.size else 100.0


def extended_law_text() -> str:
    """How a DEM code evaluates the law past impingement (this module's Eqs. a-d)."""
    return (
        "Past impingement (beyond the paper; sphere_triax.analysis.past_impingement). Needs "
        "the three wall pairs (box half-widths r_i, V_box = 8 r_x r_y r_z, V0 = 4 pi R0^3/3, "
        "J_box = V_box/V0) and a history variable: the half-widths r_imp at the first "
        "impingement (recorded once; loading only). At r_imp evaluate the truncated-sphere "
        "law: J_imp = V/V0 (Eqs. 2-3), P_imp = sum over the six walls F_i r_i / (3 V), "
        "w_i = F_i r_i / sum_j F_j r_j, v_imp = J_box(r_imp) - J_imp. Volumetric law "
        "p(J) = kappa/2 (1/J - J) (neo-Hookean, the FEM material; not the linear Eq. 6). At "
        "the current r: solve J + v_imp exp(-(p(J) - p(J_imp))/(beta H)) = J_box for J in "
        "(0, J_box) (left side increasing in J: bisection or safeguarded Newton); "
        "v = J_box - J, phi = 1 - v/v_imp; P = p(J) + (1 - phi)(P_imp - p(J_imp)); "
        "F_i = ((1 - phi) w_i + phi (1/3 + s_i/(3 P))) 3 P J V0 / (2 r_i) on each wall of "
        "axis i. Deviator s (second history variable, the strain e_i, 0 at impingement): per "
        "increment e_i += ln(r_i,prev/r_i) (phi_prev + phi)/2; s_trial = 2 gamma G (e - "
        "mean(e)); s = s_trial min(1, sqrt(2/3) yield_stress / (J |s_trial|)); without gamma "
        "s = 0. Limit (box filled, phi -> 1): F_i = (p(J_box) + s_i) 4 r_j r_k."
    )
