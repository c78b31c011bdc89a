"""The extended law against the FEM, per loading and per stage, beside the constant-H law.
Units: mm, N, MPa.

Per material: the void amplitude A, the void pressure scale b and the deviator's gamma
fitted at the Table 1 H on the points past the model's impingement
(:func:`~sphere_triax.analysis.past_impingement.fit_extended`), then for every run the onset
strain of the extended law, the RMS (N) and the largest relative error
|F_model - F_FEM| / F_FEM of

* the constant-H law: the paper's law continued past impingement where its cubic still has
  a root (points without one are counted as ``n_unsolved``, not in the RMS);
* the extended law: the paper's up to the onset (at or before impingement), Eqs. (a)-(c)
  of past_impingement after,

over the steps past impingement and over each stage of stages.json (1 elastic, 2 local
plastic, 3 coalesced, 4 elastic volume reduction).  Where the curves have volume_ratio, the
extended law's J = V/V0 is listed beside the FEM's past impingement.

Target: relative force error <= 5 % at every strain past impingement for the four
Table 1 loadings of sy 100, nu 0.3.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .hardness_fit import predict_forces
from .past_impingement import extended_response
from .past_impingement_fit import fit_extended
from .runs import MaterialRuns
from .stages import STAGE_NAMES, read_stages, step_stages

__all__ = ["TARGET_REL_ERROR", "material_extension"]

TARGET_REL_ERROR = 0.05
#: Walls with less FEM force are left out of the relative errors (a contact just joining).
FORCE_FLOOR = 1.0


def _stats(model, fem, mask):
    """RMS (N), max relative error, points, unsolved points of a law over a mask."""
    ok = mask & np.isfinite(model)
    e = (model - fem)[ok]
    rel_ok = ok & (fem > FORCE_FLOOR)
    rel = np.abs(model - fem)[rel_ok] / fem[rel_ok]
    return {
        "rms": float(np.sqrt(np.mean(e**2))) if e.size else None,
        "max_rel_error": float(rel.max()) if rel.size else None,
        "n_points": int(ok.sum()),
        "n_unsolved": int((mask & ~np.isfinite(model)).sum()),
    }


def material_extension(mat: MaterialRuns, H: float, consistency: str) -> dict[str, Any]:
    """A, b, gamma and the per-loading, per-stage comparison of one material (see module
    docstring)."""
    out: dict[str, Any] = {"H": H, "target_max_rel_error": TARGET_REL_ERROR}
    closed = [r for r in mat.runs if r.walls.all()]
    shear = mat.young / (2.0 * (1.0 + mat.poisson))  # G, MPa
    fit = None
    try:
        fit = fit_extended(
            closed,
            mat.R0,
            mat.kappa,
            H,
            consistency=consistency,
            yield_stress=mat.yield_stress,
            shear_modulus=shear,
        )
        out.update(
            void_amplitude=fit.void_amplitude,
            void_amplitude_stderr=fit.stderr["void_amplitude"],
            void_pressure_scale=fit.void_pressure_scale,
            void_pressure_scale_stderr=fit.stderr["void_pressure_scale"],
            gamma=fit.gamma,
            gamma_stderr=fit.stderr.get("gamma"),
            n_points_past=fit.n_points_past,
            rel_rms_past=fit.rel_rms_past,
            max_rel_error_past=fit.max_rel_error_past,
            fit_error=None,
        )
    except ValueError as e:
        out.update(
            void_amplitude=None,
            void_amplitude_stderr=None,
            void_pressure_scale=None,
            void_pressure_scale_stderr=None,
            n_points_past=0,
            fit_error=str(e),
        )
    runs, pooled = [], {}
    for k, run in enumerate(mat.runs):
        const = predict_forces(run, mat.R0, mat.kappa, H, consistency)
        touching = run.walls[None, :] & (const.active | (run.F > 0.0))
        entry: dict[str, Any] = {"name": run.name, "loading": mat.loadings[k]}
        strain = run.strain(mat.R0)
        entry["last_strain"] = float(strain[-1]) if strain.size else None
        if fit is None or not run.walls.all():
            entry["note"] = (
                "no extended law ("
                + ("not fitted" if fit is None else "needs three wall pairs")
                + ")"
            )
            runs.append(entry)
            continue
        ext = extended_response(
            run.d,
            run.walls,
            mat.R0,
            H,
            mat.kappa,
            fit.void_amplitude,
            fit.void_pressure_scale,
            consistency,
            mat.yield_stress,
            None if fit.gamma is None else fit.gamma * shear,
        )
        entry["impingement_strain"] = ext.limit["strain"]
        entry["onset_strain"] = None if ext.onset is None else ext.onset["strain"]
        entry["onset_rule"] = None if ext.onset is None else ext.onset["rule"]
        past = ext.past[:, None] & touching
        entry["n_past_steps"] = int(ext.past.sum())
        entry["past"] = {
            "constant_H": _stats(const.forces, run.F, past),
            "extended": _stats(ext.forces, run.F, past),
        }
        if "volume_ratio" in run.columns and ext.past.any():
            vr = np.asarray(run.columns["volume_ratio"], float)
            entry["volume_past"] = [
                {"strain": float(strain[i]), "J_model": float(ext.J[i]), "J_fem": float(vr[i])}
                for i in np.flatnonzero(ext.past)
            ]
        stages = step_stages(run.d, read_stages(mat.run_dirs[k]), mat.R0)
        if stages is None:
            entry["stages"] = None
        else:
            entry["stages"] = []
            for s in sorted(set(stages.tolist())):
                m = (stages == s)[:, None] & touching
                row = {
                    "stage": s,
                    "name": STAGE_NAMES[s],
                    "constant_H": _stats(const.forces, run.F, m),
                    "extended": _stats(ext.forces, run.F, m),
                }
                entry["stages"].append(row)
                pooled.setdefault(s, []).append((const.forces, ext.forces, run.F, m))
        runs.append(entry)
    out["runs"] = runs
    out["per_stage"] = [
        {
            "stage": s,
            "name": STAGE_NAMES[s],
            "constant_H": _stats(*_stack(parts, 0)),
            "extended": _stats(*_stack(parts, 1)),
        }
        for s, parts in sorted(pooled.items())
    ]
    met = [
        r["past"]["extended"]["max_rel_error"]
        for r in runs
        if r.get("past") and r["past"]["extended"]["max_rel_error"] is not None
    ]
    out["target_met"] = bool(met) and max(met) <= TARGET_REL_ERROR
    out["target_worst"] = max(met) if met else None
    return out


def _stack(parts, which):
    """(model, fem, mask) of several runs, concatenated along the steps."""
    model = np.concatenate([p[which] for p in parts])
    fem = np.concatenate([p[2] for p in parts])
    mask = np.concatenate([p[3] for p in parts])
    return model, fem, mask
