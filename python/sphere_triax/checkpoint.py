"""Restart files: everything the next load step depends on, in ``DIR/checkpoint.h5``,
readable at any MPI process count.

The fields are keyed by what does not depend on the partition: the mesh's input indices,
the same at every process count because gmsh meshes the octant deterministically on rank 0.
Lagrange values (the displacement, its value at the step start, the predictor's previous
displacement) are keyed by the input index of the geometry node they sit on (the
displacement has the degree of the geometry, so cell-local dof j is cell-local node j);
quadrature-point history by (original cell index, point), since quadrature dofs belong to
one cell. Each rank's owned values are gathered to rank 0, which writes the file serially
with h5py: the wheel's h5py is built without MPI, and a checkpoint costs little next to a
load step (measured in the README). Reading, rank 0 sends each rank the values of its keys.
The vertex coordinates of every cell are stored too, so a checkpoint of another mesh
(another gmsh version, say) is refused instead of read into the wrong cells.

Besides the fields the file holds the stepping state (:class:`~sphere_triax.records.
LoadingState`: time, next sub-step, counters, the predictor's previous time), the records
so far, the resolved scene, its digest and its run-folder format (scene.RUN_FORMAT), and the
list of earlier resumes. It is written
to ``checkpoint.h5.tmp`` and renamed, so a kill leaves either the old file or the new one.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
from mpi4py import MPI

from sphere_triax import compat
from sphere_triax.records import LoadingState, ProblemState, StepRecord
from sphere_triax.run_folder import (
    CHECKPOINT,
    CHECKPOINT_FORMAT,
    RunFolderError,
    scene_digest,
)
from sphere_triax.scene import RUN_FORMAT, SceneError, recorded_scene_from_text
from sphere_triax.solver import ParticleProblem

#: The LoadingState counters stored as attributes (the rest is handled one by one).
_COUNTERS = ("step", "newton_iterations", "substeps", "cutbacks", "failed_iterations")
#: counters a checkpoint may lack: it resumes with this value
_COUNTER_DEFAULTS = {"failed_iterations": 0}
_ARRAYS = ("displacement", "force", "force_estimate", "force_error", "contact_area")


class CheckpointError(RunFolderError):
    """A checkpoint that cannot be resumed from (one line; raised on every rank alike)."""


@dataclass
class Restart:
    """What a checkpoint gives a resumed run besides the fields it put into the problem."""

    loading: LoadingState
    records: list[StepRecord]
    #: earlier resumes: {"from_step", "from_strain", "mpi_size"} each, oldest first
    resumes: list[dict] = field(default_factory=list)
    mpi_size: int = 1  # of the run that wrote the checkpoint


class StateLayout:
    """Partition-independent keys of this rank's values (built once per problem)."""

    def __init__(self, problem: ParticleProblem):
        mesh = problem.octant.mesh
        nodes = compat.geometry_dofmap(mesh)
        dofs = problem.V.dofmap.list
        if dofs.shape != nodes.shape:  # a displacement degree other than the geometry's
            raise RuntimeError(f"dof layout {dofs.shape} differs from geometry {nodes.shape}")
        im = problem.V.dofmap.index_map
        self.bs = problem.V.dofmap.index_map_bs
        self.node_keys = np.full(im.size_local + im.num_ghosts, -1, dtype=np.int64)
        inputs = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
        self.node_keys[dofs.ravel()] = inputs[nodes.ravel()]
        self.num_owned_nodes = im.size_local
        cells = mesh.topology.index_map(3)
        self.num_owned_cells = cells.size_local
        num_cells = cells.size_local + cells.num_ghosts
        self.cell_keys = np.asarray(mesh.topology.original_cell_index[:num_cells], np.int64)
        self.cell_vertices = mesh.geometry.x[nodes[:num_cells, :4]]
        self.scale = problem.octant.radius


class StateSaver:
    """The problem's side of a checkpoint, for the run's writer (output.RunWriter): its
    state gathered to rank 0 with the stepping state and the records (:func:`gather_state`;
    collective), on the layout built once here."""

    def __init__(self, problem: ParticleProblem):
        self.problem = problem
        self.layout = StateLayout(problem)

    def gather(self, loading: LoadingState, records: list[StepRecord], resumes: list[dict]):
        return gather_state(self.problem, self.layout, loading, records, resumes)


# ------------------------------------------------------------------------------ records
def records_to_json(records: list[StepRecord]) -> str:
    """Exact text of the records (json writes floats by repr: they read back bit for bit)."""
    rows = []
    for r in records:
        row = {}
        for f in dataclasses.fields(r):
            v = getattr(r, f.name)
            if isinstance(v, np.ndarray):
                v = [float(x) for x in v]
            elif isinstance(v, dict):
                v = {str(k): bool(b) for k, b in v.items()}
            elif isinstance(v, np.generic):
                v = v.item()
            row[f.name] = v
        rows.append(row)
    return json.dumps(rows)


