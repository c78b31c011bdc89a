"""Which RMS did the paper report?  Candidate definitions side by side.

Units: N.  All at the fitted hardness of Table 1 (one H per material; the point set of a
definition does not refit H).  A definition is one choice on each of four axes:

counting -- what one residual is, and what the sum of squares is divided by.  e = F_model -
    F_FEM of one wall, in N, full particle.  The FEM is an octant (ours, and the paper's:
    "one octant of the particles was discretised"); its reaction on the octant's quarter of
    a patch is reported times 4, so both walls of an axis carry the same force in the FEM as
    in the model, and the residuals of the two walls of an axis are identical.  (Had the
    paper fitted the octant's own reactions, a quarter of the full forces, its RMS would be
    4 x smaller than ours, not 1.8-2.3 x larger.)  Counting
    "per wall" (6 per step) or "per axis" / "per pair of opposite walls" (3 per step) with a
    mean over the residuals therefore gives the same number ("contact").  They differ only
    when the pair is lumped or the normalisation is per step:

    * ``contact``: sqrt(mean e^2) over (step, wall) points = over (step, axis) points;
    * ``pair_squares``: the two walls' squares summed per axis, mean over (step, axis):
      sqrt(2) x contact;
    * ``pair_force``: the pair's total 2F per axis: 2 x contact;
    * ``step_axes``: the force vector's error norm per step, sqrt(sum_axes e^2), RMS over
      steps: sqrt(3) x contact when three axes are loaded;
    * ``step_walls``: the same over the six walls: sqrt(6) x contact.

aggregation -- ``pooled`` over every loading's points (Table 1 today), or per loading first
    and then the ``mean`` of the per-loading RMS, or their ``quadratic_mean`` (each loading
    weighted equally; pooled weights loadings by their point counts).

range -- which steps: ``model_impingement`` (the Table 1 points: before the model, at the
    fitted H, has impinging patches or no root); ``fem_patches`` (before the FEM's contact
    patches meet: first step at which A_i / pi >= r_j^2 for two walls i != j, A_i the FEM
    contact area of wall i from the curve columns A_x, A_y, A_z; a disc of area A_i around the
    pole of wall i reaches the plane of wall j there; for the truncated sphere this is exactly
    r_i^2 + r_j^2 <= R^2); ``fem_stage4`` (before the FEM's onset of elastic volume reduction
    in stages.json; on the ci runs it falls at or just before the model's impingement);
    ``whole_curve`` (every step where the model has a root).
    FEM ranges use the model past its own impingement where it still has a root; steps without
    one are left out and counted.

uniaxial -- ``without`` or ``with`` the runs that have one wall pair only (the paper's
    unconfined uniaxial loading, rates 0:0:1, walls z).

A definition reproduces the paper when ours / paper lies within 1 +- REPRODUCE_TOL for all
four materials.  REPRODUCE_TOL = 7.5 % is half the smallest gap between two counting
factors (2 / sqrt(3) = 1.155): a narrower window could miss the right one through our H
being 1-2 % off the paper's, a wider one could not tell neighbouring definitions apart.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .hardness_fit import HardnessFit, fit_points, predict_forces
from .paper import paper_reference
from .runs import MaterialRuns
from .stages import read_stages, step_stages

__all__ = [
    "AGGREGATIONS",
    "COUNTINGS",
    "RANGES",
    "REPRODUCE_TOL",
    "UNIAXIAL",
    "RmsDefinition",
    "compare_with_paper",
    "fem_patch_impingement",
    "material_rms_definitions",
    "shown_definitions",
]

COUNTINGS = {
    "contact": "per wall = per axis: sqrt(mean e^2) over (step, wall)",
    "pair_squares": "per pair, squares of its two walls summed: sqrt(2) x contact",
    "pair_force": "per pair, its force 2F: 2 x contact",
    "step_axes": "per step, error norm over the axes; RMS over steps",
    "step_walls": "per step, error norm over the six walls; RMS over steps",
}
AGGREGATIONS = {
    "pooled": "all loadings' points pooled",
    "mean_per_loading": "mean of the per-loading RMS",
    "quadratic_mean_per_loading": "sqrt(mean of the per-loading RMS^2)",
}
RANGES = {
    "model_impingement": "before the model's impingement (Table 1 points)",
    "fem_patches": "before the FEM's contact patches meet (A_x, A_y, A_z)",
    "fem_stage4": "before the FEM's onset of elastic volume reduction (stages.json)",
    "whole_curve": "every step where the model has a root",
}
UNIAXIAL = {"without": "without uniaxial runs", "with": "with uniaxial runs"}
REPRODUCE_TOL = 0.075
AREA_COLUMNS = ("A_x", "A_y", "A_z")


@dataclass(frozen=True)
class RmsDefinition:
    counting: str
    aggregation: str
    range: str
    uniaxial: str

    @property
    def key(self) -> str:
        return f"{self.counting}/{self.aggregation}/{self.range}/{self.uniaxial}"

    @property
    def label(self) -> str:
        return (
            f"{self.counting}, {self.aggregation.replace('_', ' ')}, "
            f"{self.range.replace('_', ' ')}, {self.uniaxial} uniaxial"
        )


BASELINE = RmsDefinition("contact", "pooled", "model_impingement", "without")


def all_definitions() -> list[RmsDefinition]:
    return [RmsDefinition(*c) for c in itertools.product(COUNTINGS, AGGREGATIONS, RANGES, UNIAXIAL)]


def shown_definitions(closest: str | None) -> list[RmsDefinition]:
    """The definitions table1.md shows: the baseline (Table 1's RMS), every one-choice change
    of it, and the closest match."""
    b = BASELINE
    shown = [b]
    for field_name, choices in (
        ("counting", COUNTINGS),
        ("aggregation", AGGREGATIONS),
        ("range", RANGES),
        ("uniaxial", UNIAXIAL),
    ):
        for c in choices:
            if c != getattr(b, field_name):
                shown.append(RmsDefinition(**{**b.__dict__, field_name: c}))
    if closest is not None and closest not in {d.key for d in shown}:
        shown.append(RmsDefinition(*closest.split("/")))
    return shown


def fem_patch_impingement(run, R0: float) -> np.ndarray | None:
    """(steps,) True from the first step at which two FEM contact patches meet, or None if
    the run has no A_x, A_y, A_z columns.  Patch i (area A_i, mm^2, full particle) taken as a
    disc around its pole reaches the plane of wall j when A_i / pi >= r_j^2."""
    if not all(k in run.columns for k in AREA_COLUMNS):
        return None
    A = np.column_stack([np.asarray(run.columns[k], float) for k in AREA_COLUMNS])
    r = R0 - run.d
    met = np.zeros(len(A), bool)
    for i in range(3):
        for j in range(3):
            if i != j and run.walls[i] and run.walls[j]:
                met |= (A[:, i] > 0) & (A[:, j] > 0) & (A[:, i] / np.pi >= r[:, j] ** 2)
    return np.logical_or.accumulate(met)


def _range_windows(mat: MaterialRuns, rng: str) -> tuple[list[np.ndarray] | None, str]:
    """Per run the (steps,) window of a FEM range or of the whole curve, and a note ('' or
    why the range is n/a, then None)."""
    if rng == "whole_curve":
        return [np.ones(len(run.d), bool) for run in mat.runs], ""
    windows, missing, no_event = [], [], []
    for k, run in enumerate(mat.runs):
        if rng == "fem_patches":
            met = fem_patch_impingement(run, mat.R0)
            if met is None:
                missing.append(run.name)
                continue
            windows.append(~met)
        else:  # fem_stage4
            stages = step_stages(run.d, read_stages(mat.run_dirs[k]), mat.R0)
            if stages is None:
                missing.append(run.name)
                continue
            if not (stages == 4).any():
                no_event.append(run.name)
            windows.append(stages < 4)
    if missing:
        what = "columns A_x, A_y, A_z" if rng == "fem_patches" else "stages.json"
        return None, f"n/a: no {what} in {', '.join(missing)}"
    note = f"no stage 4 detected (whole run) in {', '.join(no_event)}" if no_event else ""
    return windows, note


def _stat(pairs, counting):
    """(rms, n_points, n_steps) of (residual, mask) pairs for one counting."""
    sq = [np.where(m, e, 0.0) ** 2 for e, m in pairs]
    n_points = sum(int(m.sum()) for _, m in pairs)
    n_steps = sum(int(m.any(axis=1).sum()) for _, m in pairs)
    total = sum(float(s.sum()) for s in sq)
    if n_points == 0:
        return math.nan, 0, 0
    factor = {"contact": 1.0, "pair_squares": 2.0, "pair_force": 4.0}
    if counting in factor:
        return math.sqrt(factor[counting] * total / n_points), n_points, n_steps
    walls = 2.0 if counting == "step_walls" else 1.0
    return math.sqrt(walls * total / n_steps), n_points, n_steps


def material_rms_definitions(
    mat: MaterialRuns,
    fit: HardnessFit,
    force_tol: float = 0.0,
    unconfined: MaterialRuns | None = None,
) -> list[dict[str, Any]]:
    """Every candidate definition for one material at the fitted H: one dict per definition
    (key, the four choices, rms in N or None, n_points, n_steps, n_runs, n_unsolved, note).

    ``mat``: the runs ``fit`` was made on (its masks are the model-impingement range);
    ``unconfined``: the material's one-wall-pair runs that the fit left out, if any, added for
    the "with uniaxial" definitions at the same H (their model-impingement range is every
    step where the model has a root: one contact never impinges)."""
    fit_masks = list(fit.masks)
    if unconfined is not None and unconfined.runs:
        fit_masks += [
            fit_points(
                run,
                predict_forces(run, mat.R0, mat.kappa, fit.H, fit.consistency),
                mat.R0,
                fit.max_strain,
                force_tol,
            )
            for run in unconfined.runs
        ]
        mat = replace(
            mat,
            runs=mat.runs + unconfined.runs,
            loadings=mat.loadings + unconfined.loadings,
            run_dirs=mat.run_dirs + unconfined.run_dirs,
        )
    residuals, base, unsolved = [], [], []
    for run in mat.runs:
        sol = predict_forces(run, mat.R0, mat.kappa, fit.H, fit.consistency)
        e = sol.forces - run.F
        touching = run.walls[None, :] & (sol.active | (run.F > force_tol))
        residuals.append(np.where(np.isfinite(e), e, 0.0))
        base.append(touching & np.isfinite(e))
        unsolved.append(touching & ~np.isfinite(e))
    uni = [int(run.walls.sum()) == 1 for run in mat.runs]
    rows = []
    for rng in RANGES:
        if rng == "model_impingement":
            masks, n_out, note = fit_masks, [0] * len(mat.runs), ""
        else:
            windows, note = _range_windows(mat, rng)
            masks, n_out = [], [0] * len(mat.runs)
            if windows is not None:
                masks = [b & w[:, None] for b, w in zip(base, windows, strict=True)]
                n_out = [
                    int((u & w[:, None]).sum()) for u, w in zip(unsolved, windows, strict=True)
                ]
        for which in UNIAXIAL:
            keep = [k for k in range(len(mat.runs)) if which == "with" or not uni[k]]
            why = note if note.startswith("n/a") else ""
            if which == "with" and not any(uni):
                why = "n/a: no uniaxial run"
            for counting, agg in itertools.product(COUNTINGS, AGGREGATIONS):
                d = RmsDefinition(counting, agg, rng, which)
                row = {"key": d.key, **d.__dict__, "label": d.label}
                if why or not keep:
                    rows.append(
                        {
                            **row,
                            "rms": None,
                            "n_points": 0,
                            "n_steps": 0,
                            "n_runs": 0,
                            "n_unsolved": 0,
                            "note": why or "n/a: no run",
                        }
                    )
                    continue
                pairs = [(residuals[k], masks[k]) for k in keep]
                rms, n_pts, n_steps = _stat(pairs, counting)
                if agg != "pooled":
                    groups: dict[str, list] = {}
                    for k, pair in zip(keep, pairs, strict=True):
                        groups.setdefault(mat.loadings[k], []).append(pair)
                    per = np.array([_stat(g, counting)[0] for g in groups.values()])
                    per = per[np.isfinite(per)]
                    if not per.size:
                        rms = math.nan
                    elif agg == "mean_per_loading":
                        rms = float(np.mean(per))
                    else:
                        rms = float(np.sqrt(np.mean(per**2)))
                rows.append(
                    {
                        **row,
                        "rms": rms,
                        "n_points": n_pts,
                        "n_steps": n_steps,
                        "n_runs": len(keep),
                        "n_unsolved": sum(n_out[k] for k in keep),
                        "note": note,
                    }
                )
    return rows


def compare_with_paper(tables) -> dict[str, Any]:
    """Every definition beside the paper's RMS for every material with a Table 1 row.

    Returns {"rows": [...], "reproducing": [keys], "closest": key, "tolerance"}: a row per
    (definition, material) with ours, the paper's and ours / paper; ``reproducing`` lists the
    definitions within 1 +- REPRODUCE_TOL in every material; ``closest`` the one whose worst
    |ln(ours / paper)| is smallest.
    """
    rows = []
    worst: dict[str, float] = {}
    for t in tables:
        paper = paper_reference(*t.key)
        for d in t.rms_definitions or []:
            ours = d["rms"]
            ratio = (
                None
                if paper is None or ours is None or not math.isfinite(ours)
                else (ours / paper["rms"])
            )
            rows.append(
                {
                    **d,
                    "yield_stress": t.key[0],
                    "poisson": t.key[1],
                    "H": t.fit.H,
                    "paper_rms": None if paper is None else paper["rms"],
                    "ratio": ratio,
                }
            )
            if paper is not None:
                bad = math.inf if not ratio else abs(math.log(ratio))  # None or 0: no match
                worst[d["key"]] = max(worst.get(d["key"], 0.0), bad)
    ok = [k for k, w in worst.items() if w <= math.log(1.0 + REPRODUCE_TOL)]
    finite = {k: w for k, w in worst.items() if math.isfinite(w)}
    closest = min(finite, key=finite.get) if finite else None
    return {
        "rows": rows,
        "reproducing": ok,
        "closest": closest,
        "closest_worst_ratio": None if closest is None else math.exp(finite[closest]),
        "tolerance": REPRODUCE_TOL,
    }
