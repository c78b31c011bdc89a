"""The accuracy-vs-time front of a sweep (sweep.py): each run's error against the sweep's
reference, its cost, the Pareto set, a markdown table, a JSON file and a log-log plot.

It reads the run folders only (curves.csv, run.json, sweep.json), so a sweep run in parts
gets one table; a run missing from DIR is read from the copy kept in RESULTS/runs
(sweep.keep_run), so the committed results rebuild the front. No DOLFINx (numpy, the
analytic model, matplotlib's Agg canvas).

Reference, per loading. The anchor is the finest point: the most estimated dofs (mesh
size, pole size and degree together), then the highest quadrature degree, then the smallest
step (or [sweep] reference). The points whose scene differs from the anchor's only in
stepping.max_strain_increment and stepping.richardson give sub-step sequences (a Richardson run
gives two: F(h) and F(2h) = 2 F - F_est); the two finest, if each reported interval has r
times the sub-steps in one as in the other, give the first-order Richardson extrapolation
F_ref = (r F_fine - F_coarse) / (r - 1) (the load-step error is first order:
benchmarks/results/step_accuracy.md; a third sequence gives the observed order). Otherwise
F_ref is the finest run's force. In a sweep run in parts, sequences whose runs have not
completed are left out and the text names them. The mesh error of the anchor is not
extrapolated; the table says which runs the reference is.

Step convergence: every set of three or more plain runs of one scene whose sub-steps halve
exactly gives F(h) - F(h/2) and the observed order per checked strain (its own section).

Walls of equal rate (all three of 1:1:1) get the mean of their reference forces: the exact
solution loads them equally, and the mean drops the anchor mesh's asymmetric error.

Error of a run at a checked strain: F / F_ref - 1 for the moving wall with the largest
|F / F_ref - 1|, with its sign (a Richardson run: its extrapolated force). The plot and the
Pareto set use the largest |error| over the checked strains, against the run's wall time.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import json
import math
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sphere_triax.files import atomic_copy, atomic_savefig, atomic_write_text
from sphere_triax.scene import Scene
from sphere_triax.sweep import COST, Sweep, SweepRun, cpu_model, finished_run, keep_run

OUTPUTS = ("front.md", "front.json", "front.png")
FIT_TABLE = "fit/table1/table1.md"  # the [fit] hardness table (table1.json stays in DIR)
STATUS_MISSING = "not run"


# --------------------------------------------------------------------------- run data
@dataclass
class RunResult:
    run: SweepRun
    cost: dict[str, Any] | None  # sweep.json of a finished run, else None
    forces: np.ndarray | None = None  # (strains, 3) F at the checked strains (nan: missing)
    estimates: np.ndarray | None = None  # (strains, 3) F_est of a Richardson run
    root: Path | None = None  # where its folder was read: DIR, or RESULTS (a kept run)

    @property
    def status(self) -> str:
        return self.cost["status"] if self.cost else STATUS_MISSING

    @property
    def completed(self) -> bool:
        return self.status == "completed"

    def value(self) -> np.ndarray | None:
        """The run's best force: the extrapolated one of a Richardson run."""
        return self.estimates if self.estimates is not None else self.forces


