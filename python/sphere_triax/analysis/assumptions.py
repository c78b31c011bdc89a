"""The truncated-sphere model's assumptions, measured on the FEM runs.

The model (truncated_sphere.py) assumes that each contact is a flat disc of area
S_i = pi (R^2 - r_i^2) carrying the pressure H, that the free surface is a sphere of radius
R about the centre, and that the volume is the truncated sphere's V. The solver measures
the same things (curves columns A_x/A_y/A_z, free_radius, free_radius_spread,
volume_ratio; output.SCHEMA), so each assumption can be put beside its model value at the
fitted H, per reported strain, up to the model's impingement:

- contact area A_i (FEM) against S_i (model);
- free-surface radius R (FEM, least squares about the centre) and its RMS spread, against
  the model's R;
- V / V0 (FEM) against the model's V / V0;
- the mean contact pressure F_i / A_i (FEM) against H.

H is therefore an *effective* hardness: the pressure that, spread over the model's S_i,
gives the FEM force. Where the FEM contact is smaller than S_i its true mean pressure is
higher than H by the same factor (F = H S = p_FEM A).
Units: mm, mm^2, N, MPa.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sphere_triax.curves import load_curves
from sphere_triax.scene import AXES

from .model_limit import engineering_strain
from .truncated_sphere import truncated_sphere_volume, wall_response

__all__ = [
    "AssumptionRow",
    "assumption_rows",
    "assumptions_markdown",
    "assumptions_summary",
    "has_assumption_columns",
    "plot_assumptions",
]

#: Curves columns the comparison needs (a run's curves may lack them).
COLUMNS = ("A_x", "A_y", "A_z", "free_radius", "free_radius_spread", "volume_ratio")


@dataclass(frozen=True)
class AssumptionRow:
    """One reported state of one run: FEM measurement beside the model at hardness H."""

    strain: float
    walls: tuple[str, ...]  # the loaded walls, in the order of the per-wall tuples
    area_fem: tuple[float, ...]  # mm^2
    area_model: tuple[float, ...]  # S_i, mm^2
    pressure_fem: tuple[float, ...]  # F_i / A_i, MPa (NaN without contact)
    hardness: float  # MPa
    radius_fem: float  # mm
    radius_spread_fem: float  # mm
    radius_model: float  # mm
    volume_fem: float  # V / V0
    volume_model: float  # V / V0


def has_assumption_columns(run_dir: str | Path) -> bool:
    curves = load_curves(run_dir)
    return all(k in curves.columns for k in COLUMNS)


def assumption_rows(
    run_dir: str | Path, walls, R0: float, H: float, kappa: float
) -> list[AssumptionRow]:
    """Rows for every reported state with contact and inside the model's range."""
    curves = load_curves(run_dir)
    missing = [k for k in COLUMNS if k not in curves.columns]
    if missing:
        raise KeyError(f"{run_dir}: curves lack the assumption columns {missing} (rerun)")
    walls = np.asarray(walls, bool).reshape(3)
    # raw forces: the same state as the measured areas (not the Richardson estimates)
    d = curves.d
    F = np.column_stack([curves.columns[f"F_{a}"] for a in AXES])
    area = np.column_stack([curves.columns[f"A_{a}"] for a in AXES])
    sol = wall_response(d, walls, R0, H, kappa)
    r = np.where(walls, R0 - d, np.inf)
    R = sol.R
    S = np.where(sol.active, np.pi * (R[:, None] ** 2 - np.where(sol.active, r, 0.0) ** 2), 0.0)
    V = truncated_sphere_volume(R, r, sol.active, multiplicity=2) / (4.0 * np.pi * R0**3 / 3.0)
    strain = engineering_strain(d, walls, R0)
    index = [i for i in range(3) if walls[i]]
    rows = []
    for k in range(len(d)):
        if not (sol.valid[k] and np.any(area[k, index] > 0)):
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            pressure = np.where(area[k] > 0, F[k] / area[k], np.nan)
        rows.append(
            AssumptionRow(
                strain=float(strain[k]),
                walls=tuple(AXES[i] for i in index),
                area_fem=tuple(float(area[k, i]) for i in index),
                area_model=tuple(float(S[k, i]) for i in index),
                pressure_fem=tuple(float(pressure[i]) for i in index),
                hardness=float(H),
                radius_fem=float(curves.columns["free_radius"][k]),
                radius_spread_fem=float(curves.columns["free_radius_spread"][k]),
                radius_model=float(R[k]),
                volume_fem=float(curves.columns["volume_ratio"][k]),
                volume_model=float(V[k]),
            )
        )
    return rows


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.3f}" if b > 0 and np.isfinite(a) else "-"


