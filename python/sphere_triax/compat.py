"""The one place that knows DOLFINx versions differ (0.9 in Debian trixie, 0.11 on PyPI).

Nothing outside this module branches on the DOLFINx version. Importing it also imports
``dolfinx_solver`` first when present (the PyPI wheel needs it loaded before dolfinx or
petsc4py so that its PETSc and MPI libraries are the ones found), and lets FFCx wait
JIT_WAIT_S for a form that another process is compiling (:func:`patient_jit`).
"""

from __future__ import annotations

import contextlib

with contextlib.suppress(ImportError):
    import dolfinx_solver  # noqa: F401  (must precede dolfinx / petsc4py)

import dolfinx
import dolfinx.fem.petsc
import numpy as np

#: FFCx waits this long for a form that another process is compiling. Its default, 10 s, is
#: shorter than the compilation of the plastic P2 Jacobian on a loaded machine, and two runs
#: of the same forms started together (batch groups, test workers) compile them at once.
JIT_WAIT_S = 600

DOLFINX_VERSION = dolfinx.__version__
_MAJOR_MINOR = tuple(int(p) for p in DOLFINX_VERSION.split(".")[:2])
_NEW_API = _MAJOR_MINOR >= (0, 10)

if _NEW_API:
    import dolfinx.io.gmsh as _gmsh_io
else:  # 0.9
    import dolfinx.io.gmshio as _gmsh_io


def model_to_mesh(model, comm, rank: int, gdim: int = 3):
    """gmsh model (built on ``rank``) -> (mesh, cell_tags, facet_tags), distributed."""
    out = _gmsh_io.model_to_mesh(model, comm, rank, gdim=gdim)
    if _NEW_API:
        return out.mesh, out.cell_tags, out.facet_tags
    return out[0], out[1], out[2]


def quadrature_points(space) -> np.ndarray:
    """Reference points of a quadrature space (a property in 0.10+, a method in 0.9)."""
    pts = space.element.interpolation_points
    return pts() if callable(pts) else pts


def create_vector(space, form):
    """A PETSc vector laid out like ``space`` (0.10+ takes the space, 0.9 the form)."""
    if _NEW_API:
        return dolfinx.fem.petsc.create_vector(space)
    return dolfinx.fem.petsc.create_vector(form)


def create_matrix(form):
    return dolfinx.fem.petsc.create_matrix(form)


def eval_expression(expr, mesh, cells) -> np.ndarray:
    """Values of a compiled Expression as (cells, points, *value_shape) in every version
    (0.11 returns that shape, 0.9 a flat (cells, points * size) array)."""
    values = np.asarray(expr.eval(mesh, cells))
    shape = tuple(expr.ufl_expression.ufl_shape)
    return values.reshape(len(cells), -1, *shape)


def geometry_dofmap(mesh) -> np.ndarray:
    """Cell -> geometry node array (``geometry.dofmaps[0]`` in 0.10+, ``dofmap`` in 0.9)."""
    maps = getattr(mesh.geometry, "dofmaps", None)
    if maps is None:
        return np.asarray(mesh.geometry.dofmap)
    return np.asarray(maps(0) if callable(maps) else maps[0])


def patient_jit() -> None:
    """Let FFCx wait JIT_WAIT_S for a form another process is compiling. A user's
    dolfinx_jit_options.json still takes priority."""
    options = default_jit_options()
    if "timeout" in options and options["timeout"][0] < JIT_WAIT_S:
        options["timeout"] = (JIT_WAIT_S, options["timeout"][1])


def default_jit_options() -> dict:
    """DOLFINx's default JIT options, as a dict that changes them ({} where a version keeps
    them elsewhere: then there is nothing to change)."""
    import dolfinx.jit  # noqa: PLC0415

    return getattr(dolfinx.jit, "DOLFINX_DEFAULT_JIT_OPTIONS", {})


patient_jit()
