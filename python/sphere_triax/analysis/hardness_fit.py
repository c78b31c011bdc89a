"""Least-squares fit of the truncated-sphere hardness to FEM force-displacement curves.

Units: mm, N, MPa throughout.

A *run* is one FEM loading: per step the inward wall displacements ``d`` (steps, 3) (both walls
of axis i move by d_i, so r_i = R0 - d_i), the full-particle contact forces ``F`` (steps, 3) on
one wall of each pair (compressive positive), and which wall pairs exist ``walls`` (3,).

Points entering the fit (the paper's "entire deformation range prior to contact impingement",
Table 1): contact (step, axis) is used when

* the wall pair exists;
* the step lies before the first step at which the model (at the current parameters) has
  impinging contacts or no solution -- once left, the range is never re-entered;
* the contact is active in the model (r_i < R) or carries FEM force above ``force_tol`` (so a
  fixed wall pressed by the FEM particle but not yet by the model still counts as an error);
* optionally, the engineering strain max_i d_i / R0 (total closure 2 d_i over diameter 2 R0)
  does not exceed ``max_strain``.

Because the point set depends on the parameters, it is held fixed during each least-squares
solve and updated between solves until it no longer changes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, stats

from sphere_triax.curves import Curves

from .model_limit import engineering_strain
from .truncated_sphere import StrainDependentHardness, wall_response

__all__ = [
    "HardnessFit",
    "Run",
    "VariantFit",
    "fit_hardness",
    "fit_hardness_variant",
    "fit_points",
    "predict_forces",
]

_MAX_OUTER = 20


@dataclass(frozen=True)
class Run:
    """One FEM loading: d (steps, 3) [mm], F (steps, 3) [N], walls (3,) bool.

    ``columns``: the run's other curve columns, one value per step (e.g. volume_ratio, and
    A_x, A_y, A_z, the contact area per wall in mm^2, where the curves have them).
    """

    d: np.ndarray
    F: np.ndarray
    walls: np.ndarray
    name: str = ""
    columns: Mapping[str, np.ndarray] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        d = np.atleast_2d(np.asarray(self.d, float))
        F = np.atleast_2d(np.asarray(self.F, float))
        walls = np.asarray(self.walls, bool).reshape(3)
        if d.shape != F.shape or d.shape[-1] != 3:
            raise ValueError(f"run {self.name!r}: d {d.shape} and F {F.shape} must be (steps, 3)")
        object.__setattr__(self, "d", d)
        object.__setattr__(self, "F", F)
        object.__setattr__(self, "walls", walls)
        cols = {k: np.asarray(v) for k, v in self.columns.items()}
        short = sorted(k for k, v in cols.items() if v.shape[:1] != d.shape[:1])
        if short:
            raise ValueError(f"run {self.name!r}: columns {short} do not have {len(d)} rows")
        object.__setattr__(self, "columns", cols)

    @classmethod
    def from_curves(cls, curves: Curves, walls: Sequence[bool], name: str = "") -> Run:
        return cls(curves.d, curves.F, np.asarray(walls, bool), name, curves.columns)

    def strain(self, R0: float) -> np.ndarray:
        """Engineering strain max_i d_i / R0 over the existing wall pairs, per step."""
        return engineering_strain(self.d, self.walls, R0)


# --------------------------------------------------------------------------- model and points
def predict_forces(run: Run, R0: float, kappa: float, H, consistency: str = "first_order"):
    """Model solution (``ContactSolution``) along a run for hardness H (float or variant)."""
    return wall_response(run.d, run.walls, R0, H, kappa, consistency=consistency)


def fit_points(
    run: Run, solution, R0: float, max_strain: float | None = None, force_tol: float = 0.0
) -> np.ndarray:
    """(steps, 3) mask of the contacts that enter the fit (see the module docstring)."""
    in_range = np.logical_and.accumulate(solution.valid)
    if max_strain is not None:
        in_range &= run.strain(R0) <= max_strain
    touching = solution.active | (run.F > force_tol)
    return run.walls[None, :] & in_range[:, None] & touching


def _residuals(runs, masks, R0, kappa, hardness, consistency):
    parts = []
    for run, mask in zip(runs, masks, strict=True):
        sol = predict_forces(run, R0, kappa, hardness, consistency)
        parts.append((sol.forces - run.F)[mask])
    return parts


def _masks(runs, R0, kappa, hardness, consistency, max_strain, force_tol):
    return [
        fit_points(
            run, predict_forces(run, R0, kappa, hardness, consistency), R0, max_strain, force_tol
        )
        for run in runs
    ]


def _least_squares_with_points(
    runs, x0, make_hardness, R0, kappa, consistency, max_strain, force_tol, bounds
):
    """Alternate least-squares solves (fixed point set) and point-set updates until stable.

    Returns (solution, the point set that solution was computed on, converged): when the set
    does not settle, the newer set is not returned, so that every count and RMS describes the
    points of the final solve.
    """
    x = np.asarray(x0, float)
    masks = _masks(runs, R0, kappa, make_hardness(x), consistency, max_strain, force_tol)
    for _ in range(_MAX_OUTER):
        if sum(int(m.sum()) for m in masks) <= len(x):
            raise ValueError("too few fit points (check walls, max_strain and the curves)")

        def fun(p, masks=masks):
            res = _residuals(runs, masks, R0, kappa, make_hardness(p), consistency)
            out = np.concatenate(res)
            return np.where(np.isfinite(out), out, 1e6)  # a point that lost its solution

        sol = optimize.least_squares(
            fun, x, bounds=bounds, x_scale="jac", method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12
        )
        x = sol.x
        new = _masks(runs, R0, kappa, make_hardness(x), consistency, max_strain, force_tol)
        if all(np.array_equal(a, b) for a, b in zip(new, masks, strict=True)):
            return sol, masks, True
        solved_on, masks = masks, new
    return sol, solved_on, False


def _jacobian_stats(sol, confidence):
    m, p = sol.jac.shape
    dof = m - p
    s2 = float(np.sum(sol.fun**2)) / dof
    cov = s2 * np.linalg.pinv(sol.jac.T @ sol.jac)
    se = np.sqrt(np.diag(cov))
    t = stats.t.ppf(0.5 + confidence / 2.0, dof)
    return cov, se, t


def _initial_hardness(runs, R0):
    """Crude H from F / (pi (R0^2 - r^2)) over clearly loaded contacts (R ~ R0)."""
    ratios = []
    for run in runs:
        r = R0 - run.d
        load = run.walls & (run.d > 0.01 * R0) & (run.F > 0.0)
        ratios.append(run.F[load] / (np.pi * (R0**2 - r[load] ** 2)))
    ratios = np.concatenate(ratios) if ratios else np.array([])
    return float(np.median(ratios)) if ratios.size else 100.0


def _per_run_rms(runs, masks, R0, kappa, hardness, consistency):
    res = _residuals(runs, masks, R0, kappa, hardness, consistency)
    rms = np.array([np.sqrt(np.mean(r**2)) if r.size else np.nan for r in res])
    return rms, np.array([r.size for r in res])


# ----------------------------------------------------------------------------- constant H
@dataclass(frozen=True)
class HardnessFit:
    """Constant-hardness fit (the paper's Table 1 quantity).

    ``stderr``/``ci_jacobian``: from J^T J and the residual variance (t quantile);
    ``ci_bootstrap``: percentile interval of H refitted on runs resampled with replacement.
    """

    H: float
    rms: float
    rms_per_run: np.ndarray
    n_points: int
    n_points_per_run: np.ndarray
    stderr: float
    ci_jacobian: tuple[float, float]
    ci_bootstrap: tuple[float, float]
    bootstrap_H: np.ndarray
    confidence: float
    consistency: str
    max_strain: float | None
    points_converged: bool
    masks: list[np.ndarray] = field(repr=False)
    run_names: tuple[str, ...] = ()


def _fit_constant(runs, R0, kappa, H0, consistency, max_strain, force_tol):
    return _least_squares_with_points(
        runs,
        [H0],
        lambda p: float(p[0]),
        R0,
        kappa,
        consistency,
        max_strain,
        force_tol,
        bounds=([0.0], [np.inf]),
    )


def fit_hardness(
    runs: Sequence[Run],
    R0: float,
    kappa: float,
    *,
    consistency: str = "first_order",
    max_strain: float | None = None,
    force_tol: float = 0.0,
    H0: float | None = None,
    confidence: float = 0.95,
    n_bootstrap: int = 200,
    seed: int = 0,
) -> HardnessFit:
    """Fit one hardness H to all active contacts of all runs before impingement.

    The bootstrap resamples whole runs (loadings), the natural unit of independence here:
    residuals along one curve are strongly correlated, so the Jacobian interval, which
    assumes independent residuals, is optimistic.  With a single run the bootstrap interval
    degenerates to (H, H).  ``seed`` makes it reproducible.
    """
    runs = list(runs)
    H0 = _initial_hardness(runs, R0) if H0 is None else float(H0)
    sol, masks, converged = _fit_constant(runs, R0, kappa, H0, consistency, max_strain, force_tol)
    H = float(sol.x[0])
    _, se, t = _jacobian_stats(sol, confidence)
    rms_runs, n_runs = _per_run_rms(runs, masks, R0, kappa, H, consistency)

    rng = np.random.default_rng(seed)
    # resampled from the runs in name order, so that the interval does not depend on the
    # order the run folders were given in (the names are unique: analysis.runs)
    canonical = sorted(runs, key=lambda r: r.name)
    boot = []
    for _ in range(n_bootstrap if len(runs) > 1 else 0):
        sample = [canonical[i] for i in rng.integers(0, len(runs), len(runs))]
        try:
            b = _fit_constant(sample, R0, kappa, H, consistency, max_strain, force_tol)[0]
        except ValueError:  # a resample without usable points
            continue
        boot.append(float(b.x[0]))
    boot = np.array(boot)
    alpha = 100.0 * (1.0 - confidence) / 2.0
    ci_boot = (
        (float(np.percentile(boot, alpha)), float(np.percentile(boot, 100.0 - alpha)))
        if boot.size
        else (H, H)
    )
    return HardnessFit(
        H=H,
        rms=float(np.sqrt(np.mean(sol.fun**2))),
        rms_per_run=rms_runs,
        n_points=int(sol.fun.size),
        n_points_per_run=n_runs,
        stderr=float(se[0]),
        ci_jacobian=(H - t * float(se[0]), H + t * float(se[0])),
        ci_bootstrap=ci_boot,
        bootstrap_H=boot,
        confidence=confidence,
        consistency=consistency,
        max_strain=max_strain,
        points_converged=converged,
        masks=masks,
        run_names=tuple(run.name for run in runs),
    )


# ------------------------------------------------------------------- strain-dependent H
@dataclass(frozen=True)
class VariantFit:
    """Fit of H(delta) = H_inf (a exp(-b delta/R0) + 1); stderr is nan for fixed parameters."""

    H_inf: float
    a: float
    b: float
    free: tuple[str, ...]
    stderr: dict[str, float]
    covariance: np.ndarray
    rms: float
    rms_per_run: np.ndarray
    n_points: int
    n_points_per_run: np.ndarray
    consistency: str
    max_strain: float | None
    points_converged: bool
    masks: list[np.ndarray] = field(repr=False)

    @property
    def hardness(self) -> StrainDependentHardness:
        return StrainDependentHardness(self.H_inf, self.a, self.b)


def fit_hardness_variant(
    runs: Sequence[Run],
    R0: float,
    kappa: float,
    *,
    fit_shape: bool = True,
    a: float = 1.75,
    b: float = 4.4,
    H_inf0: float | None = None,
    consistency: str = "first_order",
    max_strain: float | None = None,
    force_tol: float = 0.0,
) -> VariantFit:
    """Fit the strain-dependent hardness variant to the same points as :func:`fit_hardness`.

    fit_shape=True: H_inf, a, b all free (a, b start from the given values; bounds
    H_inf > 0, a >= -1 so that H stays >= 0, b >= 0).  fit_shape=False: only H_inf, with
    (a, b) fixed at the given values (e.g. the MDR defaults 1.75, 4.4).
    """
    runs = list(runs)
    if H_inf0 is None:
        # the crude estimate sees contacts at moderate indentation, where exp(-b delta/R0) ~ 0.5
        H_inf0 = _initial_hardness(runs, R0) / (1.0 + 0.5 * max(a, 0.0))
    if fit_shape:
        free = ("H_inf", "a", "b")
        x0, bounds = [H_inf0, a, b], ([0.0, -1.0, 0.0], [np.inf, np.inf, np.inf])

        def make(p):
            return StrainDependentHardness(float(p[0]), float(p[1]), float(p[2]))
    else:
        free = ("H_inf",)
        x0, bounds = [H_inf0], ([0.0], [np.inf])

        def make(p):
            return StrainDependentHardness(float(p[0]), a, b)

    sol, masks, converged = _least_squares_with_points(
        runs, x0, make, R0, kappa, consistency, max_strain, force_tol, bounds
    )
    hard = make(sol.x)
    cov, se, _ = _jacobian_stats(sol, 0.95)
    stderr = {k: float("nan") for k in ("H_inf", "a", "b")}
    stderr.update({k: float(s) for k, s in zip(free, se, strict=True)})
    rms_runs, n_runs = _per_run_rms(runs, masks, R0, kappa, hard, consistency)
    return VariantFit(
        H_inf=hard.H_inf,
        a=hard.a,
        b=hard.b,
        free=free,
        stderr=stderr,
        covariance=cov,
        rms=float(np.sqrt(np.mean(sol.fun**2))),
        rms_per_run=rms_runs,
        n_points=int(sol.fun.size),
        n_points_per_run=n_runs,
        consistency=consistency,
        max_strain=max_strain,
        points_converged=converged,
        masks=masks,
    )
