"""What a run records of the particle's current state, besides its fields: wall forces and
penetrations, volume, the free surface and the contact areas.

The integrals are compiled functionals of the displacement, built once and assembled on
demand; the largest penetration is a maximum over the surface nodes. Global values by
``allreduce``, so every rank gets the same number. The contact
areas and the free surface's radius measure the truncated-sphere model's
assumptions.

Units: mm, N, MPa, s; forces and areas of the full particle (the octant's times
OCTANT_TO_PARTICLE_FORCE).
"""

from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from sphere_triax.contact import OCTANT_TO_PARTICLE_FORCE, RigidWalls
from sphere_triax.mesh import FACET_TAGS


class ParticleMeasurements:
    """Functionals of ``u`` on the octant: ``dx`` its volume measure, ``ds_curved`` its
    curved surface, ``walls`` the declared walls."""

    def __init__(self, u: fem.Function, walls: RigidWalls, dx, ds_curved, facet_tags):
        mesh = u.function_space.mesh
        self.u, self.walls, self.comm = u, walls, mesh.comm
        F = ufl.Identity(3) + ufl.grad(u)
        self._volume = fem.form(ufl.det(F) * dx)
        self.reference_volume = self._sum(fem.form(1.0 * dx))
        # current area of the curved surface (Nanson), and of its part touching no wall
        N = ufl.FacetNormal(mesh)
        da = ufl.det(F) * ufl.sqrt(ufl.inner(ufl.inv(F).T * N, ufl.inv(F).T * N))
        free = 1.0
        for i in walls.axes:
            free = free * ufl.conditional(ufl.gt(walls.traction(u, i), 0.0), 0.0, 1.0)
        self._surface_area = fem.form(da * ds_curved)
        self._free_area = fem.form(free * da * ds_curved)
        self._contact_area = {
            i: fem.form(
                ufl.conditional(ufl.gt(walls.traction(u, i), 0.0), 1.0, 0.0) * da * ds_curved
            )
            for i in walls.axes
        }
        # the free surface against a sphere about the centre (the symmetry planes fix the
        # centre there): the least-squares radius is the area mean of |x|, its RMS
        # deviation the spread about the radius found first (not <|x|^2> - R^2, which
        # cancels)
        x = ufl.SpatialCoordinate(mesh) + u
        distance = ufl.sqrt(ufl.inner(x, x))
        self._free_radius = fem.Constant(mesh, 0.0)
        self._free_radius_moments = [
            fem.form(free * distance * da * ds_curved),
            fem.form(free * (distance - self._free_radius) ** 2 * da * ds_curved),
        ]
        V = u.function_space
        self._surface_dofs = fem.locate_dofs_topological(
            V, 2, facet_tags.find(FACET_TAGS["curved_surface"])
        )
        self._dof_coords = V.tabulate_dof_coordinates()

    def _sum(self, form) -> float:
        return self.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)

    def wall_forces(self) -> np.ndarray:
        """Full-particle force (N) on each wall, 0 for undeclared walls."""
        return self.walls.forces(self.comm)

    def volume_ratio(self) -> float:
        """V / V0 of the particle (the octant's share is the same fraction)."""
        return self._sum(self._volume) / self.reference_volume

    def free_surface_fraction(self) -> float:
        """Current area of the curved surface touching no wall over its whole current area."""
        return self._sum(self._free_area) / self._sum(self._surface_area)

    def contact_areas(self) -> np.ndarray:
        """Current contact area of each wall (mm^2, full particle; 0 for undeclared walls):
        the curved surface penetrating the wall, counted at the quadrature points."""
        out = np.zeros(3)
        for i, f in self._contact_area.items():
            out[i] = OCTANT_TO_PARTICLE_FORCE * self._sum(f)
        return out

    def free_surface_radius(self) -> tuple[float, float]:
        """Radius (mm) of the sphere about the centre that fits the free surface best (least
        squares over its current area), and the RMS deviation from it (mm); NaN when no free
        surface is left."""
        free = self._sum(self._free_area)
        if free <= 0.0:
            return float("nan"), float("nan")
        self._free_radius.value = radius = self._sum(self._free_radius_moments[0]) / free
        return radius, float(np.sqrt(self._sum(self._free_radius_moments[1]) / free))

    def mean_penetration(self, forces: np.ndarray) -> float:
        """Force-weighted mean penetration (mm) at the quadrature points the penalty acts on."""
        return self.walls.mean_penetration(forces, self.comm)

    def max_penetration(self) -> float:
        """Largest penetration (mm) at the curved-surface nodes."""
        return self.walls.max_penetration(self.u, self._surface_dofs, self._dof_coords, self.comm)


__all__ = ["ParticleMeasurements"]
