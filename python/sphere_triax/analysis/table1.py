"""Table 1 of Frenning, Mater. Lett. 92 (2013) 365-368: hardness fits per material, Fig. 3,
and the parameter files a DEM code needs to use the truncated-sphere law.

Units: mm, N, MPa (= N/mm^2) throughout.

Workflow::

    groups = collect_runs(run_dirs)            # run folders -> Runs grouped by (sy, nu)
    result = table1(run_dirs)                  # fits, CIs, variants, sensitivity
    write_table1(result, out_dir)              # table1.json, table1.md
    plot_fig3(result, out_dir / "fig3.png")    # model lines vs FEM symbols
    write_dem_parameters(result, out_dir)      # dem_sy{sy}_nu{nu}.json per material

A run folder holds ``scene.toml`` (read with :func:`sphere_triax.scene.load_scene`) and the
curves (``curves.h5``, else ``curves.csv``, so that curves from other codes can be fitted by
writing a CSV with the columns d_x, d_y, d_z, F_x, F_y, F_z next to a minimal scene.toml).

Fitting range (as in the paper, "the entire deformation range prior to contact impingement"):
all contacts that are active (in the model, or carrying FEM force) of all loadings of a
material, at all steps before the first step at which the model -- at the fitted H -- has
impinging contact patches or no solution (see :mod:`sphere_triax.analysis.hardness_fit`).

Pure numpy/scipy; matplotlib is imported only inside :func:`plot_fig3` (Agg canvas).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sphere_triax import __version__
from sphere_triax.files import atomic_write_text
from sphere_triax.scene import AXES, load_scene

from .hardness_fit import (
    HardnessFit,
    Run,
    VariantFit,
    fit_hardness,
    fit_hardness_variant,
    load_curves,
    predict_forces,
)
from .truncated_sphere import CONSISTENCY_MODES, bulk_modulus, wall_response

__all__ = [
    "FIT_RANGE_NOTE",
    "MDR_SHAPE",
    "PAPER_TABLE1",
    "MaterialRuns",
    "MaterialTable",
    "Table1Result",
    "collect_runs",
    "dem_law_text",
    "engineering_strain",
    "model_limit",
    "paper_reference",
    "plot_fig3",
    "table1",
    "write_dem_parameters",
    "write_table1",
]

#: Table 1 of Frenning (2013), Materials Letters 92:365-368 ("Hardness (H) and root-mean-
#: square (RMS) error as obtained from curve fitting"), used ONLY as the reference column:
#: (yield stress sy [MPa], Poisson's ratio nu, H [MPa], RMS error [N]); E = 10 GPa, R0 = 0.5 mm.
PAPER_TABLE1: tuple[tuple[float, float, float, float], ...] = (
    (100.0, 0.3, 182.2, 5.8),
    (100.0, 0.4, 183.5, 6.1),
    (200.0, 0.3, 349.4, 9.2),
    (200.0, 0.4, 353.4, 10.1),
)

#: (a, b) of the MDR yield-pressure law, pY = Y (1.75 exp(-4.4 delta/R) + 1), used for the
#: strain-dependent variant with its shape fixed.
MDR_SHAPE = (1.75, 4.4)

FIT_RANGE_NOTE = (
    "Fitting range: all active contacts, all loadings, all steps before the model's contact "
    "impingement (the first step at which, at the fitted H, two contact patches of the "
    "truncated sphere touch or the cubic has no physical root; never re-entered)."
)

_DEFAULT_FIG3_MATERIAL = (100.0, 0.3)


# ------------------------------------------------------------------------------ helpers
def paper_reference(yield_stress: float, poisson: float) -> dict[str, float] | None:
    """The paper's Table 1 row for (sy, nu), or None if the paper has no such material."""
    for sy, nu, H, rms in PAPER_TABLE1:
        if math.isclose(sy, yield_stress, rel_tol=1e-9) and math.isclose(nu, poisson, rel_tol=1e-9):
            return {"H": H, "rms": rms}
    return None


def engineering_strain(run: Run, R0: float) -> np.ndarray:
    """max_i d_i / R0 over the existing wall pairs, per step (closure 2 d over diameter 2 R0)."""
    return np.max(np.where(run.walls, run.d, 0.0), axis=-1) / R0


def _loading_label(rates: Sequence[float], walls: Sequence[str]) -> str:
    label = ":".join(f"{float(v):g}" for v in rates)
    if set(walls) != set(AXES):  # e.g. the paper's unconfined uniaxial loading
        label += " (walls " + "".join(a for a in AXES if a in walls) + ")"
    return label


