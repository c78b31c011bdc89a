"""Table 1 fits: one constant hardness per material over its confined loadings, with both
consistency conditions, the strain-dependent variants, the model limit of every run and the
sensitivity to the loading set.  Units: mm, N, MPa.  Unconfined runs (one wall pair: the
paper's uniaxial loading) are kept apart: see :func:`table1`.

Fitting range (as in the paper, "the entire deformation range prior to contact impingement"):
all contacts that are active (in the model, or carrying FEM force) of all loadings of a
material, at all steps before the first step at which the model -- at the fitted H -- has
impinging contact patches or no solution (see :mod:`sphere_triax.analysis.hardness_fit`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sphere_triax import __version__

from .assumptions import AssumptionRow, assumption_rows, has_assumption_columns
from .extension_report import material_extension
from .geometric_hardness import GeometricFit, fit_geometric_hardness
from .hardness_fit import HardnessFit, VariantFit, fit_hardness, fit_hardness_variant
from .model_limit import model_limit
from .paper import paper_reference
from .rms_definitions import material_rms_definitions
from .runs import MaterialKey, MaterialRuns, collect_runs, find_material, material_list
from .sensitivity import normalise_sets, sensitivity
from .truncated_sphere import CONSISTENCY_MODES

__all__ = ["FIT_RANGE_NOTE", "MDR_SHAPE", "RMS_NOTE", "MaterialTable", "Table1Result", "table1"]

#: (a, b) of the MDR yield-pressure law, pY = Y (1.75 exp(-4.4 delta/R) + 1), used for the
#: strain-dependent variant with its shape fixed.
MDR_SHAPE = (1.75, 4.4)

FIT_RANGE_NOTE = (
    "Fitting range: all active contacts, all loadings, all steps before the model's contact "
    "impingement (the first step at which, at the fitted H, two contact patches of the "
    "truncated sphere touch or the cubic has no physical root; never re-entered)."
)

RMS_NOTE = (
    "RMS = sqrt(mean((F_model - F_FEM)^2)) over the fitted (step, wall) points, F per wall in N."
)


@dataclass
class MaterialTable:
    """Everything Table 1 reports for one material (plus the runs, for Fig. 3)."""

    material: MaterialRuns
    fit: HardnessFit  # the main fit (consistency of the table)
    fit_first_order: HardnessFit
    fit_exact: HardnessFit
    variant_fixed: VariantFit | None
    variant_free: VariantFit | None
    variant_errors: dict[str, str]
    sensitivity: dict[str, Any]
    limits: list[dict[str, Any]]  # model limit per run, at the fitted H
    fitted_strain_max: float
    paper: dict[str, float] | None
    #: candidate RMS definitions at the fitted H (rms_definitions.material_rms_definitions)
    rms_definitions: list[dict[str, Any]] | None = None
    #: the law past impingement against the FEM (extension_report.material_extension)
    extension: dict[str, Any] | None = None
    #: the hardness from the contact geometry (geometric_hardness), on the fit's points
    geometric: GeometricFit | None = None
    geometric_error: str | None = None
    #: the model's assumptions measured per run (assumptions.py; runs with the columns)
    assumptions: dict[str, list[AssumptionRow]] = field(default_factory=dict)
    #: the material's unconfined (one wall pair) runs, left out of the fit when confined runs
    #: exist, and H refitted over both (the paper "also investigated" uniaxial loadings)
    unconfined: MaterialRuns | None = None
    fit_with_unconfined: HardnessFit | None = None

    @property
    def key(self) -> MaterialKey:
        return self.material.key

    @property
    def validity_strain_min(self) -> float | None:
        vals = [lim["strain"] for lim in self.limits if lim["strain"] is not None]
        return min(vals) if vals else None

    def rel_diff(self) -> dict[str, float | None]:
        if self.paper is None:
            return {"H": None, "rms": None}
        return {
            "H": (self.fit.H - self.paper["H"]) / self.paper["H"],
            "rms": (self.fit.rms - self.paper["rms"]) / self.paper["rms"],
        }


@dataclass
class Table1Result:
    materials: list[MaterialTable]
    run_dirs: tuple[Path, ...]
    options: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = (FIT_RANGE_NOTE,)
    version: str = __version__

    def material(self, yield_stress: float, poisson: float) -> MaterialTable:
        tables = {t.key: t for t in self.materials}
        key = find_material(tables, yield_stress, poisson)
        if key is None:
            raise KeyError(
                f"no material sy={yield_stress:g}, nu={poisson:g} (have {material_list(tables)})"
            )
        return tables[key]


def _assumptions(mat: MaterialRuns, H: float) -> dict[str, list[AssumptionRow]]:
    """Per run that has the assumption columns (runs made before them have not)."""
    out = {}
    for run, folder in zip(mat.runs, mat.run_dirs, strict=True):
        if has_assumption_columns(folder):
            out[run.name] = assumption_rows(folder, run.walls, mat.R0, H, mat.kappa)
    return out


def _fit_variants(mat: MaterialRuns, consistency: str, kw) -> tuple[dict, dict[str, str]]:
    """The strain-dependent hardness with the MDR shape fixed and with its shape free."""
    variants: dict[str, VariantFit | None] = {"fixed": None, "free": None}
    errors: dict[str, str] = {}
    a, b = MDR_SHAPE
    for which, free in (("fixed", False), ("free", True)):
        try:
            variants[which] = fit_hardness_variant(
                mat.runs, mat.R0, mat.kappa, fit_shape=free, a=a, b=b, consistency=consistency, **kw
            )
        except (ValueError, np.linalg.LinAlgError, FloatingPointError) as e:
            errors[which] = f"{type(e).__name__}: {e}"
    return variants, errors


def _material_table(
    key, mat_all, *, sets, consistency, n_bootstrap, confidence, seed, kw, fit_variants
) -> MaterialTable:
    """Everything Table 1 reports for one material (table1's work per material)."""
    ctx = f"material sy={key[0]:g} MPa, nu={key[1]:g}"
    mat, unconfined = mat_all.split_unconfined()
    try:
        fits = {
            mode: fit_hardness(
                mat.runs,
                mat.R0,
                mat.kappa,
                consistency=mode,
                n_bootstrap=n_bootstrap if mode == consistency else 0,
                confidence=confidence,
                seed=seed,
                **kw,
            )
            for mode in ("first_order", "exact")
        }
    except ValueError as e:
        raise ValueError(f"{ctx} ({', '.join(map(str, mat.run_dirs))}): {e}") from e
    main = fits[consistency]
    variants, errors = (
        _fit_variants(mat, consistency, kw) if fit_variants else ({"fixed": None, "free": None}, {})
    )
    limits = [model_limit(r.d, r.walls, mat.R0, main.H, mat.kappa, consistency) for r in mat.runs]
    geometric, geometric_error = None, None
    try:
        geometric = fit_geometric_hardness(mat.runs, mat.R0, mat.kappa, main)
    except (ValueError, RuntimeError) as e:
        geometric_error = str(e)
    with_unconfined = None
    if unconfined is not None:
        try:
            with_unconfined = fit_hardness(
                mat_all.runs, mat.R0, mat.kappa, consistency=consistency, n_bootstrap=0, **kw
            )
        except ValueError as e:
            raise ValueError(f"{ctx}, with the unconfined runs: {e}") from e
    fitted = np.concatenate(
        [r.strain(mat.R0)[m.any(axis=1)] for r, m in zip(mat.runs, main.masks, strict=True)]
    )
    return MaterialTable(
        material=mat,
        fit=main,
        fit_first_order=fits["first_order"],
        fit_exact=fits["exact"],
        variant_fixed=variants["fixed"],
        variant_free=variants["free"],
        variant_errors=errors,
        sensitivity=sensitivity(mat, sets, {"consistency": consistency, **kw}),
        limits=limits,
        fitted_strain_max=float(fitted.max()) if fitted.size else 0.0,
        paper=paper_reference(*key),
        rms_definitions=material_rms_definitions(mat, main, unconfined=unconfined),
        extension=material_extension(mat, main.H, consistency),
        geometric=geometric,
        geometric_error=geometric_error,
        assumptions=_assumptions(mat, main.H),
        unconfined=unconfined,
        fit_with_unconfined=with_unconfined,
    )


def table1(
    run_dirs: Iterable[str | Path],
    loading_sets: Mapping[str, Sequence[str]] | Sequence[Sequence[str]] | None = None,
    *,
    consistency: str = "first_order",
    n_bootstrap: int = 200,
    confidence: float = 0.95,
    seed: int = 0,
    max_strain: float | None = None,
    fit_variants: bool = True,
    comm=None,
) -> Table1Result:
    """Fit Table 1: one constant hardness per material over all its confined loadings.

    A material's unconfined runs (one wall pair, e.g. uniaxial) are left out of the fit
    when it also has confined runs; they enter the RMS definitions "with uniaxial" and a
    refit of H over all runs (``fit_with_unconfined``).  With only unconfined runs, those
    are fitted.

    ``loading_sets``: optional alternative sets of loading labels (a mapping label -> labels,
    or a list of label lists) on which H is refitted in addition to the leave-one-loading-out
    subsets.  A label that occurs in no material is an error.  ``consistency`` selects the
    main fit ("first_order", the paper's Eqs. 8-12, or "exact", Eq. 7); both are always
    fitted for the comparison.  ``max_strain`` optionally caps the fitted strain.
    """
    if consistency not in CONSISTENCY_MODES:
        raise ValueError(f"consistency must be one of {CONSISTENCY_MODES}, got {consistency!r}")
    run_dirs = tuple(Path(p) for p in run_dirs)
    groups = collect_runs(run_dirs)
    sets = normalise_sets(loading_sets)
    all_labels = {lab for g in groups.values() for lab in g.loadings}
    unknown = sorted({n for _, names in sets for n in names} - all_labels)
    if unknown:
        raise ValueError(
            f"loading_sets name loadings {unknown} that no run has (known: {sorted(all_labels)})"
        )
    kw = {"max_strain": max_strain}
    settings = {
        "sets": sets,
        "consistency": consistency,
        "n_bootstrap": n_bootstrap,
        "confidence": confidence,
        "seed": seed,
        "kw": kw,
        "fit_variants": fit_variants,
    }
    items = list(groups.items())
    size, rank = (1, 0) if comm is None else (comm.size, comm.rank)
    mine = []  # (index, table or None, error or None): this rank's share of the materials
    for i in range(rank, len(items), size):
        try:
            mine.append((i, _material_table(*items[i], **settings), None))
        except ValueError as e:
            mine.append((i, None, str(e)))
    done = mine if comm is None else [x for part in comm.allgather(mine) for x in part]
    done.sort(key=lambda x: x[0])
    errors = [e for _, _, e in done if e is not None]
    if errors:  # the same error on every rank: the first material's, as in a serial fit
        raise ValueError(errors[0])
    tables = [t for _, t, _ in done]
    options = {
        "consistency": consistency,
        "n_bootstrap": n_bootstrap,
        "confidence": confidence,
        "seed": seed,
        "max_strain": max_strain,
        "loading_sets": [{"label": lab, "loadings": list(n)} for lab, n in sets],
        "variant_shape_fixed": {"a": MDR_SHAPE[0], "b": MDR_SHAPE[1]},
    }
    notes = [FIT_RANGE_NOTE]
    if max_strain is not None:
        notes.append(f"Fitted strain additionally capped at max_i d_i / R0 <= {max_strain:g}.")
    notes.append(RMS_NOTE)
    notes.append(
        "CIs: Jacobian (t quantile, assumes independent residuals: optimistic) and bootstrap "
        "(percentile, whole runs resampled; degenerate (H, H) for a single run)."
    )
    return Table1Result(tables, run_dirs, options, tuple(notes))
