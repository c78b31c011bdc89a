"""Parameter files for DEM codes: the calibrated truncated-sphere law of each material, with
its equations spelled out, validity range and provenance (``dem_sy{sy}_nu{nu}.json``)."""

from __future__ import annotations

import json
from pathlib import Path

from sphere_triax.files import atomic_write_text

from .fits import FIT_RANGE_NOTE, Table1Result
from .past_impingement_fit import extended_law_text
from .report import jsonable, variant_dict

__all__ = ["dem_law_text", "write_dem_parameters"]


def dem_law_text(consistency: str = "first_order") -> str:
    """How a DEM code evaluates the truncated-sphere forces (paper Eqs. 1-3, 8-12)."""
    base = (
        "Truncated-sphere contact law (Frenning 2013, Mater. Lett. 92:365-368, Eqs. 1-3, 8-12). "
        "Units mm, N, MPa. Parameters per particle: R0, H, kappa = E/(3(1-2 nu)); h = H/kappa. "
        "Inputs per contact i = 1..m: r_i = distance from the particle centre to the plane of "
        "contact i (wall: centre-to-wall distance; equal spheres: half the centre distance), "
        "and its unit normal n_i. Every contact is listed separately (a particle between two "
        "walls has two contacts). "
        "(1) Active set: start with the contacts with r_i < R0. "
        "(2) With n active contacts, S1 = sum r_i and S3 = sum r_i^3 over the active set, solve "
        "the first-order volume consistency (Eq. 8 with Eqs. 2-3), i.e. the cubic "
        "2(n-2) R^3 - (3+h) S1 R^2 + 4 R0^3 + (1+h) S3 = 0: "
        "n = 0: R = R0; "
        "n = 2: R = sqrt((4 R0^3 + (1+h) S3) / ((3+h) S1)); "
        "n > 2: A = (3+h) S1 / (6(n-2)) (Eq. 10), B = (4 R0^3 + (1+h) S3) / (4(n-2)) (Eq. 11), "
        "R = A (2 cos((arccos(B/A^3 - 1) + pi)/3) + 1) (Eq. 12), which requires "
        "0 <= B/A^3 <= 2 (otherwise the state is outside the model); "
        "n = 1: the single positive root of the cubic (-2 R^3 - (3+h) r R^2 + 4 R0^3 + "
        "(1+h) r^3 = 0, e.g. by bracketed Newton on [0, 2 max(R0, r) + 1]). "
        "(3) Re-evaluate the active set as {i: r_i < R} and repeat (2) until it no longer "
        "changes (at most m + 2 passes); a contact at r_i > R carries no force. "
        "(4) Force on the particle from contact i: magnitude F_i = H pi (R^2 - r_i^2) (Eq. 1 "
        "times H), directed along -n_i (n_i points from the particle centre to the contact). "
        "(5) Validity: only before contact impingement, i.e. while for every pair of active "
        "contacts r_i r_j - sqrt(R^2 - r_i^2) sqrt(R^2 - r_j^2) > R^2 (n_i . n_j) "
        "(perpendicular contacts: r_i^2 + r_j^2 > R^2), and within the validity strain range "
        "of this file; past impingement use the law under 'past_impingement'. "
    )
    if consistency == "exact":
        base += (
            "This file was fitted with the EXACT consistency (Eq. 7): instead of (2) solve "
            "x (1 - x) = eps for the physical branch x = (1 + sqrt(1 - 4 eps))/2, with "
            "x = V/V0 = ((4 - 2n) R^3 + 3 R^2 S1 - S3) / (4 R0^3) and "
            "eps = h sum (R^2 - r_i^2) r_i / (4 R0^3), by Newton started from the first-order R. "
        )
    base += (
        "Strain-dependent variant (optional, 'hardness_variant'): per contact "
        "H_i = H_inf (a exp(-b (R0 - r_i)/R0) + 1), h_i = H_i/kappa inside the sums: "
        "A = (3 S1 + sum h_i r_i)/(6(n-2)), B = (4 R0^3 + S3 + sum h_i r_i^3)/(4(n-2)), "
        "n = 2: R^2 = (4 R0^3 + S3 + sum h_i r_i^3)/(3 S1 + sum h_i r_i), "
        "F_i = H_i pi (R^2 - r_i^2)."
    )
    return base


