"""A variant of the former law past impingement, measured and not adopted (stage4.md,
2026-12-14 session 5): its blend starts earlier, at lam x the model's impingement strain (from
the paper law's state there), with beta and gamma refitted for each lam.

The former law (replaced in past_impingement.py by the box-confinement law on 2026-12-14) is
copied here, so that the measurement stays reproducible: from the onset state (J_on, P_on,
split w_on, void v_on = J_box(r_on) - J_on), solve J + v_on exp(-(p(J) - p(J_on))/(beta H))
= J_box, phi = 1 - (J_box - J)/v_on, P = p(J) + (1 - phi)(P_on - p(J_on)), then the package's
box_deviator and box_forces (Eqs. c and 6, unchanged).

    .venv/bin/python benchmarks/stage4/earlier_onset.py RUNS_DIR   # the folders sy100_nu0.3_*
"""

import glob
import sys

import numpy as np
from scipy import optimize

import sphere_triax.analysis.past_impingement as pi
import sphere_triax.compat  # noqa: F401  (before any DOLFINx/PETSc import)
from sphere_triax.analysis.hardness_fit import fit_hardness
from sphere_triax.analysis.runs import collect_runs
from sphere_triax.analysis.truncated_sphere import (
    model_limit,
    wall_response,
)


def former_state(r, state, R0, kappa, H, beta):
    """J, phi, P of the former law (beta void) from the paper law's state at the onset."""
    p = pi.volumetric_pressure
    Jb = pi.box_volume_ratio(r, R0)
    v_on = pi.box_volume_ratio(state.r, R0) - state.J
    lo, hi = np.full(Jb.shape, 1e-9), Jb.copy()
    for _ in range(100):  # bisection: the left side increases with J
        mid = 0.5 * (lo + hi)
        with np.errstate(over="ignore"):
            g = mid + v_on * np.exp(-(p(mid, kappa) - p(state.J, kappa)) / (beta * H)) - Jb
        lo, hi = np.where(g < 0, mid, lo), np.where(g < 0, hi, mid)
    J = 0.5 * (lo + hi)
    phi = 1.0 - (Jb - J) / v_on
    return J, phi, p(J, kappa) + (1.0 - phi) * (state.P - p(state.J, kappa))


def response(d, walls, R0, H, kappa, beta, lam, sy, G):
    sol = wall_response(d, walls, R0, H, kappa)
    lim = model_limit(d, walls, R0, H, kappa, "first_order", extrapolate=False)
    strain = d.max(axis=1) / R0
    s_imp = lim["strain"]
    F = sol.forces.copy()
    before = np.logical_and.accumulate(sol.valid)
    F[~before] = np.nan
    if s_imp is None:
        return F, np.zeros(len(d), bool), np.zeros(len(d), bool)
    s_on = lam * s_imp
    # onset point on the path: linear between steps
    k = np.searchsorted(strain, s_on)
    t = (s_on - strain[k - 1]) / (strain[k] - strain[k - 1])
    d_on = d[k - 1] + t * (d[k] - d[k - 1])
    state = pi.impingement_state(R0 - d_on, R0, H, kappa)
    after = strain > s_on + 1e-12
    r = R0 - d
    Je, ph, P = former_state(r[after], state, R0, kappa, H, beta)
    rr = np.vstack([state.r[None, :], r[after]])
    s = pi.box_deviator(
        rr, np.concatenate([[0.0], ph]), G, sy, np.concatenate([[state.J], Je]), "kirchhoff"
    )[1:]
    F[after] = pi.box_forces(r[after], state, R0, Je, ph, P, s)
    past = strain > s_imp
    return F, after, past


def main(folder: str) -> None:
    dirs = sorted(
        d for d in glob.glob(folder + "/sy100_nu0.3_*") if not d.endswith((".toml", ".time"))
    )
    mat = collect_runs(dirs)[(100.0, 0.3)]
    H = fit_hardness(mat.runs, mat.R0, mat.kappa, n_bootstrap=0).H
    G = 1e4 / (2.0 * (1.0 + 0.3))  # MPa, the runs' shear modulus
    runs = mat.runs

    def relative(p, lam):
        beta, gamma = np.exp(p)
        for r in runs:
            F, after, past = response(r.d, r.walls, mat.R0, H, mat.kappa, beta, lam, 100.0,
                                      gamma * G)  # fmt: skip
            rel = (F - r.F) / np.where(r.F > 0, r.F, np.nan)
            ok = r.walls[None, :] & (r.F > 1.0)
            yield rel[ok & after[:, None]], rel[ok & past[:, None]]

    def residuals(p, lam):
        res = np.concatenate([a for a, _ in relative(p, lam)])
        return np.where(np.isfinite(res), res, 10.0)

    print(f"H = {H:.2f} MPa (fitted before impingement); runs {[r.name for r in runs]}")
    print("| lam | beta | gamma | RMS past impingement | max | max per run |")
    print("|---|---|---|---|---|---|")
    for lam in (1.0, 0.97, 0.95, 0.93, 0.9, 0.88, 0.85, 0.8):
        bounds = (np.log([1e-3, 1e-3]), np.log([1e3, 1.0]))
        sol = optimize.least_squares(residuals, np.log([0.35, 0.25]), args=(lam,), bounds=bounds)
        beta, gamma = np.exp(sol.x)
        past = [b for _, b in relative(sol.x, lam)]
        every = np.concatenate(past)
        per = " / ".join(f"{100 * np.max(np.abs(b)):.1f}" for b in past)
        print(f"| {lam:g} | {beta:.3f} | {gamma:.3f} | {100 * np.sqrt(np.mean(every**2)):.2f} % | "
              f"{100 * np.max(np.abs(every)):.1f} % | {per} % |")  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1])
