"""One material point of a law, evaluated by the compiled UFL the solver uses.

The deformation gradients at the step's start and end are Constants, the history (plastic
metric G, equivalent plastic strain) lives on a one-point quadrature rule of a single
tetrahedron, and the stress and the history updates are compiled Expressions: the law's
own code, with no mesh or Newton around it, so tests can set any F path and compare with
an independent numpy integration.
"""

from __future__ import annotations

import basix.ufl
import numpy as np
from dolfinx import fem, mesh
from mpi4py import MPI

from sphere_triax import compat
from sphere_triax.material import J2Plasticity

I3 = np.eye(3)


class MaterialPoint:
    """``law`` at one point: NeoHookean (stress only) or J2Plasticity, with the radial or
    the midpoint return (``return_map``)."""

    def __init__(self, law, return_map: str = "radial"):
        self.law = law
        self.msh = mesh.create_unit_cube(MPI.COMM_SELF, 1, 1, 1, mesh.CellType.tetrahedron)
        cell = self.msh.basix_cell()
        Qt = basix.ufl.quadrature_element(cell, value_shape=(3, 3), degree=1)
        Qs = basix.ufl.quadrature_element(cell, value_shape=(), degree=1)
        self.G = fem.Function(fem.functionspace(self.msh, Qt))
        self.G.x.array.reshape(-1, 9)[:] = I3.ravel()
        self.ep = fem.Function(fem.functionspace(self.msh, Qs))
        self.F0 = fem.Constant(self.msh, I3)  # at the step's start
        self.F = fem.Constant(self.msh, I3)  # at its end
        self.cells = np.arange(1, dtype=np.int32)
        pts = compat.quadrature_points(self.G.function_space)
        if not isinstance(law, J2Plasticity):
            self.tau = fem.Expression(law.kirchhoff(self.F), pts)
            return
        start = self.F0 if return_map == "midpoint" else None
        self.tau = fem.Expression(law.kirchhoff(self.F, self.G, start), pts)
        self.G_new = fem.Expression(law.updated_metric(self.F, self.G, start), pts)
        self.ep_new = fem.Expression(
            self.ep + law.plastic_strain_increment(self.F, self.G, start), pts
        )

    def _eval(self, expr) -> np.ndarray:
        return compat.eval_expression(expr, self.msh, self.cells)[0, 0]

    def stress(self, F, F0=None) -> np.ndarray:
        """Kirchhoff stress (MPa) at F, the step starting at F0 (where the law reads it)."""
        self.F.value[:] = F
        if F0 is not None:
            self.F0.value[:] = F0
        return self._eval(self.tau)

    def commit(self) -> tuple[np.ndarray, float]:
        """Advance the history to the current F; returns the new (G, eps_p)."""
        G = self._eval(self.G_new)
        ep = float(self._eval(self.ep_new))
        self.G.x.array.reshape(-1, 9)[:] = G.ravel()
        self.ep.x.array[:] = ep
        return G, ep

    def step(self, F0, F1, commit: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Stress at F1 and the updated metric of the step F0 -> F1 (committed unless
        ``commit`` is False)."""
        tau = self.stress(F1, F0)
        G = self._eval(self.G_new)
        if commit:
            self.G.x.array.reshape(-1, 9)[:] = G.ravel()
            self.ep.x.array[:] = self._eval(self.ep_new)
        return tau, G
