r"""Rigid frictionless planes pressed on the curved surface by a penalty.

Wall i is the plane :math:`x_i = w_i(t) = R_0 - d_i(t)`, tangent to the sphere at t = 0 and
moving inward by :math:`d_i = v_i t`. With the current position :math:`x = X + u` of a point
of the curved surface, the penetration is :math:`g_i = \langle x_i - w_i \rangle_+` and the
penalty energy per reference area is :math:`\tfrac{k}{2} g_i^2`, so the wall pushes with the
nominal traction :math:`-k g_i e_i`. Frictionless: only the normal component acts.

The penalty :math:`k = c\,E/h` (N/mm^3) scales with the element size h at the poles: the
contact stiffness of one facet, :math:`k h^2`, is then c times an element's elastic
stiffness :math:`E h`, and the penetration under a pressure p is :math:`p h / (c E)`.

Only declared walls add integrals; a scene with one wall compiles one contact term.
"""

from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from sphere_triax.scene import AXES

#: The octant carries a quarter of each contact patch: the patch on the +x wall is a disc
#: centred on the x axis, cut by the symmetry planes y = 0 and z = 0 into four equal parts,
#: only one of which (y, z >= 0) is meshed. The full-particle force is 4 x the octant's.
OCTANT_TO_PARTICLE_FORCE = 4.0


class RigidWalls:
    """Penalty contact terms, wall positions and wall forces for the declared walls."""

    def __init__(self, mesh, axes, radius, penalty, ds_curved):
        self.axes = tuple(axes)
        self.radius = radius
        self.penalty = fem.Constant(mesh, float(penalty))
        self._ds = ds_curved
        self._x = ufl.SpatialCoordinate(mesh)
        self.positions = {i: fem.Constant(mesh, float(radius)) for i in self.axes}
        self._force_forms = None

    def penetration(self, u, axis: int):
        return ufl.max_value(self._x[axis] + u[axis] - self.positions[axis], 0.0)

    def traction(self, u, axis: int):
        """Contact pressure (MPa) on wall ``axis``: k g."""
        return self.penalty * self.penetration(u, axis)

    def residual(self, u, v):
        """Virtual work of the wall tractions (sign: it enters F(u; v) = 0 with +)."""
        terms = [self.traction(u, i) * v[i] * self._ds for i in self.axes]
        return sum(terms[1:], terms[0])

    def set_displacements(self, d: np.ndarray) -> None:
        """Move the walls to w_i = R0 - d_i."""
        for i in self.axes:
            self.positions[i].value = self.radius - float(d[i])

    def compile_forces(self, u) -> None:
        # int t g dA: with the forces, the force-weighted mean penetration (what the
        # penalty costs in position); nodal maxima can exceed it between quadrature points
        self._work_form = fem.form(
            sum(self.traction(u, i) * self.penetration(u, i) * self._ds for i in self.axes)
        )
        self._force_forms = {
            i: fem.form(OCTANT_TO_PARTICLE_FORCE * self.traction(u, i) * self._ds)
            for i in self.axes
        }

    def forces(self, comm: MPI.Comm) -> np.ndarray:
        """Full-particle force (N) on each wall, 0 for undeclared walls."""
        out = np.zeros(3)
        for i, f in self._force_forms.items():
            out[i] = comm.allreduce(fem.assemble_scalar(f), op=MPI.SUM)
        return out

    def mean_penetration(self, forces: np.ndarray, comm: MPI.Comm) -> float:
        """Force-weighted mean penetration (mm): int t g dA / int t dA over all walls."""
        work = OCTANT_TO_PARTICLE_FORCE * comm.allreduce(
            fem.assemble_scalar(self._work_form), op=MPI.SUM
        )
        total = float(np.sum(forces))
        return work / total if total > 0 else 0.0

    def max_penetration(self, u, surface_dofs, dof_coords, comm: MPI.Comm) -> float:
        """Largest penetration (mm) at the curved-surface nodes over all walls."""
        worst = 0.0
        if len(surface_dofs):
            values = u.x.array.reshape(-1, 3)[surface_dofs]
            x = dof_coords[surface_dofs] + values
            for i in self.axes:
                worst = max(worst, float(np.max(x[:, i] - self.positions[i].value, initial=0.0)))
        return comm.allreduce(worst, op=MPI.MAX)

    def describe(self) -> str:
        return ", ".join(AXES[i] for i in self.axes)
