"""table1.json, table1_points.json and table1.md: the Table 1 result written for readers and
for other programs.

table1.json holds the per-material results (H, RMS, confidence intervals, the paper's
values, the variants, consistency, sensitivity, validity, the law past impingement, the
geometric hardness) with summaries of the per-point rows; table1_points.json beside it holds
those rows (one per run and reported state, per step past impingement, per run and stage,
per RMS definition and material) under the keys they have in the whole result
(:func:`result_dict`); :func:`split_points` parts the two.  Every file is written
atomically (temporary name, then rename).  JSON holds no NaN: non-finite numbers become
null.  Units: mm, N, MPa.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sphere_triax.files import atomic_write_text
from sphere_triax.scene import AXES

from .assumptions import assumptions_summary
from .fits import MaterialTable, Table1Result
from .hardness_fit import HardnessFit, VariantFit
from .rms_definitions import (
    AGGREGATIONS,
    COUNTINGS,
    RANGES,
    UNIAXIAL,
    compare_with_paper,
    shown_definitions,
)
from .table1_markdown import markdown

__all__ = [
    "MARKDOWN_FILE",
    "POINTS_FILE",
    "TABLE_FILE",
    "jsonable",
    "markdown",
    "result_dict",
    "split_points",
    "variant_dict",
    "write_table1",
]

#: The files :func:`write_table1` writes into its folder.
TABLE_FILE = "table1.json"
POINTS_FILE = "table1_points.json"
MARKDOWN_FILE = "table1.md"
#: The keys that open both JSON files, so that each stands alone.
HEADER_KEYS = ("source", "units", "package_version")
#: The keys of a row of rms_definitions.shown (of a row of rms_definitions.rows: all).
SHOWN_KEYS = (
    "key", "yield_stress", "poisson", "rms", "ratio", "n_points", "n_steps", "n_unsolved", "note",
)  # fmt: skip
#: The keys of a past_impingement.runs entry that go to the points file (by run name).
POINTS_RUN_KEYS = ("volume_past", "stages")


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
    """One material's entry of the whole result (result_dict)."""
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
            "past_impingement": _extension_dict(t.extension),
            "geometric_hardness": _geometric_dict(t),
            "assumptions_summary": {
                name: assumptions_summary(rows) for name, rows in t.assumptions.items()
            },
            "assumptions": {
                name: [dataclasses.asdict(r) for r in rows] for name, rows in t.assumptions.items()
            },
        }
    )


def _extension_dict(x: dict[str, Any] | None) -> dict[str, Any] | None:
    """The law past impingement, with each run's last state of ``volume_past`` beside it as
    ``volume_last`` (the state table1.md prints)."""
    if x is None or "runs" not in x:
        return x
    runs = [
        {**r, "volume_last": r["volume_past"][-1] if r["volume_past"] else None}
        if "volume_past" in r
        else r
        for r in x["runs"]
    ]
    return {**x, "runs": runs}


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
    """The whole result: what table1.json and table1_points.json hold together."""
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
                **_rms_comparison(result),
            },
        }
    )


def _rms_comparison(result: Table1Result) -> dict[str, Any]:
    """compare_with_paper, with the definitions table1.md shows as ``shown``: their rows, in
    its order, with the keys of SHOWN_KEYS (the material's H and paper RMS are its own)."""
    cmp = compare_with_paper(result.materials)
    order = [d.key for d in shown_definitions(cmp["closest"])]
    shown = [{k: r[k] for k in SHOWN_KEYS} for key in order for r in cmp["rows"] if r["key"] == key]
    return {**cmp, "shown": shown}


def split_points(data: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(table1.json, table1_points.json) from :func:`result_dict`'s whole result.

    The points file takes, under the same keys: per material its ``assumptions`` (a row per
    run and reported state) and, by run name, ``past_impingement.runs[].volume_past`` (a row
    per step past impingement) and ``.stages`` (a row per stage of the run);
    ``rms_definitions.rows`` (a row per definition and material).  table1.json keeps
    everything else, among it the summaries of those rows: ``assumptions_summary``,
    ``past_impingement.runs[].volume_last``, ``past_impingement.per_stage`` and
    ``rms_definitions.shown``.
    """
    table = {k: copy.deepcopy(data[k]) for k in HEADER_KEYS}
    table["points_file"] = POINTS_FILE
    table.update({k: copy.deepcopy(v) for k, v in data.items() if k not in HEADER_KEYS})
    materials = []
    for m in table["materials"]:
        runs = []
        for run in (m.get("past_impingement") or {}).get("runs", []):
            moved = {k: run.pop(k) for k in POINTS_RUN_KEYS if k in run}
            if moved:
                runs.append({"name": run["name"], **moved})
        materials.append(
            {
                "yield_stress": m["yield_stress"],
                "poisson": m["poisson"],
                "assumptions": m.pop("assumptions"),
                "past_impingement": {"runs": runs},
            }
        )
    points = {k: table[k] for k in HEADER_KEYS}
    points["table_file"] = TABLE_FILE
    points["materials"] = materials
    points["rms_definitions"] = {"rows": table["rms_definitions"].pop("rows")}
    return table, points


def _json_text(data: dict[str, Any]) -> str:
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def write_table1(result: Table1Result, out_dir: str | Path) -> dict[str, Path]:
    """Write table1.json, table1_points.json and table1.md into out_dir (each atomically:
    temp + rename); returns their paths under the keys json, points and md."""
    out_dir = Path(out_dir)
    table, points = split_points(result_dict(result))
    return {
        "json": atomic_write_text(out_dir / TABLE_FILE, _json_text(table)),
        "points": atomic_write_text(out_dir / POINTS_FILE, _json_text(points)),
        "md": atomic_write_text(out_dir / MARKDOWN_FILE, markdown(result)),
    }
