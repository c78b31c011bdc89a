"""The front written: front.md (the table per loading, the reference and the step
series), front.json (the same for programs) and front.png (error against wall time,
log-log), into DIR and, with RESULTS, copied there beside the sweep's ledger."""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np

from sphere_triax.estimate import cpu_model
from sphere_triax.files import atomic_copy, atomic_savefig, atomic_write_text
from sphere_triax.runs.ledger import keep_runs, ledger_rows
from sphere_triax.runs.spec import Spec as Sweep

from .front import FIT_TABLE, Front, build_front
from .front_reference import StepSeries, _abs_pct, _pct, moving_walls

OUTPUTS = ("front.md", "front.json", "front.png")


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
    shas = {res.git_sha[:12] for res in front.runs.values() if res.cost}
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
    """front.md, front.json and front.png in ``out`` (and copied to ``results``, whose
    ledger first gets a row for every run finished in ``out``: runs.ledger.keep_runs)."""
    out = Path(out)
    if results is not None:
        keep_runs(sweep, out, Path(results))
    front = build_front(sweep, out, ledger_rows(results))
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


__all__ = ["OUTPUTS", "copy_outputs", "markdown", "plot_front", "to_json", "write_front"]
