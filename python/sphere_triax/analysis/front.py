"""The accuracy-vs-time front of a sweep (sweep.py): each run's error against the sweep's
reference, its cost, the Pareto set, a markdown table, a JSON file and a log-log plot.

It reads the run folders only (curves.csv, run.json, sweep.json), so a sweep run in parts
gets one table; a run missing from DIR is read from its row in RESULTS/ledger.jsonl
(runs/ledger.py: keep_runs), so the committed ledger rebuilds the front. No DOLFINx
(numpy, the analytic model; front_report.py writes the table and the plot).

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

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sphere_triax.runs.ledger import RunRecord, finished, restore
from sphere_triax.runs.spec import Spec as Sweep
from sphere_triax.scene import Scene

from .front_reference import (
    Reference,
    StepSeries,
    moving_walls,
    reference_for,
    relative_errors,
    step_series,
    wall_spread,
)

FIT_TABLE = "fit/table1/table1.md"  # the [fit] hardness table (its JSON files stay in DIR)
#: where the [fit] runs that only the ledger holds are written for the fit to read
RESTORED = "ledger_runs"


# --------------------------------------------------------------------------- run data
#: A run as the front reads it (from its folder or a ledger row): runs.ledger.RunRecord.
RunResult = RunRecord


def read_results(sweep: Sweep, out: Path, rows=None) -> dict[str, RunRecord]:
    """Every run of ``sweep``: finished in DIR (``out``) or in the ledger's ``rows``."""
    return {r.name: finished(out, r, sweep.strains, rows) or RunRecord(r, None) for r in sweep.runs}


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


def fit_hardness(sweep: Sweep, out: Path, rows=None) -> HardnessFitSummary | None:
    """H of the base material over the [fit] runs (the study's fit, analysis/table1.py),
    with its table1.md/json written into DIR/fit/table1/; None without [fit]. A fit run
    that only the ledger holds is read from its files, written into DIR/ledger_runs/."""
    if not sweep.fit_runs:
        return None
    found = {r.name: finished(out, r, sweep.strains, rows) for r in sweep.fit_runs}
    done = [f for f in found.values() if f is not None and f.completed]
    if len(done) < len(sweep.fit_runs):
        return HardnessFitSummary(None, f"pending: {len(done)} of 4 fit runs completed")
    folders = []
    for r in sweep.fit_runs:
        if found[r.name].folder is None:
            folder = Path(out) / RESTORED / r.folder
            if not restore(rows[r.name], folder):
                return HardnessFitSummary(None, f"pending: the ledger keeps no files of {r.name}")
            folders.append(folder)
        else:
            folders.append(found[r.name].folder)
    from sphere_triax.analysis.table1 import table1, write_table1

    try:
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


def build_front(sweep: Sweep, out: Path, rows=None) -> Front:
    """The front of every run finished in DIR (``out``) or in the ledger's ``rows``."""
    results = read_results(sweep, out, rows)
    fit = fit_hardness(sweep, out, rows)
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