def _extension_entry(t) -> dict:
    """The extended law past impingement: A, b, gamma, their calibration and validity range."""
    x = t.extension or {}
    runs = [r for r in x.get("runs", []) if r.get("n_past_steps")]
    entry = {
        "law": extended_law_text(),
        "H": x.get("H"),
        "void_amplitude": x.get("void_amplitude"),
        "void_amplitude_stderr": x.get("void_amplitude_stderr"),
        "void_pressure_scale": x.get("void_pressure_scale"),
        "void_pressure_scale_stderr": x.get("void_pressure_scale_stderr"),
        "gamma": x.get("gamma"),
        "gamma_stderr": x.get("gamma_stderr"),
        "yield_stress": t.material.yield_stress,
        "shear_modulus": t.material.young / (2.0 * (1.0 + t.material.poisson)),
        "calibrated": x.get("void_amplitude") is not None,
        "n_points_past_impingement": x.get("n_points_past", 0),
        "rel_rms_past": x.get("rel_rms_past"),
        "max_rel_error_past": x.get("max_rel_error_past"),
        "target_max_rel_error": x.get("target_max_rel_error"),
        "target_met": x.get("target_met"),
        "validity": {
            "requires": "three wall pairs (closed box); monotone loading from the onset "
            "state (recorded once); unloading not covered",
            "strain_from": min((r["onset_strain"] for r in runs), default=None),
            "strain_to_calibrated": max((r["last_strain"] for r in runs), default=None),
            "per_loading": {
                r["name"]: {
                    "onset_strain": r["onset_strain"],
                    "onset_rule": r["onset_rule"],
                    "impingement_strain": r["impingement_strain"],
                    "last_fem_strain": r["last_strain"],
                    "steps_past_impingement": r["n_past_steps"],
                    "max_rel_error": r["past"]["extended"]["max_rel_error"],
                }
                for r in runs
            },
        },
    }
    if x.get("void_amplitude") is None:
        entry["note"] = f"not calibrated: {x.get('fit_error', 'no extension computed')}"
    return entry


def write_dem_parameters(result: Table1Result, out_dir: str | Path) -> list[Path]:
    """One JSON per material, ``dem_sy{sy:g}_nu{nu:g}.json``, enough to implement the law."""
    out_dir = Path(out_dir)
    paths = []
    for t in result.materials:
        m, f = t.material, t.fit

        data = {
            "model": "truncated sphere, Frenning (2013) Mater. Lett. 92:365-368",
            "units": {"length": "mm", "force": "N", "stress": "MPa"},
            "R0": m.R0,
            "E": m.young,
            "nu": m.poisson,
            "kappa": m.kappa,
            "yield_stress": m.yield_stress,
            "H": f.H,
            "H_stderr": f.stderr,
            "H_ci": {
                "confidence": f.confidence,
                "jacobian": f.ci_jacobian,
                "bootstrap": f.ci_bootstrap,
            },
            "rms": f.rms,
            "n_points": f.n_points,
            "consistency": f.consistency,
            "consistency_equations": "Eq. 8-12 (first order in H/kappa)"
            if f.consistency == "first_order"
            else "Eq. 7 (exact)",
            "hardness_variant": {
                "formula": "H_i = H_inf (a exp(-b (R0 - r_i)/R0) + 1)",
                "shape_free": variant_dict(t.variant_free)
                or {"error": t.variant_errors.get("free", "not fitted")},
                "shape_fixed_mdr": variant_dict(t.variant_fixed)
                or {"error": t.variant_errors.get("fixed", "not fitted")},
            },
            "validity": {
                "strain_definition": "engineering strain max_i (R0 - r_i)/R0",
                "strain_min_model_limit": t.validity_strain_min,
                "strain_max_fitted": t.fitted_strain_max,
                "model_limit_per_loading": {
                    r.name: lim["strain"] for r, lim in zip(m.runs, t.limits, strict=True)
                },
            },
            "law": dem_law_text(f.consistency),
            "past_impingement": _extension_entry(t),
            "provenance": {
                "run_dirs": list(m.run_dirs),
                "loadings": list(m.loadings),
                "package": "sphere_triax",
                "package_version": result.version,
                "fit_range": FIT_RANGE_NOTE,
            },
        }
        name = f"dem_sy{m.yield_stress:g}_nu{m.poisson:g}.json"
        text = json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n"
        paths.append(atomic_write_text(out_dir / name, text))
    return paths