def records_from_json(text: str) -> list[StepRecord]:
    out = []
    for row in json.loads(text):
        for name in _ARRAYS:
            if row.get(name) is not None:
                row[name] = np.array(row[name], dtype=float)
        out.append(StepRecord(**row))
    return out


# ------------------------------------------------------------------------------ writing
def _gather(comm, keys, values):
    """(keys, values) of every rank on rank 0, sorted by key; None elsewhere."""
    parts = comm.gather((keys, values), root=0)
    if comm.rank != 0:
        return None
    k = np.concatenate([p[0] for p in parts])
    v = np.concatenate([p[1] for p in parts])
    order = np.argsort(k, kind="stable")
    k, v = k[order], v[order]
    if k.size > 1 and np.any(k[1:] == k[:-1]):
        raise RuntimeError("checkpoint: a key owned by two ranks")  # programming error
    return k, v


def _cell_values(f, num_cells: int) -> np.ndarray:
    """A quadrature function's values as (cells, points, components)."""
    space = f.function_space
    bs = space.dofmap.index_map_bs
    dofs = space.dofmap.list[:num_cells]
    return f.x.array.reshape(-1, bs)[dofs]


def gather_state(
    problem: ParticleProblem,
    layout: StateLayout,
    loading: LoadingState,
    records: list[StepRecord],
    resumes: list[dict],
) -> dict | None:
    """Everything a checkpoint holds, on rank 0 (None on the others). Collective."""
    comm = problem.comm
    n, c = layout.num_owned_nodes, layout.num_owned_cells
    node_keys = layout.node_keys[:n]
    nodes = {"displacement": problem.u.x.array}
    if problem.u_start is not None:
        nodes["displacement_at_step_start"] = problem.u_start.x.array
    if loading.previous is not None:
        nodes["previous_displacement"] = loading.previous.arrays["displacement"]
    data = {"nodes": {}, "cells": {}}
    for name, values in nodes.items():
        out = _gather(comm, node_keys, values.reshape(-1, layout.bs)[:n])
        if out is not None:
            data["nodes"]["keys"], data["nodes"][name] = out
    cells = {"vertices": layout.cell_vertices[:c]}
    cells.update({k: _cell_values(f, c) for k, f in problem.history.items()})
    for name, values in cells.items():
        out = _gather(comm, layout.cell_keys[:c], values)
        if out is not None:
            data["cells"]["keys"], data["cells"][name] = out
    if comm.rank != 0:
        return None
    scene_text = _scene_text(problem)
    data["attrs"] = {
        "format": CHECKPOINT_FORMAT,
        "run_format": RUN_FORMAT,
        "scene": scene_text,
        "scene_sha256": scene_digest(scene_text),
        "mpi_size": comm.size,
        **{k: int(getattr(loading, k)) for k in _COUNTERS},
        "time": float(loading.time),
        "dt": float("nan") if loading.dt is None else float(loading.dt),
        "started": bool(loading.started),
        "wall_time": float(loading.wall_time),
        "previous_time": (
            float("nan") if loading.previous is None else float(loading.previous.time)
        ),
        **{
            f"force_rate_{i}": float("nan") if loading.force_rate is None else loading.force_rate[i]
            for i in (0, 1, 2)
        },
        "resumes": json.dumps(resumes),
    }
    data["records"] = records_to_json(records)
    return data


def _scene_text(problem) -> str:
    from sphere_triax.scene import scene_to_toml  # noqa: PLC0415

    return scene_to_toml(problem.scene)