def _clean(obj: Any) -> Any:
    """JSON-able copy: numpy -> Python, non-finite floats -> None, tuples -> lists."""
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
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


def _fmt(v: float | None, spec: str = ".1f") -> str:
    return "n/a" if v is None or not math.isfinite(v) else format(v, spec)


# ------------------------------------------------------------------------- collect_runs
@dataclass(frozen=True)
class MaterialRuns:
    """All runs of one material (sy, nu): Runs with the loading label and folder of each."""

    yield_stress: float
    poisson: float
    young: float
    R0: float
    kappa: float
    runs: tuple[Run, ...]
    loadings: tuple[str, ...]  # loading label of each run ("1:1:0.5"; may repeat)
    run_dirs: tuple[Path, ...]

    @property
    def key(self) -> tuple[float, float]:
        return (self.yield_stress, self.poisson)


def collect_runs(run_dirs: Iterable[str | Path]) -> dict[tuple[float, float], MaterialRuns]:
    """Read every folder's scene.toml and curves; group by material (yield_stress, poisson).

    Run.walls comes from ``scene.loading.walls``, the loading label from the rates
    (``"1:1:0.5"``; ``" (walls z)"`` is appended when not all three wall pairs exist).  When a
    label occurs twice in a group, Run.name gets the folder name appended.  Rows with
    non-finite d or F on an existing wall are dropped.  Raises ValueError for a folder without
    ``material.yield_stress`` (an elastic run has no hardness) and for a group whose runs
    disagree in particle radius or Young's modulus (one R0 and kappa per material).
    """
    entries = []
    for folder in run_dirs:
        folder = Path(folder)
        scene = load_scene(folder / "scene.toml")
        if scene.material.yield_stress is None:
            raise ValueError(
                f"{folder}: scene has no material.yield_stress (purely elastic run); "
                "Table 1 fits a hardness to elastoplastic runs only"
            )
        curves = load_curves(folder)
        walls = np.array([a in scene.loading.walls for a in AXES])
        d, F = curves.d, curves.F
        finite = np.all(np.isfinite(np.where(walls, d, 0.0)), axis=1) & np.all(
            np.isfinite(np.where(walls, F, 0.0)), axis=1
        )
        label = _loading_label(scene.loading.rates, scene.loading.walls)
        entries.append((scene, folder, label, d[finite], F[finite], walls))
    if not entries:
        raise ValueError("no run folders given")

    grouped: dict[tuple[float, float], list] = {}
    for e in entries:
        m = e[0].material
        grouped.setdefault((float(m.yield_stress), float(m.poisson)), []).append(e)

    out = {}
    for key in sorted(grouped):
        items = grouped[key]
        for attr, what in (("radius", "particle radius"), ("young", "Young's modulus")):
            src = "particle" if attr == "radius" else "material"
            vals = {getattr(getattr(s, src), attr) for s, *_ in items}
            if len(vals) > 1:
                listing = ", ".join(
                    f"{f} ({getattr(getattr(s, src), attr):g})" for s, f, *_ in items
                )
                raise ValueError(
                    f"material sy={key[0]:g} MPa, nu={key[1]:g}: runs with different "
                    f"{what}s cannot share one R0/kappa: {listing}"
                )
        labels = [lab for _, _, lab, *_ in items]
        runs = []
        for k, (_, folder, label, d, F, walls) in enumerate(items):
            name = label if labels.count(label) == 1 else f"{label} [{folder.name or k}]"
            runs.append(Run(d, F, walls, name))
        names = [r.name for r in runs]
        if len(set(names)) < len(names):  # same folder name twice: fall back to an index
            runs = [Run(r.d, r.F, r.walls, f"{r.name} #{k}") for k, r in enumerate(runs)]
        s0 = items[0][0]
        out[key] = MaterialRuns(
            yield_stress=key[0],
            poisson=key[1],
            young=float(s0.material.young),
            R0=float(s0.particle.radius),
            kappa=float(bulk_modulus(s0.material.young, s0.material.poisson)),
            runs=tuple(runs),
            loadings=tuple(labels),
            run_dirs=tuple(f.resolve() for _, f, *_ in items),
        )
    return out