def read_csv_columns(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = [row for row in csv.reader(fh) if row]
    header = rows[0]
    data = np.array([[float(c) for c in row] for row in rows[1:]], float).reshape(-1, len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


def at_strains(columns: dict[str, np.ndarray], strains, names) -> np.ndarray:
    """(strains, len(names)) values at the rows whose strain is a checked strain (nan where
    the run has no such row, e.g. it stopped before)."""
    out = np.full((len(strains), len(names)), np.nan)
    for i, s in enumerate(strains):
        rows = np.flatnonzero(np.isclose(columns["strain"], s, rtol=0.0, atol=1e-9))
        if rows.size == 1:
            out[i] = [columns[n][rows[0]] for n in names]
    return out


def read_result(out: Path, run: SweepRun, strains, kept: Path | None = None) -> RunResult:
    found = finished_run((out, kept), run)
    if found is None:
        return RunResult(run, None)
    root, cost = found
    cols = read_csv_columns(root / run.folder / "curves.csv")
    forces = at_strains(cols, strains, ("F_x", "F_y", "F_z"))
    est = None
    if run.scene.stepping.richardson:
        est = at_strains(cols, strains, ("F_x_est", "F_y_est", "F_z_est"))
    return RunResult(run, cost, forces, est, root)


# ---------------------------------------------------------------------------- reference
def substep_counts(scene: Scene, strains) -> list[tuple[tuple[int, ...], str]]:
    """Sub-steps per reported interval of each run a scene makes (as stepping.py splits
    them): [(counts, "fine")] for a plain run, and (counts of 2h, "coarse") too for
    Richardson (its fine run refines the coarse one twice)."""
    h = scene.stepping.max_strain_increment
    lengths = np.diff((0.0, *strains))
    if not scene.stepping.richardson:
        return [(tuple(max(1, math.ceil(L / h - 1e-9)) for L in lengths), "fine")]
    coarse = tuple(max(1, math.ceil(L / (2 * h) - 1e-9)) for L in lengths)
    return [(tuple(2 * c for c in coarse), "fine"), (coarse, "coarse")]


def fineness(scene: Scene) -> tuple:
    """Sort key, finest first: most (estimated) dofs, which weighs size, pole size and
    degree together; then the higher quadrature degree; then the smaller step."""
    from sphere_triax.estimate import estimate

    return (
        -estimate(scene).dofs,
        -scene.mesh.resolved_quadrature_degree(),
        scene.stepping.max_strain_increment,
    )


def _without_step(scene: Scene) -> Scene:
    """The scene but for how it steps: the runs that one load-step extrapolation combines.
    The step control by stiffening counts as stepping (a Richardson run has it off)."""
    stepping = dataclasses.replace(
        scene.stepping, max_strain_increment=1.0, richardson=False, stiffening_limit=0.0
    )
    return dataclasses.replace(scene, stepping=stepping)


@dataclass
class Reference:
    loading: str
    forces: np.ndarray | None  # (strains, 3); None while a run it needs is missing
    how: str
    points: tuple[str, ...] = ()
    observed_order: list[float] | None = None


def equal_rate_groups(scene: Scene) -> list[list[int]]:
    """Declared walls that move at the same rate, in groups of two or more: the exact
    solution loads them equally (the octant's problem is symmetric under swapping them)."""
    groups: dict[float, list[int]] = {}
    for i in scene.wall_axes():
        groups.setdefault(scene.loading.rates[i], []).append(i)
    return [g for g in groups.values() if len(g) > 1]


def symmetrised(forces: np.ndarray, scene: Scene) -> np.ndarray:
    """``forces`` with each equal-rate group of walls replaced by its mean: the symmetric
    part of a discrete solution, which drops the mesh's asymmetric error (on a free mesh the
    three walls of 1:1:1 differ by 0.6-2 %, the wall spread)."""
    out = np.array(forces, dtype=float, copy=True)
    for g in equal_rate_groups(scene):
        out[:, g] = out[:, g].mean(axis=1, keepdims=True)
    return out


def reference_for(sweep: Sweep, loading: str, results: dict[str, RunResult]) -> Reference:
    """The reference forces of ``loading`` (see the module docstring); ``results`` by
    run name. Walls of equal rate get the mean of their reference forces (symmetrised)."""
    ref = _unsymmetrised_reference(sweep, loading, results)
    if ref.forces is None:
        return ref
    anchor = next(r for r in sweep.runs_of(loading) if r.point == ref.points[0]).scene
    groups = equal_rate_groups(anchor)
    if not groups:
        return ref
    names = "; ".join(", ".join("xyz"[i] for i in g) for g in groups)
    spread = wall_spread(ref.forces, anchor)
    how = (
        f"{ref.how}; averaged over the walls of equal rate ({names}), which the exact "
        "solution loads equally"
    )
    if spread is not None:
        how += f" (the spread of the fastest ones before averaging: up to {_abs_pct(spread)})"
    return dataclasses.replace(ref, forces=symmetrised(ref.forces, anchor), how=how)


def _unsymmetrised_reference(
    sweep: Sweep, loading: str, results: dict[str, RunResult]
) -> Reference:
    runs = sweep.runs_of(loading)
    if sweep.reference is not None:
        anchor = next(r for r in runs if r.point == sweep.reference)
    else:
        anchor = min(runs, key=lambda r: fineness(r.scene))  # the first of equals
    group = [r for r in runs if _without_step(r.scene) == _without_step(anchor.scene)]
    providers: dict[tuple[int, ...], list[tuple[SweepRun, str]]] = {}
    for r in group:
        for counts, kind in substep_counts(r.scene, sweep.strains):
            providers.setdefault(counts, []).append((r, kind))
    finest = sorted(providers, key=lambda c: -sum(c))

    def value(counts):
        for r, kind in providers[counts]:
            res = results[r.name]
            if res.completed:
                if kind == "fine":
                    return res.forces, r.point
                return 2.0 * res.forces - res.estimates, r.point
        return None, " or ".join(sorted({r.point for r, _ in providers[counts]}))

    m = anchor.scene.mesh
    mesh = f"mesh {m.size:g} mm, pole {m.resolved_pole_size():g} mm, P{m.degree}"
    # A sweep run in parts: sub-step sequences whose runs have not completed yet are left
    # out, and the text says so (the reference moves when they complete).
    available = [c for c in finest if value(c)[0] is not None]
    if not available:
        return Reference(loading, None, f"pending: {value(finest[0])[1]} has not completed")
    # every sequence finer than the coarser of the two used moves the reference once done
    used = available[:2]
    pending = [value(c)[1] for c in finest if c not in available and sum(c) > sum(used[-1])]
    later = (
        f" (not completed yet: {', '.join(pending)}; the reference changes when they complete)"
        if pending
        else ""
    )
    finest = available
    F1, p1 = value(finest[0])
    n1 = sum(finest[0])
    if len(finest) == 1:
        how = (
            f"the finest run, {p1} ({mesh}, {n1} sub-steps); no other step size of the same "
            "scene to extrapolate from" + later
        )
        return Reference(loading, F1, how, (p1,))
    F2, p2 = value(finest[1])
    ratios = np.array(finest[0]) / np.array(finest[1])
    if not np.allclose(ratios, ratios[0], rtol=1e-12, atol=0.0):
        how = (
            f"the finest run, {p1} ({mesh}, {n1} sub-steps), not extrapolated: its sub-steps "
            f"and those of {p2} are not in the same ratio in every interval" + later
        )
        return Reference(loading, F1, how, (p1,))
    r = float(ratios[0])
    forces = (r * F1 - F2) / (r - 1.0)
    how = (
        f"Richardson extrapolation (first order) in the load step at {mesh}: "
        f"F_ref = ({r:g} F[{p1}] - F[{p2}]) / {r - 1:g} ({n1} and {sum(finest[1])} sub-steps)"
    )
    order = None
    if len(finest) >= 3:
        F3, _ = value(finest[2])
        r23 = np.array(finest[1]) / np.array(finest[2])
        if F3 is not None and np.allclose(r23, r, rtol=1e-12):
            axis = _fastest(anchor.scene)
            with np.errstate(divide="ignore", invalid="ignore"):
                order = list(
                    np.log(np.abs(F3[:, axis] - F2[:, axis]) / np.abs(F2[:, axis] - F1[:, axis]))
                    / np.log(r)
                )
            how += "; observed order from the three finest: " + " / ".join(
                f"{p:.2f}" for p in order
            )
    cutbacks = sum(results[x.name].cost["cutbacks"] for x in group if results[x.name].completed)
    if cutbacks:
        how += f" ({cutbacks} cutbacks in these runs: their sequences are not exactly nested)"
    controlled = [
        x.point for x in group if x.point in (p1, p2) and x.scene.stepping.stiffening_limit
    ]
    if controlled:
        how += (
            f" (the step control by stiffening was on in {', '.join(sorted(set(controlled)))}: "
            "where it shortened sub-steps, the sequences are not exactly nested)"
        )
    how += later
    return Reference(loading, forces, how, (p1, p2), order)


@dataclass
class StepSeries:
    """Plain runs of one scene at three or more load steps, each half the last: how the
    step error actually falls (the check Richardson needs before it is trusted)."""

    loading: str
    label: str  # the scene without its step (mesh, pole, degree, ...)
    points: tuple[str, ...]  # coarsest first
    steps: tuple[float, ...]
    cutbacks: tuple[int, ...]  # per run: a cutback breaks the exact nesting locally
    # per checked strain, F(h) - F(h/2) of each consecutive pair, relative to F_ref
    differences: list[list[float]]
    orders: list[list[float]]  # per strain, log2 of each ratio of consecutive differences


def step_series(sweep: Sweep, loading: str, results: dict[str, RunResult], ref: Reference):
    """Every set of completed plain runs of ``loading`` that differ only in the step and
    whose sub-steps nest exactly (ratio 2 in every reported interval), three or more long."""
    if ref.forces is None:
        return []
    groups: list[tuple[Scene, list[SweepRun]]] = []  # scenes hold dicts: not hashable
    for r in sweep.runs_of(loading):
        if r.scene.stepping.richardson or not results[r.name].completed:
            continue
        key = _without_step(r.scene)
        match = next((g for k, g in groups if k == key), None)
        if match is None:
            groups.append((key, [r]))
        else:
            match.append(r)
    out = []
    for _, runs in groups:
        runs.sort(key=lambda r: -r.scene.stepping.max_strain_increment)
        counts = [np.array(substep_counts(r.scene, sweep.strains)[0][0]) for r in runs]
        chain: list[int] = []
        for start in range(len(runs)):  # the longest halving chain from any start
            links = [start]
            for k in range(start + 1, len(runs)):
                if np.array_equal(counts[k], 2 * counts[links[-1]]):
                    links.append(k)
            chain = links if len(links) > len(chain) else chain
        if len(chain) < 3:
            continue
        chosen = [runs[k] for k in chain]
        axis = _fastest(chosen[0].scene)
        F = np.array([results[r.name].forces[:, axis] for r in chosen])  # (levels, strains)
        with np.errstate(divide="ignore", invalid="ignore"):
            diffs = (F[:-1] - F[1:]) / ref.forces[:, axis]
            orders = np.log2(np.abs(diffs[:-1] / diffs[1:]))
        m = chosen[0].scene.mesh
        label = f"{m.size:g} mm, pole {m.resolved_pole_size():g} mm, P{m.degree}"
        out.append(
            StepSeries(
                loading,
                label,
                tuple(r.point for r in chosen),
                tuple(r.scene.stepping.max_strain_increment for r in chosen),
                tuple(int(results[r.name].cost["cutbacks"]) for r in chosen),
                diffs.T.tolist(),
                orders.T.tolist(),
            )
        )
    return out


def _fastest(scene: Scene) -> int:
    rates = scene.loading.rates
    return rates.index(max(rates))


def moving_walls(scene: Scene) -> list[int]:
    return [i for i in scene.wall_axes() if scene.loading.rates[i] > 0]


def relative_errors(F: np.ndarray, F_ref: np.ndarray, walls) -> np.ndarray:
    """Per checked strain, F / F_ref - 1 of the wall (among ``walls``) with the largest
    magnitude, signed; nan where a force is missing."""
    rel = F[:, walls] / F_ref[:, walls] - 1.0
    out = np.full(len(F), np.nan)
    for i, row in enumerate(rel):
        if np.all(np.isfinite(row)):
            out[i] = row[np.argmax(np.abs(row))]
    return out


# ---------------------------------------------------------------------------------- rows
@dataclass
class Row:
    point: str
    loading: str
    kind: str  # "fe" or "model"
    status: str
    errors: list[float] | None = None  # signed, per checked strain
    max_error: float | None = None
    wall_s: float | None = None
    setup_s: float | None = None
    newton_iterations: int | None = None
    ms_per_iteration: dict[str, float] = field(default_factory=dict)
    peak_rss_mb: float | None = None
    dofs: int | None = None
    mpi_size: int | None = None
    cutbacks: int | None = None
    #: largest (max - min) / max over the checked strains of the forces of the walls that
    #: move at the fastest rate, when two or three do (equal walls of a symmetric loading)
    wall_spread: float | None = None
    pareto: bool = False
    note: str = ""


def wall_spread(F: np.ndarray | None, scene: Scene) -> float | None:
    """See Row.wall_spread; None with fewer than two equal fastest walls or a missing force."""
    rates = scene.loading.rates
    equal = [i for i in moving_walls(scene) if rates[i] == max(rates)]
    if F is None or len(equal) < 2 or not np.all(np.isfinite(F[:, equal])):
        return None
    f = F[:, equal]
    top = np.abs(f).max(axis=1)
    spread = np.divide(f.max(axis=1) - f.min(axis=1), top, out=np.zeros(len(f)), where=top > 0)
    return float(np.max(spread))


def _fe_row(res: RunResult, ref: Reference) -> Row:
    run, c = res.run, res.cost
    row = Row(run.point, run.loading, "fe", res.status)
    if c is None:
        return row
    its = c["newton_iterations"]
    row.wall_s, row.setup_s, row.newton_iterations = c["wall_s"], c["setup_s"], its
    row.peak_rss_mb, row.dofs, row.mpi_size = c["peak_rss_mb"], c["num_dofs"], c["mpi_size"]
    row.cutbacks = c["cutbacks"]
    if not res.completed:
        # its counters and stepping time end at the last converged record, the timings do
        # not: no setup or per-iteration cost is shown for a run that stopped
        row.setup_s = None
        row.note = c["message"]
    elif its > 0:
        row.ms_per_iteration = {
            "total": 1e3 * c["stepping_s"] / its,
            "assembly": 1e3 * c["assembly_s"] / its,
            "solve": 1e3 * c["linear_solve_s"] / its,
            "history": 1e3 * c["history_s"] / its,
        }
    row.wall_spread = wall_spread(res.value(), run.scene)
    if ref.forces is not None:
        err = relative_errors(res.value(), ref.forces, moving_walls(run.scene))
        row.errors = [float(e) for e in err]
        row.max_error = float(np.max(np.abs(err))) if np.all(np.isfinite(err)) else None
    return row


def model_hardness(sweep: Sweep, scene: Scene) -> tuple[float, str]:
    from sphere_triax.analysis.table1 import paper_reference

    if sweep.model_hardness is not None:
        return sweep.model_hardness, "H from the sweep file"
    m = scene.material
    paper = paper_reference(m.yield_stress, m.poisson)
    if paper is not None:
        return paper["H"], "H of the paper's Table 1"
    return 1.8 * m.yield_stress, "H = 1.8 sy"


def model_forces(scene: Scene, strains, H: float) -> tuple[np.ndarray, float]:
    """Truncated-sphere forces (strains, 3) at the checked strains, and the wall time of
    one evaluation (the best of five)."""
    from sphere_triax.analysis.truncated_sphere import bulk_modulus, wall_response

    ld, R0 = scene.loading, scene.particle.radius
    d = np.outer(strains, np.asarray(ld.rates) / max(ld.rates)) * R0
    walls = [i in scene.wall_axes() for i in range(3)]
    kappa = float(bulk_modulus(scene.material.young, scene.material.poisson))
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        sol = wall_response(d, walls, R0, H, kappa)
        best = min(best, time.perf_counter() - t0)
    forces = np.where(np.asarray(sol.valid)[:, None], sol.forces, np.nan)
    return forces, best


def _model_row(sweep: Sweep, loading: str, ref: Reference, H=None, source="") -> Row | None:
    scene = sweep.runs_of(loading)[0].scene
    if not scene.plastic:
        return None
    if H is None:
        H, source = model_hardness(sweep, scene)
    forces, seconds = model_forces(scene, sweep.strains, H)
    row = Row(f"model H={H:.4g}", loading, "model", "completed", wall_s=seconds)
    row.note = f"analytic truncated-sphere model, {source}"
    if ref.forces is not None:
        err = relative_errors(forces, ref.forces, moving_walls(scene))
        row.errors = [float(e) for e in err]
        row.max_error = float(np.max(np.abs(err))) if np.all(np.isfinite(err)) else None
    return row


def pareto_mask(times, errors) -> np.ndarray:
    """True where no other point is at least as fast and as accurate, and better in one."""
    t, e = np.asarray(times, float), np.asarray(errors, float)
    out = np.zeros(len(t), bool)
    for i in range(len(t)):
        better = (t <= t[i]) & (e <= e[i]) & ((t < t[i]) | (e < e[i]))
        out[i] = not better.any()
    return out


@dataclass
class HardnessFitSummary:
    H: float | None  # MPa; None until every fit run has completed
    how: str


def fit_hardness(sweep: Sweep, out: Path, kept: Path | None = None) -> HardnessFitSummary | None:
    """H of the base material over the [fit] runs (the study's fit, analysis/table1.py),
    with its table1.md/json written into DIR/fit/table1/; None without [fit]."""
    if not sweep.fit_runs:
        return None
    found = {r.name: finished_run((out, kept), r) for r in sweep.fit_runs}
    done = [f for f in found.values() if f is not None and f[1]["status"] == "completed"]
    if len(done) < len(sweep.fit_runs):
        return HardnessFitSummary(None, f"pending: {len(done)} of 4 fit runs completed")
    from sphere_triax.analysis.table1 import table1, write_table1

    try:
        folders = [found[r.name][0] / r.folder for r in sweep.fit_runs]
        result = table1(folders, fit_variants=False)
    except (ValueError, KeyError) as e:
        return HardnessFitSummary(None, f"the fit failed: {' '.join(str(e).split())}")
    table = result.materials[0]
    write_table1(result, Path(out) / "fit" / "table1")
    lo, hi = table.fit.ci_bootstrap
    how = (
        f"H = {table.fit.H:.1f} MPa (bootstrap {lo:.1f}-{hi:.1f} MPa, RMS {table.fit.rms:.2f} N) "
        f"over {', '.join(r.loading for r in sweep.fit_runs)} at the settings of point "
        f"{sweep.fit_point} ({FIT_TABLE})"
    )
    return HardnessFitSummary(table.fit.H, how)


@dataclass
class Front:
    sweep: Sweep
    strains: tuple[float, ...]
    references: dict[str, Reference]
    rows: list[Row]
    runs: dict[str, RunResult]
    out: Path
    fit: HardnessFitSummary | None = None
    series: list[StepSeries] = field(default_factory=list)


def build_front(sweep: Sweep, out: Path, kept: Path | None = None) -> Front:
    """The front of every run finished in DIR (``out``) or kept in RESULTS (``kept``)."""
    results = {r.name: read_result(out, r, sweep.strains, kept) for r in sweep.runs}
    fit = fit_hardness(sweep, out, kept)
    refs, rows, series = {}, [], []
    for loading in sweep.loadings:
        ref = reference_for(sweep, loading, results)
        refs[loading] = ref
        series += step_series(sweep, loading, results, ref)
        block = [_fe_row(results[r.name], ref) for r in sweep.runs_of(loading)]
        model = _model_row(sweep, loading, ref)
        block = ([model] if model else []) + block
        if fit is not None and fit.H is not None:
            block.insert(
                1, _model_row(sweep, loading, ref, fit.H, "H fitted over Table 1 loadings")
            )
        scored = [r for r in block if r.max_error is not None and r.wall_s is not None]
        for r, optimal in zip(
            scored,
            pareto_mask([r.wall_s for r in scored], [r.max_error for r in scored]),
            strict=True,
        ):
            r.pareto = bool(optimal)
        block.sort(key=lambda r: (r.wall_s is None, r.wall_s or 0.0))
        rows += block
    return Front(sweep, sweep.strains, refs, rows, results, Path(out), fit, series)


# ------------------------------------------------------------------------------ writing
def _pct(e: float | None) -> str:
    if e is None or not np.isfinite(e):
        return "n/a"
    return "0" if e == 0.0 else f"{100 * e:+.2f} %"


def _abs_pct(e: float | None) -> str:
    return _pct(e) if e is None or not np.isfinite(e) or e == 0.0 else f"{100 * e:.2f} %"


def _spread(v: float | None) -> str:
    return "" if v is None else _abs_pct(v)


def _num(v, spec) -> str:
    return "" if v is None else format(v, spec)


def _time(s: float | None) -> str:
    if s is None:
        return ""
    return f"{s:.2e}" if s < 0.1 else f"{s:.1f}"


def provenance(front: Front) -> dict[str, Any]:
    costs = [r.cost for r in front.runs.values() if r.cost]
    shas = set()
    for res in front.runs.values():
        if res.cost:
            try:
                root = res.root if res.root is not None else front.out
                meta = json.loads((root / res.run.folder / "run.json").read_text())
                shas.add(str(meta.get("git_sha", "unknown"))[:12])
            except (OSError, ValueError):
                shas.add("unknown")
    dates = sorted(c["date"] for c in costs)
    loads = [c["load_average_1min"] for c in costs if "load_average_1min" in c]
    return {
        "written": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "written_on": f"{platform.node()} ({cpu_model()}, {os.cpu_count()} cores)",
        "run_machines": sorted({c["machine"] for c in costs}),
        "run_dates": [dates[0], dates[-1]] if dates else [],
        "dolfinx": sorted({c["dolfinx_version"] for c in costs}),
        "mpi_sizes": sorted({c["mpi_size"] for c in costs}),
        "git": sorted(shas),
        "load_average_1min": [min(loads), max(loads)] if loads else [],
    }


def markdown(front: Front, command: str, meta: dict[str, Any]) -> str:
    sw = front.sweep
    strains = " / ".join(f"{s:g}" for s in front.strains)
    done = sum(r.completed for r in front.runs.values())
    lines = [
        f"# Accuracy against time: {sw.path.name}",
        "",
        f"- command: `{command}`",
        f"- written: {meta['written']} on {meta['written_on']}",
        f"- runs made on: {', '.join(meta['run_machines']) or '-'}; "
        f"between {' and '.join(meta['run_dates']) or '-'}; DOLFINx "
        f"{', '.join(meta['dolfinx']) or '-'}; MPI processes per run: "
        f"{', '.join(map(str, meta['mpi_sizes'])) or '-'}; git {', '.join(meta['git']) or '-'}",
        f"- runs completed: {done} of {len(front.runs)}",
        "- 1-minute load average at the end of the runs: "
        + (
            " to ".join(f"{x:.2f}" for x in meta["load_average_1min"])
            if meta.get("load_average_1min")
            else "not recorded"
        )
        + " (one process alone on the 2 cores: about 1)",
        "",
        f"Error: F / F_ref - 1 at strain {strains} for the moving wall with the largest |error| "
        "(a Richardson run: its extrapolated force); max = the largest |error| over those "
        "strains, which the plot and the Pareto set use. Wall: the whole run (meshing, forms, "
        "load stepping; a Richardson run: both of its runs); setup = wall - load stepping "
        "(meshing, forms). ms/it: load stepping time "
        "per Newton iteration, and its assembly (Jacobian + residual), linear solve (SNES "
        "time - assembly) and history update parts. Memory: peak resident set (ru_maxrss) of "
        "the run's process (per process: the largest of its MPI ranks), including Python, "
        "the libraries and the JIT-compiled forms (their generation too on a cold cache; the "
        "sweep compiles each kind of run's forms in an untimed warm-up run first). Pareto: "
        "no other row of the loading is as fast and as accurate (`*`). Wall spread: the largest "
        "(max - min) / max over the checked strains of the forces of the equal fastest walls "
        "(1:1:1: all three; the problem is symmetric, so the spread is discretisation error: the "
        "mesh's asymmetry and the step path).",
    ]
    if front.fit is not None:
        lines += [
            "",
            f"Hardness fit (the study's, over the four Table 1 loadings): {front.fit.how}.",
        ]
    head = (
        "| point | " + " | ".join(f"err {s:g}" for s in front.strains) + " | max | wall s | "
        "setup s | Newton its | ms/it | assembly | solve | history | peak MB | dofs | "
        "wall spread | Pareto |"
    )
    for loading, ref in front.references.items():
        lines += ["", f"## {loading}", "", f"Reference: {ref.how}."]
        if ref.forces is not None:
            walls = moving_walls(front.sweep.runs_of(loading)[0].scene)
            vals = "; ".join(
                f"{s:g}: " + ", ".join(f"F_{'xyz'[w]} {ref.forces[i, w]:.3f}" for w in walls)
                for i, s in enumerate(front.strains)
            )
            lines.append(f"F_ref [N] at {vals}.")
        lines += ["", head, "|" + "---|" * (head.count("|") - 1)]
        for r in (x for x in front.rows if x.loading == loading):
            errs = r.errors or [None] * len(front.strains)
            ms = r.ms_per_iteration
            status = "" if r.status == "completed" else f" ({r.status})"
            lines.append(
                f"| {r.point}{status} | "
                + " | ".join(_pct(e) for e in errs)
                + f" | {_abs_pct(r.max_error)} | {_time(r.wall_s)} | {_time(r.setup_s)} | "
                f"{_num(r.newton_iterations, 'd')} | {_num(ms.get('total'), '.1f')} | "
                f"{_num(ms.get('assembly'), '.1f')} | {_num(ms.get('solve'), '.1f')} | "
                f"{_num(ms.get('history'), '.1f')} | {_num(r.peak_rss_mb, '.0f')} | "
                f"{_num(r.dofs, 'd')} | {_spread(r.wall_spread)} | {'*' if r.pareto else ''} |"
            )
        notes = [f"{r.point}: {r.note}" for r in front.rows if r.loading == loading and r.note]
        if notes:
            lines += [""] + [f"- {n}" for n in notes]
    lines += series_markdown(front.series, front.strains)
    lines += ["", "## Sweep", ""]
    base = {f"{s}.{k}": v for s, table in sw.base.items() for k, v in table.items()}
    lines.append("- base: " + (", ".join(f"{k} = {v!r}" for k, v in base.items()) or "defaults"))
    for name, loading in sw.loadings.items():
        lines.append(f"- loading {name}: " + ", ".join(f"{k} = {v!r}" for k, v in loading.items()))
    lines += ["", "Points (scene overrides of the base):", ""]
    for name, overrides in sw.points.items():
        text = ", ".join(f"{k} = {v!r}" for k, v in overrides.items()) or "(the base)"
        lines.append(f"- {name}: {text}")
    return "\n".join(lines) + "\n"


def series_markdown(series: list[StepSeries], strains) -> list[str]:
    """The "Step convergence" section: one row per step series (empty without any)."""
    if not series:
        return []
    lines = [
        "",
        "## Step convergence",
        "",
        "Plain runs of one scene at steps h, h/2, h/4, ... (fastest wall): F(h) - F(h/2) "
        "relative to F_ref per checked strain, and the observed order, log2 of the ratio of "
        "consecutive differences (first order: 1, which the first-order Richardson formula "
        "assumes). A cutback changes a run's sub-steps locally, so its sequence no longer "
        "nests exactly.",
        "",
        "| loading | scene | steps | cutbacks | "
        + " | ".join(f"differences {s:g}" for s in strains)
        + " | "
        + " | ".join(f"order {s:g}" for s in strains)
        + " |",
        "|" + "---|" * (4 + 2 * len(strains)),
    ]
    for x in series:
        diffs = [" / ".join(_pct(d) for d in row) for row in x.differences]
        orders = [" / ".join(f"{o:.2f}" if np.isfinite(o) else "n/a" for o in row)
                  for row in x.orders]  # fmt: skip
        lines.append(
            f"| {x.loading} | {x.label} | {' / '.join(f'{h:g}' for h in x.steps)} | "
            f"{' / '.join(map(str, x.cutbacks))} | " + " | ".join(diffs + orders) + " |"
        )
    return lines


def to_json(front: Front, command: str, meta: dict[str, Any]) -> dict[str, Any]:
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    refs = {
        k: {
            "how": r.how,
            "points": list(r.points),
            "forces": None if r.forces is None else r.forces.tolist(),
            "observed_order": r.observed_order,
        }
        for k, r in front.references.items()
    }
    return clean(
        {
            "sweep": str(front.sweep.path),
            "command": command,
            **meta,
            "strains": list(front.strains),
            "references": refs,
            "hardness_fit": None if front.fit is None else dataclasses.asdict(front.fit),
            "rows": [dataclasses.asdict(r) for r in front.rows],
            "step_series": [dataclasses.asdict(x) for x in front.series],
        }
    )


def plot_front(front: Front, path: Path | None = None):
    """Log-log error against wall time, one colour per loading: FE runs (filled: Pareto-
    optimal, joined by a line), the analytic model as a star. Rows with error 0 (the
    reference run itself) cannot be drawn on a log axis and are left out (the table has
    them). Returns the matplotlib Figure; with ``path``, saves it there (atomically)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 5.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    left_out = []
    for i, loading in enumerate(front.references):
        color = f"C{i}"
        rows = [r for r in front.rows if r.loading == loading and r.max_error is not None]
        left_out += [f"{r.point}/{loading}" for r in rows if r.max_error <= 0]
        rows = [r for r in rows if r.max_error > 0 and r.wall_s]
        fe = [r for r in rows if r.kind == "fe"]
        for optimal in (False, True):
            sel = [r for r in fe if r.pareto == optimal]
            if sel:
                ax.plot(
                    [r.wall_s for r in sel],
                    [r.max_error for r in sel],
                    "o",
                    color=color,
                    mfc=color if optimal else "none",
                    label=f"{loading}: FE runs" + (", Pareto-optimal" if optimal else ""),
                )
        for r in (r for r in rows if r.kind == "model"):
            ax.plot([r.wall_s], [r.max_error], "*", ms=14, color=color,
                    label=f"{loading}: {r.point} (analytic)")  # fmt: skip
        front_rows = sorted((r for r in rows if r.pareto), key=lambda r: r.wall_s)
        if len(front_rows) > 1:
            ax.plot([r.wall_s for r in front_rows], [r.max_error for r in front_rows], "-",
                    color=color, lw=1, label=f"{loading}: Pareto front")  # fmt: skip
        for r in front_rows:
            if r.kind == "fe":
                ax.annotate(r.point, (r.wall_s, r.max_error), fontsize=6,
                            xytext=(3, 3), textcoords="offset points")  # fmt: skip
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time [s] (one run; Richardson: both runs; model: one evaluation)")
    strains = "/".join(f"{s:g}" for s in front.strains)
    ax.set_ylabel(f"error: max over strain {strains} of |F / F_ref - 1|")
    title = f"Accuracy against time: {front.sweep.path.name}"
    if left_out:
        title += f"\n(error 0, not drawn: {', '.join(left_out)})"
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=7)
    fig.tight_layout()
    if path is not None:
        atomic_savefig(fig, path)
    return fig


def write_front(sweep: Sweep, out: Path, command: str, results: Path | None = None):
    """front.md, front.json and front.png in ``out`` (and copied to ``results``, which
    also keeps every run finished in ``out``: sweep.keep_run)."""
    out = Path(out)
    kept = None
    if results is not None:
        kept = Path(results)
        for run in [*sweep.runs, *sweep.fit_runs]:
            keep_run(out, kept, run)
    front = build_front(sweep, out, kept)
    meta = provenance(front)
    text = markdown(front, command, meta)
    atomic_write_text(out / "front.md", text)
    data = to_json(front, command, meta)
    atomic_write_text(out / "front.json", json.dumps(data, indent=2) + "\n")
    plot_front(front, out / "front.png")
    if results is not None:
        copy_outputs(out, Path(results))
    return front, text


def copy_outputs(out: Path, results: Path) -> None:
    """OUTPUTS, and the fit's table (FIT_TABLE) once the fit has run, from ``out`` into
    ``results``, each under a temporary name first (front.md names the fit's table)."""
    for name in (*OUTPUTS, FIT_TABLE):
        if name != FIT_TABLE or (out / name).exists():
            atomic_copy(out / name, results / name)


__all__ = [
    "COST",
    "Front",
    "build_front",
    "copy_outputs",
    "pareto_mask",
    "plot_front",
    "write_front",
]
