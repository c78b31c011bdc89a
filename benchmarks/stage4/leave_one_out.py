"""Leave one loading out: the law past impingement (past_impingement.py) fitted on all
closed-box loadings but one, its largest relative error past impingement on the one left out
(is the 5 % target met on a loading the fit has not seen?).

    .venv/bin/python benchmarks/stage4/leave_one_out.py RUN_FOLDER...   # one material

H is the Table 1 fit of all the runs given (the paper's law before impingement), as in
`sphere-triax fit`; A, b and gamma are refitted for each left-out loading. Units: mm, N, MPa.
"""

import sys

import numpy as np

import sphere_triax.compat  # noqa: F401  (before any DOLFINx/PETSc import)
from sphere_triax.analysis.hardness_fit import fit_hardness
from sphere_triax.analysis.past_impingement import extended_response
from sphere_triax.analysis.past_impingement_fit import fit_extended
from sphere_triax.analysis.runs import collect_runs


def max_error_past(run, fit, mat, H, shear) -> float:
    sol = extended_response(
        run.d, run.walls, mat.R0, H, mat.kappa, fit.void_amplitude, fit.void_pressure_scale,
        yield_stress=mat.yield_stress, shear_modulus=fit.gamma * shear,
    )  # fmt: skip
    mask = run.walls[None, :] & (run.F > 1.0) & sol.past[:, None]
    return float(np.max(np.abs(sol.forces[mask] / run.F[mask] - 1.0)))


def main(folders: list[str]) -> None:
    (mat,) = collect_runs(folders).values()
    H = fit_hardness(mat.runs, mat.R0, mat.kappa, n_bootstrap=0).H
    shear = mat.young / (2.0 * (1.0 + mat.poisson))
    closed = [r for r in mat.runs if r.walls.all()]

    def fit(runs):
        return fit_extended(
            runs, mat.R0, mat.kappa, H, yield_stress=mat.yield_stress, shear_modulus=shear
        )

    every = fit(closed)
    print(f"H = {H:.2f} MPa; all {len(closed)} loadings: A = {every.void_amplitude:.4f}, "
          f"b = {every.void_pressure_scale:.4f}, gamma = {every.gamma:.4f}, "
          f"max {100 * every.max_rel_error_past:.2f} %")  # fmt: skip
    print("| left out | A, b, gamma (fit on the others) | max error past impingement, left out "
          "| same loading in the all-loadings fit |\n|---|---|---|---|")  # fmt: skip
    for k, run in enumerate(closed):
        f = fit([r for j, r in enumerate(closed) if j != k])
        out = max_error_past(run, f, mat, H, shear)
        inside = max_error_past(run, every, mat, H, shear)
        print(f"| {run.name} | {f.void_amplitude:.3f}, {f.void_pressure_scale:.3f}, "
              f"{f.gamma:.3f} | {100 * out:.2f} % | {100 * inside:.2f} % |")  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit("usage: leave_one_out.py RUN_FOLDER RUN_FOLDER... (one material)")
    main(sys.argv[1:])