# --------------------------------------------------------------------------- model limit
def model_limit(
    run: Run,
    R0: float,
    kappa: float,
    H,
    consistency: str = "first_order",
    *,
    extrapolate: bool = True,
) -> dict[str, Any]:
    """Strain at which the model leaves its range (impingement or no root) along a run's path.

    The path is the run's d, linear between steps; the first crossing is located by bisection
    (to 1e-12 of a step).  If the model stays valid over the whole run and ``extrapolate``,
    the path is continued proportionally, d = s R0 d_last / max(d_last), up to s = 0.999.
    Returns {"strain", "d" (3,), "reason" ("impingement"/"no_solution"), "extrapolated",
    "searched_to_strain"}: strain None if no limit is found up to ``searched_to_strain``;
    ``extrapolated`` is True only for a limit found on the continuation beyond the data.
    """

    def state(dd):
        sol = wall_response(np.atleast_2d(dd), run.walls, R0, H, kappa, consistency=consistency)
        return bool(sol.valid[0]), bool(sol.solved[0])

    def strain_of(dd):
        return float(np.max(np.where(run.walls, dd, 0.0)) / R0)

    def bisect(a, b):  # state(a) valid, state(b) invalid; returns the last valid point, reason
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if state(a + mid * (b - a))[0]:
                lo = mid
            else:
                hi = mid
            if hi - lo < 1e-12:
                break
        solved = state(a + hi * (b - a))[1]
        return a + lo * (b - a), ("impingement" if solved else "no_solution")

    def found(dd, reason, extrapolated, searched):
        return {
            "strain": strain_of(dd),
            "d": dd,
            "reason": reason,
            "extrapolated": extrapolated,
            "searched_to_strain": searched,
        }

    sol = predict_forces(run, R0, kappa, H, consistency)
    valid = np.logical_and.accumulate(sol.valid)
    d = run.d
    s_data = float(np.max(engineering_strain(run, R0), initial=0.0))
    if not valid.all():
        k = int(np.argmin(valid))
        if k == 0:
            return found(d[0], "no_solution", False, s_data)
        dl, reason = bisect(d[k - 1], d[k])
        return found(dl, reason, False, s_data)
    searched = s_data
    if extrapolate:
        last = np.where(run.walls, d[-1], 0.0)
        top = float(np.max(last))
        s_last = top / R0
        if top > 0.0 and s_last < 0.999:
            direction = last / top
            s = np.linspace(s_last, 0.999, 1000)
            path = s[:, None] * R0 * direction
            ok = np.logical_and.accumulate(
                wall_response(path, run.walls, R0, H, kappa, consistency=consistency).valid
            )
            searched = 0.999
            if not ok.all():
                k = int(np.argmin(ok))
                if k > 0:
                    dl, reason = bisect(path[k - 1], path[k])
                    return found(dl, reason, True, searched)
    return {
        "strain": None,
        "d": None,
        "reason": None,
        "extrapolated": False,
        "searched_to_strain": searched,
    }


# --------------------------------------------------------------------------------- table1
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

    @property
    def key(self) -> tuple[float, float]:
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

    def to_dict(self) -> dict[str, Any]:
        m, f = self.material, self.fit
        runs = []
        for k, run in enumerate(m.runs):
            strain = engineering_strain(run, m.R0)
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
                    "model_limit": self.limits[k],
                }
            )

        def hfit(x: HardnessFit) -> dict[str, Any]:
            return {"H": x.H, "rms": x.rms, "n_points": x.n_points, "converged": x.points_converged}

        def vfit(x: VariantFit | None) -> dict[str, Any] | None:
            if x is None:
                return None
            return {
                "H_inf": x.H_inf,
                "a": x.a,
                "b": x.b,
                "free": list(x.free),
                "stderr": x.stderr,
                "rms": x.rms,
                "n_points": x.n_points,
                "converged": x.points_converged,
            }

        fo, ex = self.fit_first_order, self.fit_exact
        return _clean(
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
                "paper": self.paper,
                "rel_diff": self.rel_diff(),
                "runs": runs,
                "variant": {
                    "shape_fixed_mdr": vfit(self.variant_fixed),
                    "shape_free": vfit(self.variant_free),
                    "errors": self.variant_errors,
                },
                "consistency_comparison": {
                    "first_order": hfit(fo),
                    "exact": hfit(ex),
                    "H_exact_minus_first_order": ex.H - fo.H,
                    "H_rel_diff": (ex.H - fo.H) / fo.H,
                    "rms_exact_minus_first_order": ex.rms - fo.rms,
                },
                "sensitivity": self.sensitivity,
                "validity": {
                    "strain_min_model_limit": self.validity_strain_min,
                    "strain_max_fitted": self.fitted_strain_max,
                },
            }
        )


