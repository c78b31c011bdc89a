"""Fig. 3 of Frenning (2013): FEM contact forces (symbols) and the truncated-sphere model at
the fitted H (lines), per loading, for one material.

matplotlib is imported only inside :func:`plot_fig3` (Agg canvas, no display needed).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from sphere_triax.files import atomic_savefig
from sphere_triax.scene import AXES

from .fits import Table1Result
from .hardness_fit import fit_hardness
from .model_limit import engineering_strain, model_limit
from .report import jsonable
from .runs import collect_runs, find_material, material_list
from .truncated_sphere import wall_response

__all__ = ["plot_fig3"]

_DEFAULT_FIG3_MATERIAL = (100.0, 0.3)


def _dense_path(d: np.ndarray, per_step: int = 10) -> np.ndarray:
    if d.shape[0] < 2:
        return d
    u = np.linspace(0.0, d.shape[0] - 1.0, (d.shape[0] - 1) * per_step + 1)
    return np.column_stack([np.interp(u, np.arange(d.shape[0]), d[:, i]) for i in range(3)])


def _pick_material(keys, material):
    keys = list(keys)
    if material is None:
        return find_material(keys, *_DEFAULT_FIG3_MATERIAL) or keys[0]
    key = find_material(keys, *material)
    if key is None:
        raise KeyError(
            f"no material sy={material[0]:g}, nu={material[1]:g} (have {material_list(keys)})"
        )
    return key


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
        key = _pick_material([t.key for t in result_or_runs.materials], material)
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
        strain = run.strain(mat.R0)
        final = np.where(run.walls, run.d[-1], -np.inf)
        main_axis = int(np.argmax(final))
        # every wall pair tied with the largest final d is "most deformed" (1:1:1: all three)
        main = np.isclose(final, final[main_axis], rtol=1e-9, atol=0.0) & run.walls
        lim = model_limit(run.d, run.walls, mat.R0, H, mat.kappa, consistency, extrapolate=False)
        path = _dense_path(run.d)
        sol = wall_response(path, run.walls, mat.R0, H, mat.kappa, consistency=consistency)
        ok = np.logical_and.accumulate(sol.valid)
        if lim["d"] is not None:  # end the line at model_limit's last valid point
            path = np.vstack([path[ok], lim["d"]])
            sol = wall_response(path, run.walls, mat.R0, H, mat.kappa, consistency=consistency)
            ok = np.logical_and.accumulate(sol.valid)
        x_model = engineering_strain(path, run.walls, mat.R0)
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
    data_max = max(float(r.strain(mat.R0).max()) for r in mat.runs)
    if strain_max is None:
        strain_max = min(data_max, 1.1 * max(lims)) if lims else data_max
    strain_max = strain_max if strain_max > 0 else 1.0
    # y range: what the model covers (FEM up to the last impingement, model lines); the steep
    # stage-4 FEM forces beyond it leave the top of the frame
    s_y = min(strain_max, max(lims)) if lims else strain_max
    shown = [r.F[r.strain(mat.R0) <= s_y * (1 + 1e-9)][:, r.walls] for r in mat.runs]
    for x, Fm in model_curves:
        v = Fm[x <= strain_max * (1 + 1e-9)]
        shown.append(v[np.isfinite(v)])
    f_top = max([float(np.nanmax(v)) for v in shown if v.size] + [1e-9])
    ax.set_xlim(0.0, 1.02 * strain_max)
    ax.set_ylim(0.0, 1.25 * f_top)
    summary["strain_max"] = strain_max
    fig.tight_layout()
    out_png = atomic_savefig(fig, out_png)
    summary["path"] = out_png
    return jsonable(summary)