def write_file(path: str | Path, data: dict) -> None:
    """Write what :func:`gather_state` gathered (rank 0 only): temporary name, then rename."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with h5py.File(tmp, "w") as f:
            for group in ("nodes", "cells"):
                g = f.create_group(group)
                for name, values in data[group].items():
                    g.create_dataset(name, data=values)
            f.create_dataset("records", data=np.frombuffer(data["records"].encode(), np.uint8))
            for k, v in data["attrs"].items():
                f.attrs[k] = v
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


# ------------------------------------------------------------------------------ reading
def _read_file(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        data = {g: {k: f[g][k][()] for k in f[g]} for g in ("nodes", "cells")}
        data["records"] = f["records"][()].tobytes().decode()
        data["attrs"] = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
    return data


def _check_contents(data: dict, problem: ParticleProblem) -> str | None:
    """Why the file read on rank 0 cannot restore ``problem`` (None: it can)."""
    attrs = data["attrs"]
    if attrs.get("format") != CHECKPOINT_FORMAT:
        return f"not a checkpoint of this tool (format {attrs.get('format')!r})"
    text = attrs.get("scene")
    if not isinstance(text, str) or attrs.get("scene_sha256") != scene_digest(text):
        return "its record of the scene is damaged (text and digest differ)"
    # compared as scenes, not as text: a checkpoint of run-folder format 1 (no run_format
    # attribute) holds its scene in the old sections, perhaps without keys that it ran
    # with another value of (scene.FORMAT_1_VALUES)
    try:
        recorded = recorded_scene_from_text(text, int(attrs.get("run_format", 1)))
    except SceneError as e:
        return f"its record of the scene cannot be read ({e})"
    if recorded != problem.scene:
        return "written for another scene than this run's"
    needed = {"nodes": ["keys", "displacement"], "cells": ["keys", "vertices", *problem.history]}
    if problem.u_start is not None:
        needed["nodes"].append("displacement_at_step_start")
    if not np.isnan(attrs["previous_time"]):
        needed["nodes"].append("previous_displacement")
    for group, names in needed.items():
        for name in names:
            if name not in data[group]:
                return f"unreadable (no {group}/{name})"
    return None


def _distribute(comm, stored: tuple[np.ndarray, np.ndarray] | None, keys: np.ndarray):
    """Each rank gets the stored values of its ``keys`` (rank 0 holds ``stored``), and
    whether every key was found there (the same answer on every rank)."""
    wanted = comm.gather(keys, root=0)
    parts = None
    if comm.rank == 0:
        stored_keys, stored_values = stored
        parts = []
        for w in wanted:
            pos = np.clip(np.searchsorted(stored_keys, w), 0, max(stored_keys.size - 1, 0))
            found = stored_keys.size > 0 and bool(np.all(stored_keys[pos] == w))
            parts.append((found, stored_values[pos] if found else None))
    found, values = comm.scatter(parts, root=0)
    return comm.allreduce(found, op=MPI.LAND), values


def restore(path: str | Path, problem: ParticleProblem) -> Restart:
    """Put the checkpoint's fields into ``problem`` and return the stepping state and the
    records. Collective; a checkpoint that does not fit raises CheckpointError everywhere."""
    comm = problem.comm
    path = Path(path)
    data, error = None, None
    if comm.rank == 0:
        try:
            data = _read_file(path)
            error = _check_contents(data, problem)
        except (OSError, KeyError, ValueError, UnicodeDecodeError) as e:
            error = f"unreadable ({' '.join(str(e).split()) or type(e).__name__})"
    error = comm.bcast(error, root=0)
    if error is not None:
        raise CheckpointError(f"{path}: {error}; give --overwrite to start again")
    layout = StateLayout(problem)
    head = comm.bcast((data["attrs"], data["records"]) if comm.rank == 0 else None, root=0)
    attrs, records_text = head

    other_mesh = CheckpointError(
        f"{path}: written for another mesh (cells or nodes differ: another gmsh?); "
        "give --overwrite to start again"
    )

    def values_of(group, name):
        keys = layout.node_keys if group == "nodes" else layout.cell_keys
        stored = (data[group]["keys"], data[group][name]) if comm.rank == 0 else None
        found, values = _distribute(comm, stored, keys)
        if not found:
            raise other_mesh
        return values

    vertices = values_of("cells", "vertices")
    same = np.allclose(vertices, layout.cell_vertices, rtol=0, atol=1e-12 * layout.scale)
    if not comm.allreduce(bool(same), op=MPI.LAND):
        raise other_mesh
    problem.u.x.array[:] = values_of("nodes", "displacement").ravel()
    problem.u.x.scatter_forward()
    if problem.u_start is not None:
        problem.u_start.x.array[:] = values_of("nodes", "displacement_at_step_start").ravel()
    for name, f in problem.history.items():
        values = values_of("cells", name)
        space = f.function_space
        bs = space.dofmap.index_map_bs
        f.x.array.reshape(-1, bs)[space.dofmap.list[: layout.cell_keys.size]] = values
        f.x.scatter_forward()
    previous = None
    if not np.isnan(attrs["previous_time"]):
        up = values_of("nodes", "previous_displacement").ravel()
        previous = ProblemState(float(attrs["previous_time"]), {"displacement": up})
    dt = float(attrs["dt"])
    # a checkpoint may lack the force rate (its run had no stiffening control) or its
    # growth force_rate_2 (0: none sustained yet)
    rate = tuple(float(attrs.get(f"force_rate_{i}", float("nan"))) for i in (0, 1))
    rate = (*rate, float(attrs.get("force_rate_2", 0.0)))
    loading = LoadingState(
        **{k: int(attrs[k]) if k in attrs else _COUNTER_DEFAULTS[k] for k in _COUNTERS},
        time=float(attrs["time"]),
        dt=None if np.isnan(dt) else dt,
        started=bool(attrs["started"]),
        previous=previous,
        wall_time=float(attrs["wall_time"]),
        force_rate=None if np.isnan(rate[0]) else rate,
    )
    problem.set_time(loading.time)
    problem.update_force_scale()  # newton.force_rtol: the uninterrupted run's tolerance
    return Restart(
        loading=loading,
        records=records_from_json(records_text),
        resumes=json.loads(attrs["resumes"]),
        mpi_size=int(attrs["mpi_size"]),
    )


__all__ = [
    "CHECKPOINT",
    "CheckpointError",
    "Restart",
    "StateLayout",
    "StateSaver",
    "gather_state",
    "records_from_json",
    "records_to_json",
    "restore",
    "write_file",
]
