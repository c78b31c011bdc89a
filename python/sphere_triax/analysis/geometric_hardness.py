r"""A hardness that follows the contact geometry (beyond the paper).

The constant-H law misses two trends the FEM shows (analysis/assumptions.py and the
residuals F_FEM / F_model): small contacts are harder than large ones (the ratio falls
from about 1.25 at a/R = 0.3 to about 0.9 at a/R = 0.6), and a contact flanked by large
neighbours is harder still (1:1:0.25, slow z wall: up to 1.56), which is the overlap of
the plastic zones that the paper names as the reason for coalescence. Per contact i,

.. math::

    H_i = H_0 \, (a_i / R)^{-q} \, \tanh\bigl(a_i / (x_0 R)\bigr) \,
          \bigl(1 + c\,\omega_i^{m}\bigr) \, e^{b g_i}, \qquad
    \omega_i = \sum_{j \ne i} (a_j / r_i)^2, \qquad
    g_i = u_i^2 - \langle u^2 \rangle, \quad u_i = x_i - \langle x \rangle,

with a_i = sqrt(R^2 - r_i^2) the radius of contact disc i, and r_i its distance from the
centre: a_j / r_i -> 1 as the disc of a neighbouring wall j reaches the plane of wall i
(impingement), so omega measures how close the neighbours' plastic zones have come. The
tanh is the onset of full plasticity: a small contact is elastic-plastic, its mean pressure
grows with a (linearly in the Hertz regime, logarithmically in Johnson's cavity model),
which the constant law misses most for E / sy = 50 (sy 200: at strain 0.01 the FEM force
is half the constant law's).

The last factor (:func:`odd_contact`; x_i = a_i / R, <.> the mean over the three axes,
x = 0 for a missing or inactive wall) is the neighbours' contact sizes.  With the first
four factors alone (b = 0) the residuals F_FEM / F_model of sy 200, nu 0.3 were left,
past the onset (strain > 0.07), in a pattern set by the loading, not by a_i / R: in
1:0.5:0.5 the fast x wall 1.02-1.08 and the two slow walls 0.95-0.99; in 1:1:0.25 the two
fast walls 0.94-1.00 and the slow z wall 1.00-1.24 (26 % of the squared error, the largest
part; the x wall of 1:0.5:0.5 21 %); 1:1:0.5 and 1:1:1 0.98-1.08.  The contact that
differs from the other two -- the largest in 1:0.5:0.5, the smallest in 1:1:0.25 -- is
harder, the two alike are softer: g_i is
+2 delta^2 / 9 for the odd contact and -delta^2 / 9 for each of the pair (delta their
difference in a / R), 0 for 1:1:1 and sums to 0 over the axes.  It depends on a_i / R
and the neighbours' a_j / R only (pure geometry, bounded: -1/6 <= g <= 2/9), fits to
b = 7.6-8.9 in all four materials, and takes the RMS ratio to the constant law, on the
same points, from 0.453 / 0.430 / 0.571 / 0.529 (b = 0) to 0.325 / 0.319 / 0.366 / 0.356
for (sy, nu) = (100, 0.3), (100, 0.4), (200, 0.3), (200, 0.4) (paper preset, the 16
confined runs of ``sphere-triax study paper``; benchmarks/results/paper_preset/table1.md).
Fitted on three loadings, it predicts the fourth with a pooled held-out ratio of 0.348 /
0.351 / 0.424 / 0.399 (benchmarks/geometric_hardness_loo.py, results/geometric_hardness.md).
Tried on those curves in exploration scripts that are not kept, and not adopted: Johnson's
logarithmic onset min(1, 1 + k ln(a / (x_0 R))) in place of the tanh (0.425 / 0.405 /
0.533 / 0.490 without g; with g and m fixed at 4, six parameters, 0.294 / 0.292 / 0.322 /
0.313, but not the parameters above), with that onset other overlap measures in place of
omega (sum a_j^2 / R^2, the distance to impingement (a_i^2 + a_j^2) / R^2, the cavity-model
coalescence (a_i + a_j) / sqrt(r_i^2 + r_j^2), neighbour size ratios: none below 0.528 for
sy 200, nu 0.3), and g on ln a_i (0.323 / 0.318 / 0.360 / 0.346 with 1 + b g, but
unbounded as a_i -> 0); these with R held at the b = 0 law's states (which gives that law's
four ratios to 3 decimals), the kept law with the full fixed point.
Six parameters (H_0, q, c, m, x_0, b); x_0 = 0 and b = 0 leave the tanh and the odd-
contact factor out (factors 1), and q = c = x_0 = b = 0 is the paper's constant H.

H_i depends on R and R on the H_i (volume consistency, Eqs. 5-8 with per-contact H): a
fixed point, R from R0, converged when R changes by < 1e-12 R0 (3-5 passes: H enters R
only through H / kappa ~ 0.02); a state that does not settle in 50 passes is unsolved.
Units: mm, N, MPa.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .hardness_fit import HardnessFit, Run
from .truncated_sphere import ContactSolution, solve_contacts

__all__ = [
    "GeometricFit",
    "GeometricHardness",
    "fit_geometric_hardness",
    "geometric_response",
    "odd_contact",
]

_AXES = np.eye(3)
_MAX_PASSES = 50


@dataclass(frozen=True)
class GeometricHardness:
    H0: float  # MPa, the hardness of a contact with a = R and no neighbours
    q: float = 0.0  # size exponent
    c: float = 0.0  # overlap amplitude
    m: float = 2.0  # overlap exponent
    x0: float = 0.0  # onset of full plasticity at a / R ~ x0 (0: no onset factor)
    b: float = 0.0  # odd-contact amplitude (0: no factor)

    def __call__(self, r: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Per-contact hardness for per-axis distances r (..., 3) and radius R (...)."""
        R = np.asarray(R, float)[..., None]
        a = np.sqrt(np.maximum(R**2 - r**2, 0.0))
        finite = np.isfinite(r)
        a = np.where(finite, a, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            omega = np.zeros_like(a)
            for i in range(3):
                for j in range(3):
                    if i != j:
                        omega[..., i] += np.where(finite[..., i], (a[..., j] / r[..., i]) ** 2, 0.0)
            x = np.maximum(a / R, 1e-3)
            size = x ** (-self.q)
            if self.x0 > 0.0:
                size = size * np.tanh(x / self.x0)
        H = self.H0 * size * (1.0 + self.c * omega**self.m)
        if self.b != 0.0:
            H = H * np.exp(self.b * odd_contact(a / R))
        return H


def odd_contact(x: np.ndarray) -> np.ndarray:
    """g_i = u_i^2 - mean_k u_k^2, u_i = x_i - mean_k x_k, over the three axes of x (..., 3).

    x = a / R per axis (0 for a missing or inactive wall).  g sums to 0 over the axes, is 0
    wherever the three contacts are equal, and in an axisymmetric state (two equal contacts,
    one different by delta) is +2 delta^2 / 9 for the odd contact and -delta^2 / 9 for each of
    the pair, whether the odd one is the largest (1:0.5:0.5) or the smallest (1:1:0.25).
    Bounded for 0 <= x <= 1: -1/6 <= g <= 2/9.
    """
    u = x - np.mean(x, axis=-1, keepdims=True)
    return u**2 - np.mean(u**2, axis=-1, keepdims=True)


def geometric_response(
    d: np.ndarray, walls, R0: float, law: GeometricHardness, kappa: float
) -> ContactSolution:
    """The truncated-sphere state with per-contact H_i from ``law`` (pairs of walls, as
    :func:`~sphere_triax.analysis.truncated_sphere.wall_response`)."""
    d = np.atleast_2d(np.asarray(d, float))
    walls = np.broadcast_to(np.asarray(walls, bool), d.shape)
    r = np.where(walls, R0 - d, np.inf)
    R = np.full(d.shape[:-1], R0)
    for _ in range(_MAX_PASSES):
        sol = solve_contacts(r, R0, law(r, R), kappa, multiplicity=2, normals=_AXES)
        # a state without a root (beyond the model) keeps its last R and stays unsolved
        R_new = np.where(np.isfinite(sol.R), sol.R, R)
        settled = np.abs(R_new - R) <= 1e-12 * R0
        if np.all(settled):
            return sol
        R = R_new
    # unsettled states (a hardness steep enough to make the fixed point oscillate) are
    # marked unsolved, like states without a root, rather than reported half-converged
    return dataclasses.replace(
        sol,
        solved=sol.solved & settled,
        forces=np.where(settled[..., None], sol.forces, np.nan),
        impingement_free=sol.impingement_free & settled,
    )


@dataclass(frozen=True)
class GeometricFit:
    law: GeometricHardness
    rms: float  # N, over the same (step, wall) points as the constant-H fit
    rms_constant: float  # N, the constant-H fit's on those points
    n_points: int

    @property
    def rms_ratio(self) -> float:
        """RMS over the constant law's; NaN when the constant law fits exactly (RMS 0)."""
        return self.rms / self.rms_constant if self.rms_constant > 0 else float("nan")


def fit_geometric_hardness(
    runs: Sequence[Run], R0: float, kappa: float, constant: HardnessFit
) -> GeometricFit:
    """Least squares of the six parameters on the constant-H fit's own points (its masks:
    before the model's impingement, active contacts), so that the two RMS compare alike."""
    runs = list(runs)
    masks = [np.asarray(m, bool) for m in constant.masks]

    def residuals(p):
        law = GeometricHardness(*p)
        out = []
        for run, mask in zip(runs, masks, strict=True):
            F = geometric_response(run.d, run.walls, R0, law, kappa).forces
            out.append((F - run.F)[mask])
        res = np.concatenate(out)
        return np.where(np.isfinite(res), res, 1e3)  # a state without a root: far off

    # start: the shape the paper preset's four materials fit to (q ~ 0.4-0.5, m ~ 3.5-4,
    # x0 ~ 0.15-0.2), b from 0; a start at q = c = 0 stalls on the flat m direction, and
    # one at b = 5 ends for sy 100, nu 0.3 in a worse minimum (x0 at its bound, ratio 0.367)
    start = [constant.H, 0.3, 0.03, 3.0, 0.15, 0.0]
    bounds = ([0.0, -3.0, 0.0, 0.5, 1e-3, -50.0], [20.0 * constant.H, 3.0, 10.0, 8.0, 5.0, 50.0])
    sol = least_squares(
        residuals, start, bounds=bounds, x_scale=[constant.H, 0.1, 0.05, 1.0, 0.1, 1.0]
    )
    return GeometricFit(
        law=GeometricHardness(*map(float, sol.x)),
        rms=float(np.sqrt(np.mean(sol.fun**2))),
        rms_constant=constant.rms,
        n_points=int(sol.fun.size),
    )