@dataclass
class Table1Result:
    materials: list[MaterialTable]
    run_dirs: tuple[Path, ...]
    options: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = (FIT_RANGE_NOTE,)
    version: str = __version__

    def material(self, yield_stress: float, poisson: float) -> MaterialTable:
        for t in self.materials:
            if math.isclose(t.key[0], yield_stress) and math.isclose(t.key[1], poisson):
                return t
        known = ", ".join(f"(sy={a:g}, nu={b:g})" for a, b in (t.key for t in self.materials))
        raise KeyError(f"no material sy={yield_stress:g}, nu={poisson:g} (have {known})")

    def to_dict(self) -> dict[str, Any]:
        return _clean(
            {
                "source": "Frenning, Mater. Lett. 92 (2013) 365-368, Table 1",
                "units": {"length": "mm", "force": "N", "stress": "MPa"},
                "package_version": self.version,
                "run_dirs": list(self.run_dirs),
                "options": self.options,
                "notes": list(self.notes),
                "materials": [t.to_dict() for t in self.materials],
            }
        )


def _normalise_sets(loading_sets) -> list[tuple[str, tuple[str, ...]]]:
    if loading_sets is None:
        return []
    if isinstance(loading_sets, Mapping):
        items = [(str(k), tuple(v)) for k, v in loading_sets.items()]
    else:
        items = [(" + ".join(s), tuple(s)) for s in (tuple(x) for x in loading_sets)]
    for label, names in items:
        if not names or any(not isinstance(n, str) for n in names):
            raise ValueError(f"loading set {label!r}: must be a non-empty list of loading labels")
    return items


def _refit(mat: MaterialRuns, keep, kw) -> HardnessFit:
    runs = [r for r, lab in zip(mat.runs, mat.loadings, strict=True) if keep(lab)]
    return fit_hardness(runs, mat.R0, mat.kappa, n_bootstrap=0, **kw)


