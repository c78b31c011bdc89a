"""Run folders made by hand for the tests of `fit` and of the folder rules: a scene.toml, curves
from the truncated-sphere model at a known hardness (so a fit has an exact target), and, as
the tool would leave them, run.json and field files. Units: mm, N, MPa."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from sphere_triax.analysis.truncated_sphere import bulk_modulus, wall_response

R0, E = 0.5, 10000.0
STRAINS = np.linspace(0.0, 0.2, 21)


def write_curves_csv(folder, cols: dict) -> None:
    """curves.csv of ``cols`` (name -> column), full precision, as the tool writes it."""
    np.savetxt(
        folder / "curves.csv",
        np.column_stack(list(cols.values())),
        delimiter=",",
        header=",".join(cols),
        comments="",
        fmt="%.17g",
    )


def model_curves(H, nu, rates, strains):
    """d proportional to the rates, F of the model at hardness H (0 where it has no root)."""
    d = np.asarray(strains)[:, None] * R0 * np.asarray(rates, float) / max(rates)
    return d, np.nan_to_num(wall_response(d, (True,) * 3, R0, H, bulk_modulus(E, nu)).forces)


def write_run(
    folder: Path,
    *,
    sy=100.0,
    nu=0.3,
    rates=(1.0, 1.0, 1.0),
    H=182.2,
    strains=STRAINS,
    status: str | None = "completed",
    fmt: str = "csv",
    fields: bool = True,
) -> Path:
    """A run folder; ``status`` None leaves out run.json (a killed run when fmt is 'h5', a
    folder of curves from another code when fmt is 'csv' and fields is False)."""
    folder.mkdir(parents=True)
    rate_list = ", ".join(repr(float(r)) for r in rates)
    (folder / "scene.toml").write_text(
        f"[material]\nyield_stress = {sy!r}\npoisson = {nu!r}\n[loading]\nrates = [{rate_list}]\n"
    )
    d, F = model_curves(H, nu, rates, strains)
    cols = {f"d_{a}": d[:, i] for i, a in enumerate("xyz")}
    cols.update({f"F_{a}": F[:, i] for i, a in enumerate("xyz")})
    if fmt == "h5":
        with h5py.File(folder / "curves.h5", "w") as f:
            for k, v in cols.items():
                f.create_dataset(k, data=v)
            f.attrs["status"] = status or "running"
    else:
        write_curves_csv(folder, cols)
    if fields:
        (folder / "fields").mkdir()
        (folder / "fields" / "fields.xdmf").write_text("<Xdmf/>\n")
    if status is not None:
        (folder / "run.json").write_text(json.dumps({"status": status, "message": status}))
    return folder
