"""Result files of a run: curves (CSV and HDF5), fields (XDMF), the resolved scene.

Nothing is left half-written looking complete: tabular files are written to a temporary
name and renamed (after every reported step, so a stopped run keeps what converged), and
field files grow in ``DIR/fields.partial/`` which is renamed to ``DIR/fields/`` when the run
ends. ``DIR/run.json`` says whether the run completed and why it stopped. Only rank 0
writes the small files; the XDMF writer is collective.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import h5py
import numpy as np
import ufl
from dolfinx import fem
from dolfinx import io as dio
from mpi4py import MPI

from sphere_triax import __version__, compat
from sphere_triax.analysis.stages import stages_report
from sphere_triax.files import atomic_write_text
from sphere_triax.scene import Scene, scene_to_toml

#: The foundation columns, then the particle state (V/V0, free surface, plastic volume).
CSV_COLUMNS = (
    "step", "time", "d_x", "d_y", "d_z", "F_x", "F_y", "F_z", "newton_its",
    "volume_ratio", "free_surface_fraction", "plastic_volume_fraction",
)  # fmt: skip
#: With solver.richardson: extrapolated forces and the estimated error of F (est - F).
ESTIMATE_COLUMNS = ("F_x_est", "F_y_est", "F_z_est", "F_x_err", "F_y_err", "F_z_err")
#: Further per-step quantities, in curves.h5 only (plus coalesced_<a>-<b> flags).
EXTRA_COLUMNS = ("substeps", "cutbacks", "max_penetration", "mean_penetration", "wall_time")


def git_sha() -> str:
    try:
        out = subprocess.run(
            ["git", "-C", str(Path(__file__).parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def records_to_columns(records) -> dict[str, np.ndarray]:
    cols = {
        "step": np.array([r.step for r in records], dtype=np.int64),
        "time": np.array([r.time for r in records]),
        "newton_its": np.array([r.newton_iterations for r in records], dtype=np.int64),
        "substeps": np.array([r.substeps for r in records], dtype=np.int64),
        "cutbacks": np.array([r.cutbacks for r in records], dtype=np.int64),
        "volume_ratio": np.array([r.volume_ratio for r in records]),
        "max_penetration": np.array([r.max_penetration for r in records]),
        "mean_penetration": np.array([r.mean_penetration for r in records]),
        "wall_time": np.array([r.wall_time for r in records]),
        "free_surface_fraction": np.array([r.free_surface_fraction for r in records]),
        "plastic_volume_fraction": np.array([r.plastic_volume_fraction for r in records]),
    }
    for key in records[-1].coalesced:
        cols[f"coalesced_{key}"] = np.array([r.coalesced.get(key, False) for r in records], int)
    for i, a in enumerate("xyz"):
        cols[f"d_{a}"] = np.array([r.displacement[i] for r in records])
        cols[f"F_{a}"] = np.array([r.force[i] for r in records])
    if records[-1].force_estimate is not None:
        for i, a in enumerate("xyz"):
            cols[f"F_{a}_est"] = np.array([r.force_estimate[i] for r in records])
            cols[f"F_{a}_err"] = np.array([r.force_error[i] for r in records])
    return cols


class FieldWriter:
    """Displacement and the scalar fields of the problem, in one XDMF file.

    Quadrature data cannot be written directly: each field is L2-projected to DG0, which for
    piecewise constants is the cell average (a diagonal mass matrix, assembled once)."""

    def __init__(self, path: Path, problem, comm: MPI.Comm):
        mesh = problem.octant.mesh
        W = fem.functionspace(mesh, ("DG", 0))
        w = ufl.TestFunction(W)
        self.num_owned = mesh.topology.index_map(3).size_local
        volume = fem.assemble_vector(fem.form(w * problem.dx)).array[: self.num_owned]
        self._inv_volume = 1.0 / volume
        exprs = problem.field_expressions()
        self._functions = {name: fem.Function(W, name=name) for name in exprs}
        self._forms = {name: fem.form(e * w * problem.dx) for name, e in exprs.items()}
        self.u = problem.u
        self._file = dio.XDMFFile(comm, str(path), "w")
        self._file.write_mesh(mesh)

    def write(self, t: float) -> None:
        self._file.write_function(self.u, t)
        for name, f in self._functions.items():
            cell_integral = fem.assemble_vector(self._forms[name]).array[: self.num_owned]
            f.x.array[: self.num_owned] = cell_integral * self._inv_volume
            f.x.scatter_forward()
            self._file.write_function(f, t)

    def close(self) -> None:
        self._file.close()


class RunWriter:
    """Writes one run's folder; every method is called on all ranks."""

    def __init__(self, out_dir: str | Path, scene: Scene, problem, comm: MPI.Comm):
        self.dir = Path(out_dir)
        self.scene = scene
        self.problem = problem
        self.comm = comm
        self.rank0 = comm.rank == 0
        self.meta = {
            "scene": scene_to_toml(scene),
            "package_version": __version__,
            "git_sha": git_sha() if self.rank0 else "",
            "dolfinx_version": compat.DOLFINX_VERSION,
            "num_cells": problem.octant.num_cells,
            "num_dofs": problem.num_dofs(),
            "mpi_size": comm.size,
            "petsc_options": json.dumps(problem.options, sort_keys=True),
        }
        if self.rank0:
            self.dir.mkdir(parents=True, exist_ok=True)
            for stale in ("run.json", "stages.json", "curves.csv", "curves.h5"):
                (self.dir / stale).unlink(missing_ok=True)
            shutil.rmtree(self.dir / "fields", ignore_errors=True)
            shutil.rmtree(self.dir / "fields.partial", ignore_errors=True)
            (self.dir / "fields.partial").mkdir()
            atomic_write_text(self.dir / "scene.toml", self.meta["scene"])
        comm.barrier()
        self._fields = None
        if scene.output.field_interval > 0:
            path = self.dir / "fields.partial" / "fields.xdmf"
            self._fields = FieldWriter(path, problem, comm)
        self._last_field_step = -1

    def write_curves(self, records, status: str, wall_time: float) -> None:
        if not self.rank0:
            return
        cols = records_to_columns(records)
        columns = CSV_COLUMNS + tuple(c for c in ESTIMATE_COLUMNS if c in cols)
        lines = [",".join(columns)]
        for k in range(len(records)):
            row = [cols[c][k] for c in columns]
            lines.append(
                ",".join(str(int(v)) if isinstance(v, np.integer) else repr(float(v)) for v in row)
            )
        atomic_write_text(self.dir / "curves.csv", "\n".join(lines) + "\n")
        tmp = self.dir / "curves.h5.tmp"
        with h5py.File(tmp, "w") as f:
            for name, values in cols.items():
                f.create_dataset(name, data=values)
            for k, v in self.meta.items():
                f.attrs[k] = v
            f.attrs["status"] = status
            f.attrs["wall_time"] = wall_time
        os.replace(tmp, self.dir / "curves.h5")

    def write_fields(self, step: int, time: float, last: bool = False) -> None:
        interval = self.scene.output.field_interval
        if self._fields is None or step == self._last_field_step:
            return
        if step % interval == 0 or last:
            self._fields.write(time)
            self._last_field_step = step

    def finish(self, outcome, wall_time: float) -> None:
        if self._fields is not None:
            self._fields.close()
        self.comm.barrier()
        status = "completed" if outcome.completed else "stopped"
        self.write_curves(outcome.records, status, wall_time)
        if self.rank0:
            os.replace(self.dir / "fields.partial", self.dir / "fields")
            summary = {
                "status": status,
                "message": outcome.message,
                "reported_steps": len(outcome.records) - 1,
                "wall_time_s": wall_time,
                **{k: v for k, v in self.meta.items() if k != "scene"},
            }
            atomic_write_text(self.dir / "run.json", json.dumps(summary, indent=2) + "\n")
            stages = stages_report(
                records_to_columns(outcome.records),
                self.scene.particle.radius,
                self.scene.loading.rates,
                self.scene.loading.walls,
                self.scene.material.yield_stress,
                self.problem.material_bulk_modulus,
            )
            atomic_write_text(self.dir / "stages.json", json.dumps(stages, indent=2) + "\n")
        self.comm.barrier()
