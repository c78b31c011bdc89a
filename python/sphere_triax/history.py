"""The plastic state of a J2 scene at the quadrature points, and its update at a converged
load step.

The fields live in quadrature spaces of the volume measure's degree, so the return map is
evaluated where the residual integrates it; the updates are compiled Expressions of the
same UFL the residual holds (material.py), interpolated once per converged sub-step.
Elastic scenes make none of this.

Units: mm, N, MPa, s.
"""

from __future__ import annotations

import basix.ufl
import numpy as np
import ufl
from dolfinx import fem

from sphere_triax import compat
from sphere_triax.material import J2Plasticity


class PlasticHistory:
    """Plastic metric G (identity at rest), equivalent plastic strain and the yielding flag
    (1 where the last sub-step flowed), and, for the return map that needs the sub-step's
    start (``return_map = "midpoint"``), the last converged displacement ``u_start``."""

    def __init__(
        self,
        material: J2Plasticity,
        u: fem.Function,
        quadrature_degree: int,
        return_map: str = "radial",
    ):
        V = u.function_space
        mesh = V.mesh
        cell = mesh.basix_cell()
        q = quadrature_degree
        Qt = fem.functionspace(
            mesh, basix.ufl.quadrature_element(cell, value_shape=(3, 3), degree=q)
        )
        Qs = fem.functionspace(mesh, basix.ufl.quadrature_element(cell, value_shape=(), degree=q))
        G = fem.Function(Qt, name="plastic_metric")
        G.x.array.reshape(-1, 9)[:] = np.eye(3).ravel()
        ep = fem.Function(Qs, name="equivalent_plastic_strain")
        yielding = fem.Function(Qs, name="yielding")
        self.fields = {"plastic_metric": G, "equivalent_plastic_strain": ep, "yielding": yielding}
        self.u = u
        self.u_start: fem.Function | None = None
        F = ufl.Identity(3) + ufl.grad(u)
        F_start = None  # the last converged F, for the midpoint return only
        if return_map == "midpoint":
            self.u_start = fem.Function(V, name="displacement_at_step_start")
            F_start = ufl.Identity(3) + ufl.grad(self.u_start)
        #: Kirchhoff stress at the current displacement, from the committed state
        self.kirchhoff = material.kirchhoff(F, G, F_start)
        points = compat.quadrature_points(Qt)
        self._next = {k: fem.Function(f.function_space) for k, f in self.fields.items()}
        self._updates = {
            "plastic_metric": fem.Expression(material.updated_metric(F, G, F_start), points),
            "equivalent_plastic_strain": fem.Expression(
                ep + material.plastic_strain_increment(F, G, F_start), points
            ),
            "yielding": fem.Expression(material.yielding(F, G), points),
        }

    def commit(self) -> None:
        """Advance every field to the state at the current (converged) displacement."""
        for name, expr in self._updates.items():
            self._next[name].interpolate(expr)
        for name, f in self.fields.items():
            f.x.array[:] = self._next[name].x.array
            f.x.scatter_forward()
        if self.u_start is not None:
            self.u_start.x.array[:] = self.u.x.array

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        """Put back the fields of a checkpoint (arrays by field name, and "displacement")."""
        for name, f in self.fields.items():
            f.x.array[:] = arrays[name]
        if self.u_start is not None:
            self.u_start.x.array[:] = arrays["displacement"]


__all__ = ["PlasticHistory"]
