"""The mesh's size field around the wall poles, as numbers: mesh.py builds the gmsh field
from it, estimate.py integrates it for the cell count before anything is meshed. Sizes and
distances in mm."""

from __future__ import annotations

import math

from sphere_triax.scene import Scene


def size_zones(scene: Scene, axis: int) -> list[tuple[float, float, float]]:
    """The refinement around the pole of wall ``axis``: (element size, d0, d1) per zone,
    the size within distance d0 of the pole growing linearly back to mesh.size at d1; the
    element size at a point is the smallest over the zones. Empty: no refinement.

    The pole zone is ``pole_size`` within a quarter of ``pole_radius``; the patch zone
    (``patch_refinement``) is ``patch_size`` out to the contact radius of the truncated
    sphere at the wall's largest strain e, R0 sqrt(1 - (1 - e)^2), growing back to size over
    1.5 size beyond it."""
    m, radius = scene.mesh, scene.particle.radius
    if m.resolved_pole_size() >= m.size:
        return []  # pole_size = size: a uniform mesh, no patch zone either
    r = m.resolved_pole_radius()
    zones = [(m.resolved_pole_size(), 0.25 * r, r)]
    patch = m.resolved_patch_size(radius)
    if m.patch_refinement and patch < m.size:
        e = min(scene.largest_wall_strain(axis), 1.0)
        a = radius * math.sqrt(1.0 - (1.0 - e) ** 2)
        if a > 0:
            zones.append((patch, a, a + 1.5 * m.size))
    return zones