def assumptions_markdown(title: str, rows: list[AssumptionRow]) -> str:
    """A table: per strain and wall, A/S and (F/A)/H; per strain R, spread and V."""
    if not rows:
        return f"#### {title}\n\nNo state with contact inside the model's range.\n"
    walls = rows[0].walls
    head = (
        "| strain | "
        + " | ".join(f"A_{a} / S_{a}" for a in walls)
        + " | "
        + " | ".join(f"(F/A)_{a} / H" for a in walls)
        + " | R FEM / model | spread / R | V/V0 FEM | V/V0 model |\n"
    )
    lines = [f"#### {title}\n", head, "|" + "---|" * (2 * len(walls) + 5) + "\n"]
    for row in rows:
        cells = [f"{row.strain:.3f}"]
        cells += [_ratio(a, s) for a, s in zip(row.area_fem, row.area_model, strict=True)]
        cells += [_ratio(p, row.hardness) for p in row.pressure_fem]
        cells += [
            _ratio(row.radius_fem, row.radius_model),
            _ratio(row.radius_spread_fem, row.radius_fem),
            f"{row.volume_fem:.4f}",
            f"{row.volume_model:.4f}",
        ]
        lines.append("| " + " | ".join(cells) + " |\n")
    return "".join(lines)


def _spread(values) -> dict[str, float | None]:
    v = np.array([x for x in values if math.isfinite(x)], float)
    if v.size == 0:
        return {"min": None, "median": None, "max": None}
    return {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}


def assumptions_summary(rows: list[AssumptionRow]) -> dict[str, Any]:
    """One run's rows in a few numbers: the states and their strains; over the states (and
    walls) the least, median and largest A/S, (F/A)/H and R FEM / model, each where the
    divisor is positive (as in assumptions_markdown); the largest spread / R; V/V0 of the FEM
    and the model at the last state."""
    if not rows:
        return {"n_states": 0}
    last = rows[-1]
    return {
        "n_states": len(rows),
        "strain_first": rows[0].strain,
        "strain_last": last.strain,
        "area_ratio": _spread(
            a / s for r in rows for a, s in zip(r.area_fem, r.area_model, strict=True) if s > 0
        ),
        "pressure_ratio": _spread(p / r.hardness for r in rows for p in r.pressure_fem),
        "radius_ratio": _spread(r.radius_fem / r.radius_model for r in rows if r.radius_model > 0),
        "spread_ratio_max": _spread(
            r.radius_spread_fem / r.radius_fem for r in rows if r.radius_fem > 0
        )["max"],
        "volume_fem_last": last.volume_fem,
        "volume_model_last": last.volume_model,
    }


def plot_assumptions(title: str, rows_by_run: dict[str, list[AssumptionRow]], out_png) -> Path:
    """One figure per material: A/S, (F/A)/H (wall means, with the walls' range as a band),
    R FEM / model and V/V0 (FEM symbols, model lines) against the strain."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from sphere_triax.files import atomic_savefig

    fig = Figure(figsize=(9.0, 6.4))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True)
    for k, (name, rows) in enumerate(rows_by_run.items()):
        if not rows:
            continue
        col = f"C{k % 10}"
        e = np.array([r.strain for r in rows])
        for ax, values in (
            (axes[0, 0], [np.array(r.area_fem) / np.array(r.area_model) for r in rows]),
            (axes[0, 1], [np.array(r.pressure_fem) / r.hardness for r in rows]),
        ):
            v = np.array(values)
            ax.plot(e, np.nanmean(v, axis=1), "o-", color=col, label=name, markersize=4)
            ax.fill_between(e, np.nanmin(v, axis=1), np.nanmax(v, axis=1), color=col, alpha=0.15)
        axes[1, 0].errorbar(
            e,
            [r.radius_fem / r.radius_model for r in rows],
            yerr=[r.radius_spread_fem / r.radius_model for r in rows],
            fmt="o-",
            color=col,
            markersize=4,
            capsize=2,
        )
        axes[1, 1].plot(e, [r.volume_fem for r in rows], "o", color=col, markersize=4)
        axes[1, 1].plot(e, [r.volume_model for r in rows], "-", color=col)
    for ax, label in (
        (axes[0, 0], "contact area A (FEM) / S (model)"),
        (axes[0, 1], "mean pressure F/A (FEM) / H"),
        (axes[1, 0], "free-surface radius FEM / model (bar: RMS spread)"),
        (axes[1, 1], "V / V0 (FEM symbols, model lines)"),
    ):
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes[0]:
        ax.axhline(1.0, color="k", linewidth=0.8)
    axes[1, 0].axhline(1.0, color="k", linewidth=0.8)
    for ax in axes[1]:
        ax.set_xlabel("engineering strain max d_i / R0")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{title}: the model's assumptions, measured (up to impingement)", fontsize=10)
    fig.tight_layout()
    return atomic_savefig(fig, out_png, dpi=130)
