"""table1.json and table1.md: the Table 1 result written for readers and for other programs
(table1.md from table1_markdown).

Every file is written atomically (temporary name, then rename).  JSON holds no NaN: non-finite
numbers become null.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sphere_triax.files import atomic_write_text
from sphere_triax.scene import AXES

from .fits import MaterialTable, Table1Result
from .hardness_fit import HardnessFit, VariantFit
from .rms_definitions import AGGREGATIONS, COUNTINGS, RANGES, UNIAXIAL, compare_with_paper
from .table1_markdown import markdown

__all__ = ["jsonable", "markdown", "result_dict", "variant_dict", "write_table1"]


def jsonable(obj: Any) -> Any:
    """JSON-able copy: numpy -> Python, non-finite floats -> None, tuples -> lists."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def variant_dict(v: VariantFit | None) -> dict[str, Any] | None:
    """The strain-dependent hardness fit as written to table1.json and the DEM files."""
    if v is None:
        return None
    return {
        "H_inf": v.H_inf,
        "a": v.a,
        "b": v.b,
        "free": list(v.free),
        "stderr": v.stderr,
        "rms": v.rms,
        "n_points": v.n_points,
        "converged": v.points_converged,
    }


def _hardness_dict(x: HardnessFit) -> dict[str, Any]:
    return {"H": x.H, "rms": x.rms, "n_points": x.n_points, "converged": x.points_converged}


def material_dict(t: MaterialTable) -> dict[str, Any]:
    """One material's entry of table1.json."""
    m, f = t.material, t.fit
    runs = []
    for k, run in enumerate(m.runs):
        strain = run.strain(m.R0)
        fitted = f.masks[k].any(axis=1)
        runs.append(
            {
                "name": run.name,
                "loading": m.loadings[k],
                "folder": m.run_dirs[k],
                "walls": "".join(a for a, w in zip(AXES, run.walls, strict=True) if w),
                "steps": int(run.d.shape[0]),
                "max_strain": float(strain.max()) if strain.size else 0.0,
                "fitted_strain_max": float(strain[fitted].max()) if fitted.any() else None,
                "n_points": int(f.n_points_per_run[k]),
                "rms": float(f.rms_per_run[k]),
                "model_limit": t.limits[k],
            }
        )
    fo, ex = t.fit_first_order, t.fit_exact
    return jsonable(
        {
            "yield_stress": m.yield_stress,
            "poisson": m.poisson,
            "young": m.young,
            "R0": m.R0,
            "kappa": m.kappa,
            "H": f.H,
            "rms": f.rms,
            "n_points": f.n_points,
            "n_runs": len(m.runs),
            "n_loadings": len(set(m.loadings)),
            "consistency": f.consistency,
            "max_strain_cut": f.max_strain,
            "points_converged": f.points_converged,
            "stderr": f.stderr,
            "confidence": f.confidence,
            "ci_jacobian": f.ci_jacobian,
            "ci_bootstrap": f.ci_bootstrap,
            "n_bootstrap": int(f.bootstrap_H.size),
            "paper": t.paper,
            "rel_diff": t.rel_diff(),
            "runs": runs,
            "variant": {
                "shape_fixed_mdr": variant_dict(t.variant_fixed),
                "shape_free": variant_dict(t.variant_free),
                "errors": t.variant_errors,
            },
            "consistency_comparison": {
                "first_order": _hardness_dict(fo),
                "exact": _hardness_dict(ex),
                "H_exact_minus_first_order": ex.H - fo.H,
                "H_rel_diff": (ex.H - fo.H) / fo.H,
                "rms_exact_minus_first_order": ex.rms - fo.rms,
            },
            "sensitivity": t.sensitivity,
            "validity": {
                "strain_min_model_limit": t.validity_strain_min,
                "strain_max_fitted": t.fitted_strain_max,
            },
            "unconfined": _unconfined_dict(t),
            "past_impingement": t.extension,
            "geometric_hardness": _geometric_dict(t),
            "assumptions": {
                name: [dataclasses.asdict(r) for r in rows] for name, rows in t.assumptions.items()
            },
        }
    )


def _unconfined_dict(t: MaterialTable) -> dict[str, Any] | None:
    """The unconfined runs left out of the fit, and H refitted with them."""
    if t.unconfined is None:
        return None
    w = t.fit_with_unconfined
    out: dict[str, Any] = {
        "runs": [str(p) for p in t.unconfined.run_dirs],
        "loadings": list(t.unconfined.loadings),
    }
    if w is not None:
        out["refit_with_them"] = {
            "H": w.H,
            "rms": w.rms,
            "n_points": w.n_points,
            "H_rel_diff_to_table": (w.H - t.fit.H) / t.fit.H,
            "H_rel_diff_to_paper": None if t.paper is None else (w.H - t.paper["H"]) / t.paper["H"],
        }
    return out


def _geometric_dict(t: MaterialTable) -> dict[str, Any]:
    g = t.geometric
    if g is None:
        return {"error": t.geometric_error}
    return {
        "law": "H_i = H0 (a_i/R)^-q tanh(a_i/(x0 R)) (1 + c omega_i^m) exp(b g_i), "
        "omega_i = sum_j!=i (a_j/r_i)^2, g_i = u_i^2 - mean(u^2), u_i = a_i/R - mean(a/R)",
        **dataclasses.asdict(g.law),
        "rms": g.rms,
        "rms_constant_H": g.rms_constant,
        "rms_ratio": g.rms_ratio,
        "n_points": g.n_points,
        "halves_rms": bool(g.rms_ratio <= 0.5),  # False when undefined (NaN)
    }


def result_dict(result: Table1Result) -> dict[str, Any]:
    """table1.json."""
    return jsonable(
        {
            "source": "Frenning, Mater. Lett. 92 (2013) 365-368, Table 1",
            "units": {"length": "mm", "force": "N", "stress": "MPa"},
            "package_version": result.version,
            "run_dirs": list(result.run_dirs),
            "options": result.options,
            "notes": list(result.notes),
            "materials": [material_dict(t) for t in result.materials],
            "rms_definitions": {
                "definitions": {
                    "counting": COUNTINGS,
                    "aggregation": AGGREGATIONS,
                    "range": RANGES,
                    "uniaxial": UNIAXIAL,
                },
                **compare_with_paper(result.materials),
            },
        }
    )


def write_table1(result: Table1Result, out_dir: str | Path) -> dict[str, Path]:
    """Write ``table1.json`` and ``table1.md`` into out_dir (each atomically: temp + rename)."""
    out_dir = Path(out_dir)
    data = result_dict(result)
    paths = {
        "json": atomic_write_text(
            out_dir / "table1.json", json.dumps(data, indent=2, allow_nan=False) + "\n"
        ),
        "md": atomic_write_text(out_dir / "table1.md", markdown(result)),
    }
    return paths
