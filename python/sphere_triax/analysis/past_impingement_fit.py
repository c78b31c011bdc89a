"""The fit of the extended law past impingement (analysis/past_impingement.py): A, b and
gamma of the void term by least squares over the FE points past the onset, with their
standard errors, and the law as one text for the DEM files. Units: mm, N, MPa."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from .past_impingement import (
    GAMMA0,
    VOID_AMPLITUDE0,
    VOID_PRESSURE_SCALE0,
    extended_response,
)

__all__ = ["ExtendedFit", "extended_law_text", "fit_extended"]


# ------------------------------------------------------------------------------------ fit
@dataclass(frozen=True)
class ExtendedFit:
    """A, b, gamma (and H when fitted) of the extended law with standard errors (``stderr``
    by name; gamma None: no deviator fitted); relative residuals (F_model - F_FEM) / F_FEM
    over the fitted points.  ``max_rel_error_past`` is the target quantity (<= 5 %); per
    run also the onset strain and its rule (:func:`find_onset`) and the model's impingement
    strain."""

    void_amplitude: float
    void_pressure_scale: float
    gamma: float | None
    H: float
    fit_H: bool
    stderr: dict[str, float]
    n_points: int
    rel_rms: float
    n_points_past: int
    rel_rms_past: float
    max_rel_error_past: float
    run_names: tuple[str, ...] = ()
    max_rel_error_past_per_run: tuple[float, ...] = field(default=())
    onset_strain_per_run: tuple[float | None, ...] = field(default=())
    onset_rule_per_run: tuple[str | None, ...] = field(default=())
    impingement_strain_per_run: tuple[float | None, ...] = field(default=())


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
    start: tuple[float, float, float] = (VOID_AMPLITUDE0, VOID_PRESSURE_SCALE0, GAMMA0),
    consistency: str = "first_order",
    force_floor: float = 1.0,
    yield_stress: float | None = None,
    shear_modulus: float | None = None,
    yield_measure: str = "kirchhoff",
) -> ExtendedFit:
    """Fit A and b (H given: points past impingement) or (H, A, b) (H None: every point),
    and with ``yield_stress`` and ``shear_modulus`` (the material's G) also gamma, the
    deviator's build-up stiffness gamma G (:func:`box_deviator`).

    ``start``: (A, b, gamma) to start from.  Bounds: A in (1e-3, 10), b in (1e-2, 3), gamma
    in (1e-3, 1), fitted in log space.  Residuals are relative, (F_model - F_FEM) / F_FEM,
    over walls carrying more than ``force_floor`` N in the FEM: past impingement the forces
    grow by an order of magnitude, and the target is a relative error.  Raises ValueError
    without usable points.
    """
    runs = list(runs)
    fit_H = H is None
    H_start = float(np.median([_crude_H(r, R0) for r in runs])) if fit_H else float(H)
    with_dev = yield_stress is not None and shear_modulus is not None
    nH = 1 if fit_H else 0

    def unpack(p):
        Hh = float(p[0]) if fit_H else H_start
        A, b = np.exp(p[nH : nH + 2])
        gamma = float(np.exp(p[nH + 2])) if with_dev else None
        return Hh, float(A), float(b), gamma

    def solutions(p):
        Hh, A, b, gamma = unpack(p)
        G = None if gamma is None else gamma * shear_modulus
        return [
            extended_response(
                r.d, r.walls, R0, Hh, kappa, A, b, consistency, yield_stress, G, yield_measure
            )
            for r in runs
        ]

    logs = np.log(start if with_dev else start[:2])
    x0 = np.concatenate([[H_start] if fit_H else [], logs])
    masks = [_points(r, s, fit_H, force_floor) for r, s in zip(runs, solutions(x0), strict=True)]
    if sum(int(m.sum()) for m in masks) <= len(x0):
        raise ValueError("too few points past impingement to fit the extended law")

    def fun(p):
        out = [
            _relative(s.forces, r.F)[m] for r, s, m in zip(runs, solutions(p), masks, strict=True)
        ]
        res = np.concatenate(out)
        return np.where(np.isfinite(res), res, 10.0)

    lb = np.log([1e-3, 1e-2, 1e-3][: len(logs)])
    ub = np.log([10.0, 3.0, 1.0][: len(logs)])
    lb = np.concatenate([[0.0] if fit_H else [], lb])
    ub = np.concatenate([[np.inf] if fit_H else [], ub])
    sol = optimize.least_squares(fun, x0, bounds=(lb, ub), xtol=1e-12, ftol=1e-12, gtol=1e-12)
    Hf, A, b, gamma = unpack(sol.x)
    dof = max(sol.fun.size - len(x0), 1)
    cov = float(np.sum(sol.fun**2)) / dof * np.linalg.pinv(sol.jac.T @ sol.jac)
    se = np.sqrt(np.diag(cov))
    # d x = x d(ln x) for the parameters fitted in log space
    stderr = {
        "H": float(se[0]) if fit_H else float("nan"),
        "void_amplitude": float(A * se[nH]),
        "void_pressure_scale": float(b * se[nH + 1]),
    }
    if with_dev:
        stderr["gamma"] = float(gamma * se[nH + 2])
    sols = solutions(sol.x)
    past_rel, per_run = [], []
    for r, s in zip(runs, sols, strict=True):
        m = r.walls[None, :] & (r.F > force_floor) & s.past[:, None]
        rel = _relative(s.forces, r.F)[m]
        past_rel.append(rel)
        per_run.append(float(np.max(np.abs(rel))) if rel.size else float("nan"))
    past_all = np.concatenate(past_rel)
    return ExtendedFit(
        void_amplitude=A,
        void_pressure_scale=b,
        gamma=gamma,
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
        onset_strain_per_run=tuple(None if s.onset is None else s.onset["strain"] for s in sols),
        onset_rule_per_run=tuple(None if s.onset is None else s.onset["rule"] for s in sols),
        impingement_strain_per_run=tuple(s.limit["strain"] for s in sols),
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
    """How a DEM code evaluates the law past impingement (this module's Eqs. a-c, 4, 6)."""
    return (
        "Past impingement (beyond the paper; sphere_triax.analysis.past_impingement). Needs "
        "the three wall pairs (box half-widths r_i, V_box = 8 r_x r_y r_z, V0 = 4 pi R0^3/3, "
        "J_box = V_box/V0) and parameters A (void_amplitude), b (void_pressure_scale), gamma; "
        "volumetric law p(J) = kappa/2 (1/J - J) (neo-Hookean, the FEM material; not the "
        "linear Eq. 6). Box confinement (a), every step past the onset: solve J_c + A "
        "exp(-p(J_c)/(b H)) = J_box for J_c in (0, J_box) (left side increasing in J_c: "
        "bisection or safeguarded Newton); P_c = p(J_c). Onset (history variable: the "
        "half-widths r_on, recorded once, never re-entered; loading only): along the loading, "
        "from half the model's impingement strain s_imp (strain = max_i (R0 - r_i)/R0; "
        "s_imp is where the truncated-sphere law of this file stops being valid on the path), "
        "the first state where P_c exceeds the truncated-sphere law's virial pressure P = "
        "sum over the six walls F_i r_i / (3 V) (V from Eqs. 2-3), the difference "
        "interpolated linearly between loading steps; at the latest the impingement itself. "
        "(On the calibrated runs P_c stays below P from the start of loading to the window, "
        "so a DEM code that does not know s_imp in advance may test from the start.) Until "
        "the onset use the truncated-sphere law unchanged. At r_on evaluate it once: J_on = "
        "V/V0, P_on = sum F_i r_i / (3 V), w_i = F_i r_i / sum_j F_j r_j; and from (a) J_c,on "
        "at J_box(r_on) and the void v_on = J_box(r_on) - J_c,on. Past the onset, at the "
        "current r: v = J_box - J_c, phi = 1 - v/v_on; P = P_c + (1 - phi)(P_on - "
        "p(J_c,on)); F_i = ((1 - phi) w_i + phi (1/3 + s_i/(3 P))) 3 P J_c V0 / (2 r_i) on "
        "each wall of axis i. Deviator s (second history variable, the strain e_i, 0 at the "
        "onset): per increment e_i += ln(r_i,prev/r_i) (phi_prev + phi)/2; s_trial = 2 "
        "gamma G (e - mean(e)), G = E/(2(1 + nu)); s = s_trial min(1, sqrt(2/3) "
        "yield_stress / (J_c |s_trial|)). Limit (box filled, phi -> 1): F_i = (p(J_box) + "
        "s_i) 4 r_j r_k."
    )