def _sensitivity(mat: MaterialRuns, sets, kw) -> dict[str, Any]:
    labels = list(dict.fromkeys(mat.loadings))
    loo = []
    for out in labels if len(labels) > 1 else []:
        try:
            f = _refit(mat, lambda lab, out=out: lab != out, kw)
            loo.append({"left_out": out, "H": f.H, "rms": f.rms, "n_points": f.n_points})
        except ValueError as e:  # the remaining loadings have no usable points
            loo.append({"left_out": out, "H": None, "rms": None, "error": str(e)})
    ok = [e for e in loo if e["H"] is not None]
    res: dict[str, Any] = {"leave_one_out": loo}
    if ok:
        lo, hi = min(ok, key=lambda e: e["H"]), max(ok, key=lambda e: e["H"])
        res.update(
            H_min=lo["H"],
            H_max=hi["H"],
            left_out_at_min=lo["left_out"],
            left_out_at_max=hi["left_out"],
        )
    else:
        res.update(H_min=None, H_max=None, left_out_at_min=None, left_out_at_max=None)
        res["note"] = (
            "fewer than two loadings: no leave-one-loading-out refit possible"
            if len(labels) < 2
            else "no leave-one-loading-out subset has usable points"
        )
    if len(mat.runs) > len(labels):  # repeated loadings (e.g. two meshes): also drop single runs
        lro = []
        for k, run in enumerate(mat.runs):
            rest = [r for j, r in enumerate(mat.runs) if j != k]
            try:
                f = fit_hardness(rest, mat.R0, mat.kappa, n_bootstrap=0, **kw)
                lro.append({"left_out": run.name, "H": f.H, "rms": f.rms, "n_points": f.n_points})
            except ValueError as e:
                lro.append({"left_out": run.name, "H": None, "rms": None, "error": str(e)})
        res["leave_one_run_out"] = lro
        hs = [e["H"] for e in lro if e["H"] is not None]
        res["run_H_min"], res["run_H_max"] = (min(hs), max(hs)) if hs else (None, None)
    alt = []
    for label, names in sets:
        present = [n for n in names if n in labels]
        entry = {
            "label": label,
            "loadings": list(names),
            "missing": [n for n in names if n not in labels],
        }
        if not present:
            entry.update(H=None, rms=None, n_points=0, note="no run of this set for this material")
        else:
            try:
                f = _refit(mat, lambda lab, p=tuple(present): lab in p, kw)
                entry.update(H=f.H, rms=f.rms, n_points=f.n_points)
            except ValueError as e:
                entry.update(H=None, rms=None, n_points=0, error=str(e))
        alt.append(entry)
    res["alternative_sets"] = alt
    return res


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
) -> Table1Result:
    """Fit Table 1: one constant hardness per material over all its loadings.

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
    sets = _normalise_sets(loading_sets)
    all_labels = {lab for g in groups.values() for lab in g.loadings}
    unknown = sorted({n for _, names in sets for n in names} - all_labels)
    if unknown:
        raise ValueError(
            f"loading_sets name loadings {unknown} that no run has (known: {sorted(all_labels)})"
        )
    kw = {"max_strain": max_strain}
    tables = []
    for key, mat in groups.items():
        ctx = f"material sy={key[0]:g} MPa, nu={key[1]:g}"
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
        variants: dict[str, VariantFit | None] = {"fixed": None, "free": None}
        errors: dict[str, str] = {}
        if fit_variants:
            a, b = MDR_SHAPE
            for which, free in (("fixed", False), ("free", True)):
                try:
                    variants[which] = fit_hardness_variant(
                        mat.runs,
                        mat.R0,
                        mat.kappa,
                        fit_shape=free,
                        a=a,
                        b=b,
                        consistency=consistency,
                        **kw,
                    )
                except (ValueError, np.linalg.LinAlgError, FloatingPointError) as e:
                    errors[which] = f"{type(e).__name__}: {e}"
        limits = [_clean(model_limit(r, mat.R0, mat.kappa, main.H, consistency)) for r in mat.runs]
        fitted = [
            engineering_strain(r, mat.R0)[m.any(axis=1)]
            for r, m in zip(mat.runs, main.masks, strict=True)
        ]
        fitted = np.concatenate(fitted)
        tables.append(
            MaterialTable(
                material=mat,
                fit=main,
                fit_first_order=fits["first_order"],
                fit_exact=fits["exact"],
                variant_fixed=variants["fixed"],
                variant_free=variants["free"],
                variant_errors=errors,
                sensitivity=_clean(_sensitivity(mat, sets, {"consistency": consistency, **kw})),
                limits=limits,
                fitted_strain_max=float(fitted.max()) if fitted.size else 0.0,
                paper=paper_reference(*key),
            )
        )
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
    notes.append(
        "RMS = sqrt(mean((F_model - F_FEM)^2)) over the fitted (step, wall) points, F per wall "
        "in N."
    )
    notes.append(
        "CIs: Jacobian (t quantile, assumes independent residuals: optimistic) and bootstrap "
        "(percentile, whole runs resampled; degenerate (H, H) for a single run)."
    )
    return Table1Result(tables, run_dirs, options, tuple(notes))


# ---------------------------------------------------------------------------- write_table1
def _markdown(result: Table1Result) -> str:
    lines = [
        "# Table 1 -- hardness fits (Frenning, Mater. Lett. 92 (2013) 365-368)",
        "",
        f"Units: mm, N, MPa. Consistency: {result.options.get('consistency')}. "
        f"sphere_triax {result.version}.",
        "",
        "| sy (MPa) | nu | H ours (MPa) | H paper (MPa) | rel diff H | RMS ours (N) "
        "| RMS paper (N) | variant RMS fixed/free (N) | n loadings | n points |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for t in result.materials:
        rd = t.rel_diff()
        paper = t.paper or {}
        vr = "/".join(_fmt(v.rms, ".2f") if v else "n/a" for v in (t.variant_fixed, t.variant_free))
        rel = "n/a" if rd["H"] is None else f"{100 * rd['H']:+.2f} %"
        lines.append(
            f"| {t.key[0]:g} | {t.key[1]:g} | {t.fit.H:.1f} | {_fmt(paper.get('H'))} | {rel} "
            f"| {t.fit.rms:.2f} | {_fmt(paper.get('rms'))} | {vr} "
            f"| {len(set(t.material.loadings))} | {t.fit.n_points} |"
        )
    lines.append("")
    for t in result.materials:
        f, s = t.fit, t.sensitivity
        c = int(round(100 * f.confidence))
        lines += [
            f"## sy = {t.key[0]:g} MPa, nu = {t.key[1]:g}",
            "",
            f"- R0 = {t.material.R0:g} mm, E = {t.material.young:g} MPa, "
            f"kappa = {t.material.kappa:.2f} MPa; runs: {len(t.material.runs)}",
            f"- H = {f.H:.2f} MPa; {c} % CI Jacobian [{f.ci_jacobian[0]:.2f}, "
            f"{f.ci_jacobian[1]:.2f}], bootstrap [{f.ci_bootstrap[0]:.2f}, {f.ci_bootstrap[1]:.2f}]"
            f" ({f.bootstrap_H.size} resamples)",
        ]
        if t.paper:
            rd = t.rel_diff()
            lines.append(
                f"- paper: H = {t.paper['H']:g} MPa ({100 * rd['H']:+.2f} %), "
                f"RMS = {t.paper['rms']:g} N ({100 * rd['rms']:+.1f} %)"
            )
        fo, ex = t.fit_first_order, t.fit_exact
        lines.append(
            f"- consistency: first-order (Eq. 8) H = {fo.H:.3f} MPa, RMS = {fo.rms:.3f} N; "
            f"exact (Eq. 7) H = {ex.H:.3f} MPa, RMS = {ex.rms:.3f} N; "
            f"difference {100 * (ex.H - fo.H) / fo.H:+.3f} % in H"
        )
        for label, v in (("MDR shape fixed", t.variant_fixed), ("shape free", t.variant_free)):
            if v is None:
                err = t.variant_errors.get("fixed" if "fixed" in label else "free", "not fitted")
                lines.append(f"- variant ({label}): {err}")
            else:
                lines.append(
                    f"- variant ({label}): H_inf = {v.H_inf:.2f} MPa, a = {v.a:.3f}, "
                    f"b = {v.b:.3f}, RMS = {v.rms:.3f} N (constant H: {f.rms:.3f} N)"
                    + (
                        f"; degenerate (b ~ 0 or a ~ 0): a constant H = {v.H_inf * (1 + v.a):.2f}"
                        " MPa"
                        if "a" in v.free and (abs(v.b) < 1e-6 or abs(v.a) < 1e-6)
                        else ""
                    )
                )
        per = ", ".join(
            f"{r.name}: {rms:.2f} N ({n} pts)"
            for r, rms, n in zip(t.material.runs, f.rms_per_run, f.n_points_per_run, strict=True)
        )
        lines.append(f"- RMS per loading: {per}")
        if s.get("H_min") is not None:
            lines.append(
                f"- sensitivity (leave one loading out): H in [{s['H_min']:.2f}, "
                f"{s['H_max']:.2f}] MPa (min without {s['left_out_at_min']}, "
                f"max without {s['left_out_at_max']})"
            )
        else:
            lines.append(f"- sensitivity (leave one loading out): {s.get('note', 'n/a')}")
        if s.get("run_H_min") is not None:
            lines.append(
                f"- sensitivity (leave one run out): H in [{s['run_H_min']:.2f}, "
                f"{s['run_H_max']:.2f}] MPa"
            )
        for a in s.get("alternative_sets", []):
            lines.append(
                f"- sensitivity (set {a['label']}): H = {_fmt(a.get('H'), '.2f')} MPa, "
                f"RMS = {_fmt(a.get('rms'), '.2f')} N"
                + (f", missing {a['missing']}" if a["missing"] else "")
            )
        vmin = t.validity_strain_min
        lines.append(
            f"- validity: model limit (impingement) at strain {_fmt(vmin, '.4f')}; "
            f"largest fitted strain {t.fitted_strain_max:.4f}"
        )
        lines.append("")
    lines.append("## Notes")
    lines.append("")
    lines += [f"- {n}" for n in result.notes]
    lines.append("")
    return "\n".join(lines)


def write_table1(result: Table1Result, out_dir: str | Path) -> dict[str, Path]:
    """Write ``table1.json`` and ``table1.md`` into out_dir (each atomically: temp + rename)."""
    out_dir = Path(out_dir)
    data = result.to_dict()
    paths = {
        "json": atomic_write_text(
            out_dir / "table1.json", json.dumps(data, indent=2, allow_nan=False) + "\n"
        ),
        "md": atomic_write_text(out_dir / "table1.md", _markdown(result)),
    }
    return paths


# ------------------------------------------------------------------------------- Fig. 3
def _dense_path(d: np.ndarray, per_step: int = 10) -> np.ndarray:
    if d.shape[0] < 2:
        return d
    u = np.linspace(0.0, d.shape[0] - 1.0, (d.shape[0] - 1) * per_step + 1)
    return np.column_stack([np.interp(u, np.arange(d.shape[0]), d[:, i]) for i in range(3)])


def _pick_material(tables_or_groups, material):
    keys = list(tables_or_groups)
    if material is None:
        for k in keys:
            if math.isclose(k[0], _DEFAULT_FIG3_MATERIAL[0]) and math.isclose(
                k[1], _DEFAULT_FIG3_MATERIAL[1]
            ):
                return k
        return keys[0]
    for k in keys:
        if math.isclose(k[0], material[0]) and math.isclose(k[1], material[1]):
            return k
    have = ", ".join(f"(sy={a:g}, nu={b:g})" for a, b in keys)
    raise KeyError(f"no material sy={material[0]:g}, nu={material[1]:g} (have {have})")


def plot_fig3(
    result_or_runs: Table1Result | Iterable[str | Path],
    out_png: str | Path,
    *,
    material: tuple[float, float] | None = None,
    consistency: str | None = None,
    strain_max: float | None = None,
) -> dict[str, Any]:
    """Fig. 3 of the paper: FEM forces (symbols) and model forces at the fitted H (lines).

    ``result_or_runs``: a :class:`Table1Result`, or run folders (then H is fitted here, no
    bootstrap).  ``material`` = (sy, nu); default (100, 0.3) as in the paper, else the first.
    One colour per loading; the most deformed contacts (the wall pairs with the largest final
    d, all of them when tied) are drawn with filled symbols and solid lines, the others open /
    dashed.  The model line ends
    where the model reaches impingement (marked by a star).  The view is limited to
    ``strain_max`` (default: 1.1 x the largest impingement strain, or all data if the model
    never impinges) so that the steep stage-4 FEM forces do not flatten the fitted range.
    Returns a summary dict.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    if isinstance(result_or_runs, Table1Result):
        key = _pick_material({t.key: t for t in result_or_runs.materials}, material)
        t = result_or_runs.material(*key)
        mat, H = t.material, t.fit.H
        consistency = consistency or t.fit.consistency
    else:
        groups = collect_runs(result_or_runs)
        key = _pick_material(groups, material)
        mat = groups[key]
        consistency = consistency or "first_order"
        H = fit_hardness(mat.runs, mat.R0, mat.kappa, consistency=consistency, n_bootstrap=0).H

    fig = Figure(figsize=(6.4, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    colours = [f"C{k % 10}" for k in range(len(mat.runs))]
    markers = "osD^v<>ph"
    summary = {"material": key, "H": H, "consistency": consistency, "loadings": []}
    model_curves: list[tuple[np.ndarray, np.ndarray]] = []
    for k, run in enumerate(mat.runs):
        col, mk = colours[k], markers[k % len(markers)]
        strain = engineering_strain(run, mat.R0)
        final = np.where(run.walls, run.d[-1], -np.inf)
        main_axis = int(np.argmax(final))
        # every wall pair tied with the largest final d is "most deformed" (1:1:1: all three)
        main = np.isclose(final, final[main_axis], rtol=1e-9, atol=0.0) & run.walls
        lim = model_limit(run, mat.R0, mat.kappa, H, consistency, extrapolate=False)
        path = _dense_path(run.d)
        sol = wall_response(path, run.walls, mat.R0, H, mat.kappa, consistency=consistency)
        ok = np.logical_and.accumulate(sol.valid)
        if lim["d"] is not None:  # end the line at the last valid point of the bisection
            path = np.vstack([path[ok], lim["d"]])
            sol = wall_response(path, run.walls, mat.R0, H, mat.kappa, consistency=consistency)
            ok = np.logical_and.accumulate(sol.valid)
        x_model = np.max(np.where(run.walls, path, 0.0), axis=1) / mat.R0
        F_model = np.where(ok[:, None], sol.forces, np.nan)
        model_curves.append((x_model, F_model))
        for i in range(3):
            if not run.walls[i]:
                continue
            if not (np.any(run.F[:, i] != 0.0) or np.any(np.nan_to_num(F_model[:, i]) != 0.0)):
                continue
            filled = bool(main[i])
            ax.plot(
                strain,
                run.F[:, i],
                linestyle="none",
                marker=mk,
                markersize=5,
                color=col,
                markerfacecolor=col if filled else "none",
                zorder=3 if filled else 2,
            )
            ax.plot(
                x_model,
                F_model[:, i],
                color=col,
                linestyle="-" if filled else "--",
                linewidth=1.6 if filled else 1.0,
                zorder=3 if filled else 2,
            )
        entry = {
            "name": run.name,
            "main_axis": AXES[main_axis],
            "main_axes": "".join(a for a, m in zip(AXES, main, strict=True) if m),
            "impingement_strain": None,
        }
        if lim["strain"] is not None and np.any(ok):
            j = int(np.flatnonzero(ok)[-1])
            ax.plot(
                x_model[j],
                F_model[j, main_axis],
                marker="*",
                markersize=12,
                color=col,
                markeredgecolor="k",
                zorder=4,
            )
            entry["impingement_strain"] = lim["strain"]
        summary["loadings"].append(entry)
    handles = [
        Line2D([], [], color=colours[k], marker=markers[k % len(markers)], label=run.name)
        for k, run in enumerate(mat.runs)
    ]
    handles += [
        Line2D([], [], color="k", marker="o", linestyle="none", label="FEM, most deformed"),
        Line2D([], [], color="k", marker="o", mfc="none", linestyle="none", label="FEM, others"),
        Line2D([], [], color="k", linestyle="-", label=f"model, H = {H:.1f} MPa"),
        Line2D([], [], color="k", linestyle="--", label="model, others"),
        Line2D([], [], color="k", marker="*", linestyle="none", label="model impingement"),
    ]
    ax.legend(handles=handles, fontsize=7, loc="upper left")
    ax.set_xlabel("engineering strain max d_i / R0")
    ax.set_ylabel("contact force F (N)")
    ax.set_title(f"sy = {key[0]:g} MPa, nu = {key[1]:g}: model (lines) vs FEM (symbols)")
    lims = [e["impingement_strain"] for e in summary["loadings"] if e["impingement_strain"]]
    data_max = max(float(engineering_strain(r, mat.R0).max()) for r in mat.runs)
    if strain_max is None:
        strain_max = min(data_max, 1.1 * max(lims)) if lims else data_max
    strain_max = strain_max if strain_max > 0 else 1.0
    # y range: what the model covers (FEM up to the last impingement, model lines); the steep
    # stage-4 FEM forces beyond it leave the top of the frame
    s_y = min(strain_max, max(lims)) if lims else strain_max
    shown = [r.F[engineering_strain(r, mat.R0) <= s_y * (1 + 1e-9)][:, r.walls] for r in mat.runs]
    for x, Fm in model_curves:
        v = Fm[x <= strain_max * (1 + 1e-9)]
        shown.append(v[np.isfinite(v)])
    f_top = max([float(np.nanmax(v)) for v in shown if v.size] + [1e-9])
    ax.set_xlim(0.0, 1.02 * strain_max)
    ax.set_ylim(0.0, 1.25 * f_top)
    summary["strain_max"] = strain_max
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out_png.parent, prefix=f".{out_png.name}.", suffix=".png")
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=150)
        os.replace(tmp, out_png)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    summary["path"] = out_png
    return _clean(summary)


