"""Result files of a run: curves (CSV and HDF5), fields (XDMF), the resolved scene, the
checkpoint.

Nothing is left half-written looking complete: tabular files are written to a temporary
name and renamed (after every reported step, so a stopped run keeps what converged;
curves.h5 before curves.csv, so the CSV is never ahead of it), and field files grow in
``DIR/fields.partial/`` which is renamed to ``DIR/fields/`` when the run ends. Every
``output.checkpoint_interval`` reported steps, and when a run stops or is interrupted,
``DIR/checkpoint.h5`` (checkpoint.py) is written after the curves; a completed run deletes
it. ``DIR/run.json`` says whether the run completed, stopped or was interrupted, and why, and
the run-folder format (``format``: scene.RUN_FORMAT, how its scene.toml reads); it is
the last file the run writes (``DIR/stages.json`` is written after the run, from the
folder's curves.h5 and scene.toml, by analysis.stages.write_stages). A resumed run rewrites
the curves from the checkpoint's records and writes its fields as a new segment
(``fields_resume<n>.xdmf``: the partition may have changed).
Only rank 0 writes the small files, and a write that fails there raises
:class:`~sphere_triax.files.OutputError` on every rank; the XDMF writer is collective. Of an
earlier run in the same folder only the tool's own files are deleted (run_folder.py).
The columns of the curves, with their units, are :data:`SCHEMA`.
"""

from __future__ import annotations

import json
import os
import subprocess
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import ufl
from dolfinx import fem
from dolfinx import io as dio
from mpi4py import MPI

from sphere_triax import __version__, checkpoint, compat, interrupt
from sphere_triax.files import OutputError, atomic_write_text
from sphere_triax.run_folder import (
    CHECKPOINT,
    clear_for_resume,
    next_field_segment,
    publish_fields,
    remove_results,
)
from sphere_triax.scene import RUN_FORMAT, Scene, scene_to_toml


@dataclass(frozen=True)
class Column:
    """One column of the curves: curves.h5 holds every column (its ``units`` attribute set),
    curves.csv those with ``csv``. The schema table of docs/run-folder.md lists the same (a
    test keeps them equal): add a column here and there."""

    name: str
    units: str
    meaning: str
    csv: bool = True


#: The foundation columns, the particle state (V/V0, free surface, plastic volume), the
#: strain, then what only curves.h5 holds. ``<a>-<b>`` stands for a pair of walls.
SCHEMA = (
    Column("step", "-", "reported step; 0 is the undeformed state"),
    Column("time", "s", "time on the load path"),
    *(Column(f"d_{a}", "mm", f"inward displacement of wall {a}") for a in "xyz"),
    *(Column(f"F_{a}", "N", f"force on wall {a}, full particle (octant x 4)") for a in "xyz"),
    Column("newton_its", "-", "Newton iterations since the previous row (all sub-steps)"),
    Column("volume_ratio", "-", "particle volume V / V0"),
    Column("free_surface_fraction", "-", "curved surface touching no wall / all of it (current)"),
    Column("plastic_volume_fraction", "-", "volume fraction that flowed in the last sub-step"),
    Column("strain", "-", "engineering strain d / R0 of the fastest wall"),
    *(
        Column(f"A_{a}", "mm^2", f"contact area on wall {a}, full particle (current)")
        for a in "xyz"
    ),
    Column("free_radius", "mm", "radius of the best-fit sphere about the centre, free surface"),
    Column("free_radius_spread", "mm", "RMS deviation of the free surface from that sphere"),
    *(
        Column(f"F_{a}_est", "N", f"extrapolated force on wall {a} (stepping.richardson only)")
        for a in "xyz"
    ),
    *(
        Column(f"F_{a}_err", "N", f"estimated error of F_{a}: F_{a}_est - F_{a} (richardson only)")
        for a in "xyz"
    ),
    Column("substeps", "-", "load sub-steps since the previous row", csv=False),
    Column("cutbacks", "-", "failed (cut-back) sub-steps since the previous row", csv=False),
    Column(
        "failed_its",
        "-",
        "Newton iterations not kept: failed attempts, sub-steps an interval retry redid",
        csv=False,
    ),
    Column("max_penetration", "mm", "largest wall penetration at the surface nodes", csv=False),
    Column("mean_penetration", "mm", "force-weighted mean wall penetration", csv=False),
    Column("wall_time", "s", "elapsed run time at this row", csv=False),
    Column("coalesced_<a>-<b>", "-", "1 once the plastic zones of walls a and b touch", csv=False),
)
CSV_COLUMNS = tuple(c.name for c in SCHEMA if c.csv)
#: Columns only a run with stepping.richardson has (written where present).
ESTIMATE_COLUMNS = tuple(f"F_{a}_{k}" for k in ("est", "err") for a in "xyz")
EXTRA_COLUMNS = tuple(c.name for c in SCHEMA if not c.csv)


