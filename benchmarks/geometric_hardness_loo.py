"""Does the geometric hardness predict a loading it was not fitted on?

    .venv/bin/python benchmarks/geometric_hardness_loo.py RUN_DIR... [--out FILE]

For each material and each of its confined loadings: the constant H and the six-parameter
geometric law (analysis/geometric_hardness.py) are fitted on the other loadings, then both
are evaluated on the left-out one, on the constant law's points there (before the model's
impingement at the constant H fitted without it, active contacts). Prints, per material,
the held-out RMS of both laws per loading and pooled over the four held-out loadings, and
the in-sample ratio (all loadings fitted) beside it. Units: N.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from sphere_triax.analysis.geometric_hardness import fit_geometric_hardness, geometric_response
from sphere_triax.analysis.hardness_fit import fit_hardness, fit_points, predict_forces
from sphere_triax.analysis.runs import collect_runs
from sphere_triax.files import atomic_append_text


def held_out(mat, i):
    """(constant, geometric) residuals (N) on run i with the laws fitted on the others."""
    keep = [j != i for j in range(len(mat.runs))]
    train = mat.subset(keep)
    constant = fit_hardness(train.runs, mat.R0, mat.kappa, n_bootstrap=0)
    geometric = fit_geometric_hardness(train.runs, mat.R0, mat.kappa, constant)
    run = mat.runs[i]
    sol = predict_forces(run, mat.R0, mat.kappa, constant.H)
    mask = fit_points(run, sol, mat.R0)
    F_geo = geometric_response(run.d, run.walls, mat.R0, geometric.law, mat.kappa).forces
    res_geo = (F_geo - run.F)[mask]
    return (sol.forces - run.F)[mask], np.where(np.isfinite(res_geo), res_geo, np.nan)


def rms(x):
    return float(np.sqrt(np.nanmean(np.square(x))))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    lines = [
        "| sy | nu | left out | RMS constant (N) | RMS geometric (N) | ratio |",
        "|---|---|---|---|---|---|",
    ]
    for key, mat_all in collect_runs(args.runs).items():
        mat, _ = mat_all.split_unconfined()
        pooled_c, pooled_g = [], []
        for i, label in enumerate(mat.loadings):
            c, g = held_out(mat, i)
            pooled_c.append(c)
            pooled_g.append(g)
            lines.append(
                f"| {key[0]:g} | {key[1]:g} | {label} | {rms(c):.2f} | {rms(g):.2f} | "
                f"{rms(g) / rms(c):.3f} |"
            )
            print(lines[-1], flush=True)
        c, g = np.concatenate(pooled_c), np.concatenate(pooled_g)
        full_c = fit_hardness(mat.runs, mat.R0, mat.kappa, n_bootstrap=0)
        full_g = fit_geometric_hardness(mat.runs, mat.R0, mat.kappa, full_c)
        lines.append(
            f"| {key[0]:g} | {key[1]:g} | **pooled held-out** | {rms(c):.2f} | {rms(g):.2f} | "
            f"**{rms(g) / rms(c):.3f}** (in-sample {full_g.rms_ratio:.3f}) |"
        )
        print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    if args.out:
        atomic_append_text(
            args.out, f"\nCommand: `.venv/bin/python {' '.join(sys.argv)}`\n\n{text}"
        )


if __name__ == "__main__":
    main()