# ----------------------------------------------------------------------- DEM parameters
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
        "of this file. "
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


def write_dem_parameters(result: Table1Result, out_dir: str | Path) -> list[Path]:
    """One JSON per material, ``dem_sy{sy:g}_nu{nu:g}.json``, enough to implement the law."""
    out_dir = Path(out_dir)
    paths = []
    for t in result.materials:
        m, f = t.material, t.fit

        def variant(v: VariantFit | None, err: str | None):
            if v is None:
                return {"error": err or "not fitted"}
            return {
                "H_inf": v.H_inf,
                "a": v.a,
                "b": v.b,
                "free": list(v.free),
                "stderr": v.stderr,
                "rms": v.rms,
            }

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
                "shape_free": variant(t.variant_free, t.variant_errors.get("free")),
                "shape_fixed_mdr": variant(t.variant_fixed, t.variant_errors.get("fixed")),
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
            "provenance": {
                "run_dirs": list(m.run_dirs),
                "loadings": list(m.loadings),
                "package": "sphere_triax",
                "package_version": result.version,
                "fit_range": FIT_RANGE_NOTE,
            },
        }
        name = f"dem_sy{m.yield_stress:g}_nu{m.poisson:g}.json"
        text = json.dumps(_clean(data), indent=2, allow_nan=False) + "\n"
        paths.append(atomic_write_text(out_dir / name, text))
    return paths