def column_units(name: str) -> str:
    """Units of a curves column (``coalesced_x-y`` matches ``coalesced_<a>-<b>``)."""
    for c in SCHEMA:
        head, sep, _ = c.name.partition("<")
        if name == c.name or (sep and name.startswith(head)):
            return c.units
    raise KeyError(f"column {name!r} is not in output.SCHEMA")


#: The commit recorded beside the package where there is no git checkout: the Docker image
#: writes it at build time (containers/Dockerfile, build argument GIT_SHA from check.sh).
GIT_SHA_FILE = Path(__file__).parent / "GIT_SHA"


def git_sha() -> str:
    """The commit of the sources: git's HEAD, else the SHA recorded in :data:`GIT_SHA_FILE`
    (an image has no .git), else 'unknown'."""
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
        pass
    try:
        recorded = GIT_SHA_FILE.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return "unknown"
    is_sha = len(recorded) == 40 and all(c in "0123456789abcdef" for c in recorded)
    return recorded if is_sha else "unknown"


def records_to_columns(records, radius: float, fastest_axis: int) -> dict[str, np.ndarray]:
    """Every column of :data:`SCHEMA` from the step records (wall ``fastest_axis`` gives
    the strain)."""
    cols = {
        "step": np.array([r.step for r in records], dtype=np.int64),
        "time": np.array([r.time for r in records]),
        "newton_its": np.array([r.newton_iterations for r in records], dtype=np.int64),
        "substeps": np.array([r.substeps for r in records], dtype=np.int64),
        "cutbacks": np.array([r.cutbacks for r in records], dtype=np.int64),
        "failed_its": np.array([r.failed_iterations for r in records], dtype=np.int64),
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
    cols["strain"] = cols[f"d_{'xyz'[fastest_axis]}"] / radius
    for i, a in enumerate("xyz"):
        cols[f"A_{a}"] = np.array(
            [np.nan if r.contact_area is None else r.contact_area[i] for r in records]
        )
    cols["free_radius"] = np.array([r.free_radius for r in records])
    cols["free_radius_spread"] = np.array([r.free_radius_spread for r in records])
    if records[-1].force_estimate is not None:
        for i, a in enumerate("xyz"):
            cols[f"F_{a}_est"] = np.array([r.force_estimate[i] for r in records])
            cols[f"F_{a}_err"] = np.array([r.force_error[i] for r in records])
    return cols


@dataclass(frozen=True)
class RunInfo:
    """What curves.h5 and run.json record of the discretisation and the solver."""

    num_cells: int  # of the octant
    num_dofs: int  # of the displacement, global
    linear_solver: str  # newton.NewtonSolver.linear_solver
    petsc_options: dict[str, str]  # the SNES/KSP options the run was solved with


@dataclass(frozen=True)
class FieldSource:
    """What the field files hold: the displacement and scalar fields (MPa, -) on the mesh,
    integrated with the measure ``dx``."""

    mesh: Any  # dolfinx.mesh.Mesh
    dx: Any  # ufl.Measure
    displacement: Any  # dolfinx.fem.Function
    fields: dict[str, Any]  # name -> UFL expression


class FieldWriter:
    """The displacement and the scalar fields of a :class:`FieldSource`, in one XDMF file.

    Quadrature data cannot be written directly: each field is L2-projected to DG0, which for
    piecewise constants is the cell average (a diagonal mass matrix, assembled once)."""

    def __init__(self, path: Path, source: FieldSource, comm: MPI.Comm):
        mesh = source.mesh
        W = fem.functionspace(mesh, ("DG", 0))
        w = ufl.TestFunction(W)
        self.num_owned = mesh.topology.index_map(3).size_local
        volume = fem.assemble_vector(fem.form(w * source.dx)).array[: self.num_owned]
        self._inv_volume = 1.0 / volume
        exprs = source.fields
        self._functions = {name: fem.Function(W, name=name) for name in exprs}
        self._forms = {name: fem.form(e * w * source.dx) for name, e in exprs.items()}
        self.u = source.displacement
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


def _on_rank0(comm: MPI.Comm, write, *args) -> None:
    """Run ``write`` on rank 0 only and raise its OSError on every rank: the other ranks
    would otherwise go on into the next collective call and wait there for ever."""
    error = None
    if comm.rank == 0:
        try:
            write(*args)
        except OSError as e:
            where = f"{e.filename}: " if e.filename else ""
            error = f"{where}{e.strerror or e}"
    error = comm.bcast(error, root=0)
    if error is not None:
        raise OutputError(f"cannot write the results: {error}")


#: Largest share of the run time spent on checkpoints (see RunWriter.write_checkpoint).
CHECKPOINT_BUDGET = 0.04


class RunWriter:
    """Writes one run's folder; every method is called on all ranks. Only rank 0 writes the
    small files; a failed write raises :class:`OutputError` on every rank.

    ``info`` is what the files record of the discretisation; ``fields`` what the field files
    hold (None: a scene with ``output.field_interval = 0``), ``saver`` what gathers the
    state for checkpoints (None: ``output.checkpoint_interval = 0``). ``restart`` (a
    checkpoint.Restart) continues the folder of an earlier run instead of replacing it."""

    def __init__(
        self,
        out_dir: str | Path,
        scene: Scene,
        comm: MPI.Comm,
        info: RunInfo,
        fields: FieldSource | None = None,
        saver: checkpoint.StateSaver | None = None,
        restart: checkpoint.Restart | None = None,
    ):
        self.dir = Path(out_dir)
        self.scene = scene
        self.comm = comm
        self.rank0 = comm.rank == 0
        self.restart = restart
        self.meta = {
            "scene": scene_to_toml(scene),
            "package_version": __version__,
            "git_sha": git_sha() if self.rank0 else "",
            "dolfinx_version": compat.DOLFINX_VERSION,
            "num_cells": info.num_cells,
            "num_dofs": info.num_dofs,
            "mpi_size": comm.size,
            "linear_solver": info.linear_solver,
            "petsc_options": json.dumps(info.petsc_options, sort_keys=True),
        }
        self.resumes = [] if restart is None else list(restart.resumes)
        segment = None
        if restart is not None:
            last = restart.records[-1]
            self.resumes.append(
                {
                    "from_step": last.step,
                    "from_strain": scene.loading.strain_at(
                        restart.loading.time / scene.time_scale()
                    ),
                    "mpi_size": comm.size,
                }
            )
            segment = comm.bcast(next_field_segment(self.dir) if self.rank0 else None, root=0)
        _on_rank0(comm, self._start)
        self._fields = None
        if fields is not None and scene.output.field_interval > 0:
            name = "fields.xdmf" if segment is None else f"fields_resume{segment}.xdmf"
            self._fields = FieldWriter(self.dir / "fields.partial" / name, fields, comm)
        self._last_field_step = -1 if restart is None else restart.records[-1].step
        self._checkpoints = saver if scene.output.checkpoint_interval > 0 else None
        self._checkpoint_cost = 0.0  # s, the last checkpoint's (rank 0's clock)
        self._checkpoint_end = _time.perf_counter()
        if restart is not None:  # the curves as far as the checkpoint (they may be ahead)
            self.write_curves(restart.records, "running", restart.loading.wall_time)

    def _start(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        if self.restart is None:
            remove_results(self.dir)  # the tool's files of an earlier run; never the user's
        else:
            clear_for_resume(self.dir)  # stale temporaries, the old run.json and stages.json
        (self.dir / "fields.partial").mkdir(exist_ok=True)
        atomic_write_text(self.dir / "scene.toml", self.meta["scene"])

    def write_curves(self, records, status: str, wall_time: float) -> None:
        _on_rank0(self.comm, self._write_curves, records, status, wall_time)

    def _write_curves(self, records, status: str, wall_time: float) -> None:
        cols = self._columns(records)
        tmp = self.dir / "curves.h5.tmp"
        with h5py.File(tmp, "w") as f:
            for name, values in cols.items():
                f.create_dataset(name, data=values).attrs["units"] = column_units(name)
            for k, v in self.meta.items():
                f.attrs[k] = v
            f.attrs["status"] = status
            f.attrs["wall_time"] = wall_time
            f.attrs["resumes"] = json.dumps(self.resumes)
        os.replace(tmp, self.dir / "curves.h5")
        # the CSV second: a kill between the two leaves it behind curves.h5, never ahead
        columns = tuple(c for c in CSV_COLUMNS if c in cols)
        lines = [",".join(columns)]
        for k in range(len(records)):
            row = [cols[c][k] for c in columns]
            lines.append(
                ",".join(str(int(v)) if isinstance(v, np.integer) else repr(float(v)) for v in row)
            )
        atomic_write_text(self.dir / "curves.csv", "\n".join(lines) + "\n")

    def _columns(self, records) -> dict[str, np.ndarray]:
        rates = self.scene.loading.rates
        return records_to_columns(records, self.scene.particle.radius, rates.index(max(rates)))

    def write_fields(self, step: int, time: float, last: bool = False) -> None:
        interval = self.scene.output.field_interval
        if self._fields is None or step == self._last_field_step:
            return
        if step % interval == 0 or last:
            self._fields.write(time)
            self._last_field_step = step

    def write_checkpoint(self, loading, records, final: bool = False) -> None:
        """The restart file, every ``checkpoint_interval`` reported steps, but not before
        the run has worked 1 / CHECKPOINT_BUDGET times as long as the last checkpoint took
        (so checkpoints cost about that share of the run, however cheap a step: the step-0
        and final ones come on top, benchmarks/results/checkpoint.md);
        ``final``: now. Collective: the state is gathered to rank 0, which writes it."""
        interval = self.scene.output.checkpoint_interval
        if self._checkpoints is None or loading is None:
            return
        if not final:
            if records[-1].step % interval != 0:
                return
            since = _time.perf_counter() - self._checkpoint_end
            due = since * CHECKPOINT_BUDGET >= self._checkpoint_cost
            if not self.comm.bcast(due if self.rank0 else None, root=0):
                return
        start = _time.perf_counter()
        data = self._checkpoints.gather(loading, records, self.resumes)
        _on_rank0(self.comm, checkpoint.write_file, self.dir / CHECKPOINT, data)
        self._checkpoint_end = _time.perf_counter()
        self._checkpoint_cost = self._checkpoint_end - start

    def finish(self, outcome, wall_time: float) -> None:
        """Close the fields, then write the curves, the checkpoint and run.json (a completed
        run then deletes its checkpoint), in that order: whatever a kill interrupts, the
        files agree and the run can be resumed or is complete."""
        if self._fields is not None:
            self._fields.close()
        self.comm.barrier()
        if outcome.completed:
            status = "completed"
        else:
            status = "interrupted" if outcome.interrupted else "stopped"
        self.write_curves(outcome.records, status, wall_time)
        if not outcome.completed:
            self.write_checkpoint(outcome.state, outcome.records, final=True)
        _on_rank0(self.comm, self._finish, outcome, status, wall_time)
        if outcome.completed:  # only now: killed before run.json, the run can be resumed
            _on_rank0(self.comm, (self.dir / CHECKPOINT).unlink, True)

    def _finish(self, outcome, status: str, wall_time: float) -> None:
        publish_fields(self.dir)
        last = outcome.records[-1]
        summary = {
            "format": RUN_FORMAT,
            "status": status,
            "message": outcome.message,
            "reported_steps": len(outcome.records) - 1,
            "last_converged_step": last.step,
            "last_converged_strain": self.scene.loading.strain_at(
                last.time / self.scene.time_scale()
            ),
            "wall_time_s": wall_time,
            **{k: v for k, v in self.meta.items() if k != "scene"},
        }
        if outcome.interrupted:
            summary["signal"] = interrupt.name(outcome.interrupted)
        if not outcome.completed and self._checkpoints is not None and outcome.state:
            time_scale = self.scene.time_scale()
            summary["checkpoint"] = {
                "file": CHECKPOINT,
                "strain": self.scene.loading.strain_at(outcome.state.time / time_scale),
                "resume": "sphere-triax run SCENE --out DIR --resume",
            }
        if self.resumes:
            summary["resumes"] = self.resumes
        # last: a run.json saying 'completed' means every other file is complete
        atomic_write_text(self.dir / "run.json", json.dumps(summary, indent=2) + "\n")
