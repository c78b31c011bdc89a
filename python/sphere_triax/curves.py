"""Reading a run folder's curves: ``curves.h5`` (root datasets or a ``curves`` group), else
``curves.csv``, as columns keyed by name (output.SCHEMA lists the columns the tool writes).
A folder of curves from another code needs the columns :data:`REQUIRED` only.

Pure numpy (h5py to read curves.h5). Units: mm, N, as in output.SCHEMA.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The foundation columns, the first of curves.csv (output.SCHEMA).
CURVE_COLUMNS = ("step", "time", "d_x", "d_y", "d_z", "F_x", "F_y", "F_z", "newton_its")
#: What a curves file must hold: the wall displacements and forces.
REQUIRED = ("d_x", "d_y", "d_z", "F_x", "F_y", "F_z")


@dataclass(frozen=True)
class Curves:
    """Columns of a run's curves file (1-D arrays keyed by the CSV column names)."""

    columns: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def d(self) -> np.ndarray:
        return np.column_stack([self.columns[k] for k in ("d_x", "d_y", "d_z")])

    @property
    def F(self) -> np.ndarray:
        """The best forces the run has: the Richardson estimates F_*_est where the run
        wrote them (stepping.richardson), else the raw F_*."""
        est = ("F_x_est", "F_y_est", "F_z_est")
        keys = est if all(k in self.columns for k in est) else ("F_x", "F_y", "F_z")
        return np.column_stack([self.columns[k] for k in keys])


def read_h5(path: str | Path) -> dict[str, np.ndarray]:
    """Every dataset of a curves.h5 file (at its root or in a ``curves`` group), 1-D."""
    import h5py

    with h5py.File(path, "r") as f:
        group = f["curves"] if isinstance(f.get("curves"), h5py.Group) else f
        return {
            name: np.atleast_1d(np.asarray(obj[()]))
            for name, obj in group.items()
            if isinstance(obj, h5py.Dataset)
        }


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a CSV curves file.

    Lines starting with '#' are comments, except a '#' line that names every required column
    before any other header: that is the header (numpy.savetxt writes it so).  Otherwise the
    first non-comment line is the header.  Errors name the file and the line.
    """
    header: list[str] | None = None
    rows: list[list[float]] = []
    with open(path, newline="") as fh:
        for lineno, row in enumerate(csv.reader(fh), start=1):
            cells = [c.strip() for c in row]
            if not any(cells):
                continue
            if cells[0].startswith("#"):
                names = [cells[0].lstrip("#").strip(), *cells[1:]]
                if header is None and all(k in names for k in REQUIRED):
                    header = names
                continue
            if header is None:
                header = cells
                continue
            if len(cells) != len(header):
                raise ValueError(
                    f"{path}: line {lineno}: {len(cells)} values, header has {len(header)}"
                )
            try:
                rows.append([float(c) for c in cells])
            except ValueError as e:
                raise ValueError(f"{path}: line {lineno}: {e}") from None
    if header is None:
        raise ValueError(f"{path}: empty file, expected a header line")
    data = np.array(rows, float).reshape(-1, len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


def load_curves(run_dir: str | Path) -> Curves:
    """Read ``run_dir/curves.h5`` (root datasets or a ``curves`` group), else ``curves.csv``."""
    run_dir = Path(run_dir)
    h5, csv_path = run_dir / "curves.h5", run_dir / "curves.csv"
    if h5.exists():
        cols = read_h5(h5)
    elif csv_path.exists():
        cols = read_csv(csv_path)
    else:
        raise FileNotFoundError(f"neither {h5} nor {csv_path} exists")
    missing = [k for k in REQUIRED if k not in cols]
    if missing:
        raise KeyError(f"{run_dir}: curves lack columns {missing}")
    lengths = {len(v) for v in cols.values()}
    if len(lengths) > 1:
        raise ValueError(f"{run_dir}: columns have different lengths {sorted(lengths)}")
    return Curves(cols)


__all__ = ["CURVE_COLUMNS", "REQUIRED", "Curves", "load_curves", "read_csv", "read_h5"]
