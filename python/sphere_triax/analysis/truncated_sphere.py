"""Analytic truncated-sphere contact model of Frenning, Mater. Lett. 92 (2013) 365-368, Sec. 3.

Units: mm, N, MPa (= N/mm^2) throughout; forces come out in N because H [MPa] * area [mm^2].

The deformed particle is a sphere of radius ``R`` truncated by flat contact planes at distances
``r_i`` from its centre (Eqs. 1-3); every contact carries the pressure ``H`` (the hardness), and
``R`` follows from volume consistency between the contact pressures and the bulk modulus
``kappa`` (Eqs. 5-8).  Everything here is pure numpy and vectorised: ``r`` has shape
``(..., n)`` -- a leading batch of particle states (e.g. all load steps of all runs) and ``n``
contacts per state.

Contacts and ``multiplicity``
    ``r[..., i]`` is the distance from the particle centre to contact plane ``i``.  A full
    particle squeezed between pairs of opposing walls has two identical contacts per loaded
    axis; instead of repeating them (``r_x, r_x, r_y, r_y, r_z, r_z``, n = 6) one may pass the
    per-axis distances (shape ``(..., 3)``) with ``multiplicity=2``: every sum over contacts in
    the paper then counts each entry twice.  :func:`wall_response` does exactly that.  A missing
    wall is represented by ``r = inf`` (never active).

Derivations and notes on the printed equations
    * Eq. (4)+(1): with F_i = -H S_i r_hat_i the trace gives P = H/(3V) sum S_i r_i.  The
      printed Eq. (5), P = pi H/(3V) sum S_i r_i, carries an extra factor pi if
      S_i = pi (R^2 - r_i^2) as in Eq. (1).  Combining the corrected Eq. (5) with Eq. (6),
      P = kappa (1 - V/V0), V0 = 4 pi R0^3 / 3, and multiplying by V/V0 gives the *exact*
      consistency condition

          V/V0 (1 - V/V0) = (H/kappa) / (4 pi R0^3) sum S_i r_i
                          = (H/kappa) / (4 R0^3) sum (R^2 - r_i^2) r_i  =: eps(R).     (7')

      The printed Eq. (7) follows from the printed Eq. (5) and (6), i.e. it carries the same
      extra pi (it is right only if its S_i is read as R^2 - r_i^2).  Eqs. (9)-(11) are
      consistent with (7'), not with the printed (7): expanding (7') to first order in H/kappa,
      V/V0 = 1 - eps (Eq. 8), and inserting Eqs. (2)-(3) with n active contacts,

          V/V0 = [(4 - 2n) R^3 + 3 R^2 sum r_i - sum r_i^3] / (4 R0^3),

      gives  2 (n - 2) R^3 - (3 + H/kappa) sum r_i R^2 + 4 R0^3 + (1 + H/kappa) sum r_i^3 = 0,
      which divided by 2 (n - 2) is Eq. (9) with exactly the A, B of Eqs. (10)-(11).
    * Eq. (12) is the trigonometric root of the depressed cubic (R = A + y,
      y^3 - 3 A^2 y + 2 (B - A^3) = 0); it is the middle of the three real roots, the one that
      equals R0 in the undeformed state, and exists while 0 <= B/A^3 <= 2.
    * Exact condition: the physical branch of x (1 - x) = eps is x = (1 + sqrt(1 - 4 eps))/2
      = 1 - eps - eps^2 - ..., so first-order and exact radii differ by O((H/kappa)^2).
    * Strain-dependent hardness (beyond the paper): with per-contact H_i every H/kappa above is
      replaced by H_i/kappa inside the sums, i.e. the consistency uses sum H_i S_i r_i.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "CONSISTENCY_MODES",
    "ContactSolution",
    "StrainDependentHardness",
    "bulk_modulus",
    "cap_volume",
    "consistency_difference",
    "consistency_epsilon",
    "contact_forces",
    "impingement_free",
    "lateral_activation_distance",
    "mean_pressure",
    "solve_contacts",
    "strain_dependent_hardness",
    "truncated_sphere_radius",
    "truncated_sphere_volume",
    "wall_response",
]

CONSISTENCY_MODES = ("first_order", "exact")
_AXES = np.eye(3)
_PAIRED_AXES = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float
)


# --------------------------------------------------------------------------- material helpers
def bulk_modulus(young: ArrayLike, poisson: ArrayLike) -> np.ndarray:
    """kappa = E / (3 (1 - 2 nu)): the modulus that enters Eq. (6)."""
    return np.asarray(young, float) / (3.0 * (1.0 - 2.0 * np.asarray(poisson, float)))


@dataclass(frozen=True)
class StrainDependentHardness:
    """H(delta) = H_inf (a exp(-b delta / R0) + 1), delta = R0 - r_i per contact.

    Follows the yield-pressure law of the MDR model (Zunker & Kamrin 2024),
    pY = Y (1.75 exp(-4.4 delta/R) + 1), so that the hardness can fall from its
    small-indentation value H_inf (1 + a) towards H_inf as the contact flattens -- the paper
    notes (Sec. 4) that a constant H cannot capture this.  (a, b) are free fit parameters.
    """

    H_inf: float
    a: float = 1.75
    b: float = 4.4

    def __call__(self, r: ArrayLike, R0: float) -> np.ndarray:
        return strain_dependent_hardness(r, R0, self.H_inf, self.a, self.b)


def strain_dependent_hardness(
    r: ArrayLike, R0: float, H_inf: float, a: float = 1.75, b: float = 4.4
) -> np.ndarray:
    """Per-contact hardness of :class:`StrainDependentHardness`.

    delta = R0 - r_i is clipped at 0 (a wall beyond the initial surface, or a missing wall with
    r = inf, gets the undeformed-contact value H_inf (1 + a)).
    """
    delta = np.maximum(R0 - np.asarray(r, float), 0.0)
    return H_inf * (a * np.exp(-b * delta / R0) + 1.0)


# ------------------------------------------------------------------------------- geometry
def cap_volume(R: ArrayLike, r: ArrayLike) -> np.ndarray:
    """Volume of a spherical cap, Eq. (3): pi/3 (2 R^3 - 3 R^2 r + r^3)."""
    R = np.asarray(R, float)
    r = np.asarray(r, float)
    return np.pi / 3.0 * (2.0 * R**3 - 3.0 * R**2 * r + r**3)


def _default_active(r: np.ndarray, R: np.ndarray, active: ArrayLike | None) -> np.ndarray:
    if active is None:
        return r < R[..., None]
    return np.broadcast_to(np.asarray(active, bool), r.shape)


def truncated_sphere_volume(
    R: ArrayLike, r: ArrayLike, active: ArrayLike | None = None, multiplicity: ArrayLike = 1
) -> np.ndarray:
    """Particle volume, Eq. (2): sphere of radius R minus the caps of the active contacts.

    ``active`` defaults to r_i < R (a plane outside the sphere cuts nothing).
    """
    R = np.asarray(R, float)
    r = np.asarray(r, float)
    act = _default_active(r, R, active)
    caps = np.where(act, cap_volume(R[..., None], np.where(act, r, 0.0)), 0.0)
    return 4.0 * np.pi * R**3 / 3.0 - np.sum(caps * multiplicity, axis=-1)


def consistency_epsilon(
    R: ArrayLike,
    r: ArrayLike,
    R0: float,
    H_over_kappa: ArrayLike,
    active: ArrayLike | None = None,
    multiplicity: ArrayLike = 1,
) -> np.ndarray:
    """eps = (1/(4 R0^3)) sum (H_i/kappa) (R^2 - r_i^2) r_i = P V / (kappa V0).

    The right-hand side of the (corrected) consistency condition (7'); Eq. (8) reads
    V/V0 = 1 - eps.
    """
    R = np.asarray(R, float)
    r = np.asarray(r, float)
    act = _default_active(r, R, active)
    h = np.broadcast_to(np.asarray(H_over_kappa, float), r.shape)
    rs = np.where(act, r, 0.0)
    terms = np.where(act, h * (R[..., None] ** 2 - rs**2) * rs, 0.0)
    return np.sum(terms * multiplicity, axis=-1) / (4.0 * R0**3)


def mean_pressure(
    R: ArrayLike,
    r: ArrayLike,
    H: ArrayLike,
    active: ArrayLike | None = None,
    multiplicity: ArrayLike = 1,
) -> np.ndarray:
    """Mean pressure from the contact forces, Eq. (5) without the stray pi: H/(3V) sum S_i r_i."""
    R = np.asarray(R, float)
    r = np.asarray(r, float)
    act = _default_active(r, R, active)
    V = truncated_sphere_volume(R, r, act, multiplicity)
    F = contact_forces(r, R, H, act)
    return np.sum(F * np.where(act, r, 0.0) * multiplicity, axis=-1) / (3.0 * V)


# --------------------------------------------------------------------- radius of the sphere
def _solve_increasing(fun, lo, hi, x0, todo, xtol, maxiter=100):
    """Vectorised safeguarded Newton for an increasing g with g(lo) <= 0 <= g(hi).

    A Newton step that leaves the current bracket is replaced by bisection, so the iteration
    cannot diverge; the bracket shrinks with every evaluation.  Returns (x, converged).
    """
    x = np.clip(x0, lo, hi)
    done = ~todo
    for _ in range(maxiter):
        g, dg = fun(x)
        lo = np.where(g <= 0.0, x, lo)
        hi = np.where(g >= 0.0, x, hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = x - g / dg
        outside = ~((xn >= lo) & (xn <= hi))  # also catches nan
        xn = np.where(outside, 0.5 * (lo + hi), xn)
        step = np.abs(xn - x)
        x = np.where(done, x, xn)
        done = done | (step <= xtol) | (hi - lo <= xtol) | (g == 0.0)
        if done.all():
            break
    return x, done


def _radius_fixed_set(r, h, act, mult, R0, consistency):
    """R for a given active set (first-order: Eqs. 9-12 or the n = 2 / n = 1 forms; or exact)."""
    w = np.where(act, 1.0, 0.0) * mult
    rs = np.where(act, r, 0.0)
    hs = np.where(act, h, 0.0)
    n = w.sum(axis=-1)
    S1 = (w * rs).sum(axis=-1)
    S3 = (w * rs**3).sum(axis=-1)
    T1 = (w * hs * rs).sum(axis=-1)
    T3 = (w * hs * rs**3).sum(axis=-1)
    c4 = 4.0 * R0**3  # = 3 V0 / pi, the scale of every term below
    R = np.full(n.shape, np.nan)

    # n = 0: no contact, no pressure, V = V0  =>  R = R0 exactly.
    none = n < 0.5
    R[none] = R0

    # n = 2: the R^3 coefficient 2 (n - 2) of the expanded Eq. (9) vanishes and what is left,
    #   -(3 S1 + T1) R^2 + 4 R0^3 + S3 + T3 = 0,
    # (S1 = sum r_i, S3 = sum r_i^3, T1 = sum h_i r_i, T3 = sum h_i r_i^3), has the single
    # positive root R = sqrt((4 R0^3 + (1 + h) sum r_i^3) / ((3 + h) sum r_i)) for constant h.
    two = np.abs(n - 2.0) < 1e-9
    with np.errstate(invalid="ignore", divide="ignore"):
        R[two] = np.sqrt((c4 + S3[two] + T3[two]) / (3.0 * S1[two] + T1[two]))

    # n > 2: closed form Eq. (12) with A, B from Eqs. (10)-(11).
    many = n > 2.0 + 1e-9
    if many.any():
        A = (3.0 * S1[many] + T1[many]) / (6.0 * (n[many] - 2.0))
        B = (c4 + S3[many] + T3[many]) / (4.0 * (n[many] - 2.0))
        arg = B / A**3 - 1.0
        ok = np.abs(arg) <= 1.0 + 1e-12  # otherwise the physical root has ceased to exist
        theta = (np.arccos(np.clip(arg, -1.0, 1.0)) + np.pi) / 3.0
        R[many] = np.where(ok, A * (2.0 * np.cos(theta) + 1.0), np.nan)

    def volume_ratio(x):
        v = ((4.0 - 2.0 * n) * x**3 + 3.0 * S1 * x**2 - S3) / c4
        dv = (3.0 * (4.0 - 2.0 * n) * x**2 + 6.0 * S1 * x) / c4
        return v, dv

    def eps(x):
        return (T1 * x**2 - T3) / c4, 2.0 * T1 * x / c4

    def g_first(x):  # V/V0 - (1 - eps), increasing in R while the free surface area is > 0
        (v, dv), (e, de) = volume_ratio(x), eps(x)
        return v - 1.0 + e, dv + de

    # Newton converges quadratically: once a step is below 1e-13 R0 the error after it is at
    # round-off level (a tighter test would chase floating-point noise in g).
    xtol = 1e-13 * R0
    # 0 < n < 2 (a single contact, multiplicity 1): the cubic has one positive root; g_first is
    # increasing on [0, inf) with g(0) < 0, so a bracketed solve is safe.
    one = ~none & ~two & ~many
    if one.any():
        hi = 2.0 * np.maximum(R0, np.where(act, r, 0.0).max(axis=-1)) + 1.0
        x, conv = _solve_increasing(g_first, np.zeros_like(n), hi, np.full(n.shape, R0), one, xtol)
        R = np.where(one, np.where(conv, x, np.nan), R)

    if consistency == "first_order":
        return R

    # Exact condition (7'): V/V0 = (1 + sqrt(1 - 4 eps)) / 2 (physical branch, x -> 1 as eps -> 0).
    def g_exact(x):
        (v, dv), (e, de) = volume_ratio(x), eps(x)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.sqrt(1.0 - 4.0 * e)
            return v - 0.5 * (1.0 + s), dv + de / s

    todo = ~none & np.isfinite(R)
    R1 = np.where(todo, R, R0)
    # The exact root lies just below the first-order one (g_exact - g_first = eps^2 + ... >= 0);
    # expand a bracket around R1 until g changes sign (g(0) < 0 always).
    lo, hi, width = R1.copy(), R1.copy(), np.full(n.shape, 1e-6 * R0)
    for _ in range(60):
        glo, ghi = g_exact(lo)[0], g_exact(hi)[0]
        need_lo, need_hi = todo & ~(glo <= 0.0), todo & ~(ghi >= 0.0)
        if not (need_lo.any() or need_hi.any()):
            break
        lo = np.where(need_lo, np.maximum(R1 - width, 0.0), lo)
        hi = np.where(need_hi, R1 + width, hi)
        width *= 4.0
    bracketed = todo & (g_exact(lo)[0] <= 0.0) & (g_exact(hi)[0] >= 0.0)
    x, conv = _solve_increasing(g_exact, lo, hi, R1, bracketed, xtol)
    return np.where(none, R0, np.where(bracketed & conv, x, np.nan))


def truncated_sphere_radius(
    r: ArrayLike,
    R0: float,
    H_over_kappa: ArrayLike,
    active: ArrayLike | None = None,
    consistency: str = "first_order",
    multiplicity: ArrayLike = 1,
) -> np.ndarray:
    """Radius R of the truncated sphere, shape ``r.shape[:-1]``.

    Parameters
    ----------
    r : (..., n) distances from the particle centre to the contact planes (inf = no contact).
    H_over_kappa : scalar or per-contact array broadcastable to r (strain-dependent variant).
    active : optional fixed active set (..., n).  If None the active set is found
        self-consistently: start from r_i < R0, compute R, activate exactly the contacts with
        r_i < R, repeat until the set is stable (at most n + 2 passes).  This is how a fixed
        wall at r_i = R0 joins in once the particle bulges against it (R > R0), and how an
        elastically shrinking particle (R < R0) leaves it.  A state whose set does not settle
        gets R = nan.
    consistency : "first_order" (Eq. 8 -> cubic Eq. 9, closed form Eq. 12; n = 2 and n = 1
        solved separately) or "exact" (condition (7') solved by safeguarded Newton).
    multiplicity : number of identical contacts each entry of r stands for (2 for per-axis r of
        a particle between pairs of walls).

    R is nan where the model has no solution (e.g. B/A^3 outside [0, 2]).
    """
    if consistency not in CONSISTENCY_MODES:
        raise ValueError(f"consistency must be one of {CONSISTENCY_MODES}, got {consistency!r}")
    r = np.asarray(r, float)
    h = np.broadcast_to(np.asarray(H_over_kappa, float), r.shape)
    mult = np.broadcast_to(np.asarray(multiplicity, float), r.shape)
    if active is not None:
        act = np.broadcast_to(np.asarray(active, bool), r.shape)
        return _radius_fixed_set(r, h, act, mult, R0, consistency)

    act = r < R0
    for _ in range(r.shape[-1] + 2):
        R = _radius_fixed_set(r, h, act, mult, R0, consistency)
        new = np.where(np.isfinite(R)[..., None], r < R[..., None], act)
        settled = np.all(new == act, axis=-1)
        if settled.all():
            break
        act = new
    return np.where(settled, R, np.nan)


def consistency_difference(
    r: ArrayLike,
    R0: float,
    H_over_kappa: ArrayLike,
    active: ArrayLike | None = None,
    multiplicity: ArrayLike = 1,
) -> np.ndarray:
    """R_exact - R_first_order: the error of linearising Eq. (7') into Eq. (8).

    To leading order it is -eps^2 / g'(R) with g(R) = V/V0 - 1 + eps, i.e. O((H/kappa)^2).
    """
    kw = dict(active=active, multiplicity=multiplicity)
    R1 = truncated_sphere_radius(r, R0, H_over_kappa, consistency="first_order", **kw)
    Re = truncated_sphere_radius(r, R0, H_over_kappa, consistency="exact", **kw)
    return Re - R1


def lateral_activation_distance(R0: float, H_over_kappa: float) -> float:
    """r* below which two loaded contacts (n = 2) make the sphere bulge to R > R0.

    From the n = 2 root: R^2 - R0^2 is proportional to
    (1 + h) r^3 - (3 + h) R0^2 r + 2 R0^3 = (r - R0) ((1 + h) r^2 + (1 + h) R0 r - 2 R0^2),
    so R < R0 (elastic shrinkage dominates) for r* < r < R0 and R > R0 for r < r* with
    r* = R0 (sqrt((1 + h)(9 + h)) - (1 + h)) / (2 (1 + h)) ~ R0 (1 - 2h/3).  A fixed wall at
    R0 perpendicular to the loading therefore becomes active exactly at r = r*.
    """
    h = H_over_kappa
    return R0 * (np.sqrt((1.0 + h) * (9.0 + h)) - (1.0 + h)) / (2.0 * (1.0 + h))


# ----------------------------------------------------------------------- forces and validity
def contact_forces(
    r: ArrayLike, R: ArrayLike, H: ArrayLike, active: ArrayLike | None = None
) -> np.ndarray:
    """F_i = H_i pi (R^2 - r_i^2) for active contacts (Eq. 1 times the hardness), else 0."""
    r = np.asarray(r, float)
    R = np.asarray(R, float)
    act = _default_active(r, R, active)
    H = np.broadcast_to(np.asarray(H, float), r.shape)
    rs = np.where(act, r, 0.0)
    return np.where(act, H * np.pi * (R[..., None] ** 2 - rs**2), 0.0)


def _default_normals(n: int) -> np.ndarray:
    if n == 3:
        return _AXES
    if n == 6:
        return _PAIRED_AXES
    raise ValueError("normals are required unless r is per axis (n = 3) or x,x,y,y,z,z (n = 6)")


def impingement_free(
    r: ArrayLike,
    R: ArrayLike,
    active: ArrayLike | None = None,
    normals: ArrayLike | None = None,
) -> np.ndarray:
    """True where no two active contact patches touch, i.e. where Eqs. (1)-(3) still hold.

    Patch i is the circle of angular radius alpha_i = arccos(r_i/R) around normal n_i; two
    patches touch once alpha_i + alpha_j >= angle(n_i, n_j).  For perpendicular normals this
    is exactly r_i^2 + r_j^2 <= R^2 (evaluated in that algebraic form); in general it is
    r_i r_j - sqrt(R^2 - r_i^2) sqrt(R^2 - r_j^2) <= R^2 cos(angle).  Default normals: the
    x, y, z axes for n = 3 (per-axis r; the two walls of one axis never meet) and
    +x, -x, +y, -y, +z, -z for n = 6.  Returns a bool array of shape r.shape[:-1].
    """
    r = np.asarray(r, float)
    R = np.asarray(R, float)
    n = r.shape[-1]
    nv = _default_normals(n) if normals is None else np.asarray(normals, float)
    nv = nv / np.linalg.norm(nv, axis=-1, keepdims=True)
    act = _default_active(r, R, active)
    rs = np.where(act, r, 0.0)
    R2 = R**2
    ok = np.isfinite(R)
    for i in range(n):
        for j in range(i + 1, n):
            cos_ij = float(nv[i] @ nv[j])
            both = act[..., i] & act[..., j]
            if abs(cos_ij) < 1e-12:
                touch = rs[..., i] ** 2 + rs[..., j] ** 2 <= R2
            else:
                with np.errstate(invalid="ignore"):
                    si = np.sqrt(np.maximum(R2 - rs[..., i] ** 2, 0.0))
                    sj = np.sqrt(np.maximum(R2 - rs[..., j] ** 2, 0.0))
                touch = rs[..., i] * rs[..., j] - si * sj <= R2 * cos_ij
            ok &= ~(both & touch)
    return ok


@dataclass(frozen=True)
class ContactSolution:
    """Model state for a batch of particle states (shapes: R (...), per-contact (..., n)).

    ``valid`` is False where the model has left its range: no solution / unsettled active set
    (``solved``) or impinging contact patches (``impingement_free``).
    """

    R: np.ndarray
    active: np.ndarray
    forces: np.ndarray
    hardness: np.ndarray
    solved: np.ndarray
    impingement_free: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return self.solved & self.impingement_free


def solve_contacts(
    r: ArrayLike,
    R0: float,
    H: float | ArrayLike | StrainDependentHardness,
    kappa: float,
    *,
    consistency: str = "first_order",
    multiplicity: ArrayLike = 1,
    normals: ArrayLike | None = None,
) -> ContactSolution:
    """R, active set, contact forces and validity for per-contact distances r (..., n).

    ``H`` is a constant hardness, a per-contact array, or a :class:`StrainDependentHardness`.
    Never raises for states outside the model's range; see ``ContactSolution.valid``.
    """
    r = np.asarray(r, float)
    Hc = H(r, R0) if isinstance(H, StrainDependentHardness) else np.asarray(H, float)
    Hc = np.broadcast_to(Hc, r.shape)
    R = truncated_sphere_radius(r, R0, Hc / kappa, None, consistency, multiplicity)
    solved = np.isfinite(R)
    active = r < R[..., None]
    forces = contact_forces(r, np.where(solved, R, 0.0), Hc, active)
    forces = np.where(solved[..., None], forces, np.nan)
    free = impingement_free(r, R, active, normals)
    return ContactSolution(R, active, forces, Hc, solved, free & solved)


def wall_response(
    d: ArrayLike,
    walls: ArrayLike,
    R0: float,
    H: float | ArrayLike | StrainDependentHardness,
    kappa: float,
    *,
    consistency: str = "first_order",
) -> ContactSolution:
    """Model response of a full particle between pairs of walls normal to x, y, z.

    d (..., 3): inward displacement of each wall of axis i (both walls of a pair move by d_i,
    so r_i = R0 - d_i); walls (3,) or (..., 3) bool: which wall pairs exist (a pair with
    d_i = 0 is a fixed wall).  Forces (..., 3) are per wall (each wall of a pair carries the
    same force); 0 for missing or inactive walls.
    """
    d = np.asarray(d, float)
    walls = np.broadcast_to(np.asarray(walls, bool), d.shape)
    r = np.where(walls, R0 - d, np.inf)
    return solve_contacts(r, R0, H, kappa, consistency=consistency, multiplicity=2, normals=_AXES)
