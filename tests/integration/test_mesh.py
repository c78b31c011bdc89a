"""The octant meshes: the free one, and the one the rotation x -> y -> z maps onto itself."""

from __future__ import annotations

import math

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI
from scipy.spatial import cKDTree

from sphere_triax.compat import geometry_dofmap
from sphere_triax.mesh import FACET_TAGS, build_octant
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate
from sphere_triax.size_field import size_zones


def _octant(symmetric: bool, **mesh):
    return build_octant(scene_from_dict({"mesh": {"size": 0.1, "symmetric": symmetric, **mesh}}))


def _gathered_nodes(octant) -> np.ndarray:
    x = octant.mesh.geometry.x[: octant.mesh.geometry.index_map().size_local]
    return np.vstack(MPI.COMM_WORLD.allgather(x))


@pytest.mark.parametrize("degree", [1, 2])
def test_symmetric_octant_maps_onto_itself(degree):
    """Every node rotated by (x, y, z) -> (z, x, y) lands on a node (to 1e-12 mm); the free
    mesh fails this check, so the check can fail."""
    for symmetric in (True, False):
        octant = _octant(symmetric, degree=degree)
        nodes = _gathered_nodes(octant)
        rotated = nodes[:, [2, 0, 1]]
        distance, _ = cKDTree(nodes).query(rotated)
        if symmetric:
            assert distance.max() < 1e-12
        else:
            assert distance.max() > 1e-3


def test_symmetric_octant_geometry_and_tags():
    """The volume is the octant's, pi R^3 / 6 (to the P2 geometry's accuracy); each plane's
    tagged area is the quarter disc pi R^2 / 4 and the curved cap's pi R^2 / 2, and they are
    the same for the three planes."""
    octant = _octant(True, degree=2)
    mesh, R = octant.mesh, octant.radius
    comm = mesh.comm
    volume = comm.allreduce(fem.assemble_scalar(fem.form(1.0 * ufl.dx(domain=mesh))), op=MPI.SUM)
    assert volume == pytest.approx(math.pi * R**3 / 6, rel=1e-4)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=octant.facet_tags)
    area = {
        name: comm.allreduce(fem.assemble_scalar(fem.form(1.0 * ds(tag))), op=MPI.SUM)
        for name, tag in FACET_TAGS.items()
    }
    assert area["curved_surface"] == pytest.approx(math.pi * R**2 / 2, rel=1e-4)
    planes = [area[f"symmetry_{a}"] for a in "xyz"]
    assert planes == pytest.approx([math.pi * R**2 / 4] * 3, rel=1e-4)
    assert max(planes) - min(planes) < 1e-12


def test_symmetric_mesh_gives_three_equal_walls():
    """1:1:1 past first yield: on the symmetric mesh the three walls agree to the Newton
    tolerance; on the free mesh of the same size they differ by more than 0.1 %."""
    spread = {}
    for symmetric in (True, False):
        scene = scene_from_dict(
            {
                "material": {"yield_stress": 100.0},
                "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": 0.03, "steps": 3},
                "mesh": {"size": 0.12, "symmetric": symmetric},
            }
        )
        outcome, _ = simulate(scene)
        assert outcome.completed
        f = np.array([r.force for r in outcome.records[1:]])
        spread[symmetric] = ((f.max(axis=1) - f.min(axis=1)) / f.max(axis=1)).max()
    assert spread[True] < 1e-8
    assert spread[False] > 1e-3


def _effective_size(scene, axis: int, lo: float, hi: float) -> float:
    """(5.3 x mean cell volume)^(1/3) of the cells whose vertex centroid lies between lo and
    hi (mm) from the pole of ``axis``: gmsh puts 5.3 cells in h^3 (estimate.py), so this is
    the element size the mesher realised there."""
    octant = build_octant(scene)
    mesh = octant.mesh
    n = mesh.topology.index_map(3).size_local
    corners = mesh.geometry.x[geometry_dofmap(mesh)[:n, :4]]  # the vertices come first
    volume = np.abs(np.linalg.det(corners[:, 1:] - corners[:, :1])) / 6
    pole = np.zeros(3)
    pole[axis] = octant.radius
    d = np.linalg.norm(corners.mean(axis=1) - pole, axis=1)
    chosen = (d > lo) & (d < hi)
    comm = mesh.comm
    total = comm.allreduce(float(volume[chosen].sum()), op=MPI.SUM)
    count = comm.allreduce(int(chosen.sum()), op=MPI.SUM)
    return (5.3 * total / count) ** (1 / 3)


def test_patch_zone_covers_each_walls_contact_radius():
    """The patch zone refines to mesh.patch_size (0.05 mm at size 0.1) out to each wall's
    contact radius at its largest strain, R0 sqrt(1 - (1 - e)^2): by hand 0.2179 mm at
    e = 0.1 and 0.1561 mm at e = 0.05. Just inside 0.2179 mm of the x pole the realised
    element size is within 14 % of 0.05 mm with the zone (0.054 measured) and not without it
    (0.060, the pole zone's ramp alone); under 1:0.5:0.5 the y wall reaches only e = 0.05,
    so its zone ends at 0.156 mm and the same shell around its pole stays coarser."""
    a = 0.5 * math.sqrt(1 - 0.9**2)

    def scene(rates, patch=True):
        return scene_from_dict(
            {"loading": {"rates": rates, "final_strain": 0.1, "steps": 10},
             "mesh": {"size": 0.1, "patch_refinement": patch}}
        )  # fmt: skip

    assert size_zones(scene([1.0] * 3), 0)[-1][:2] == pytest.approx((0.05, a), rel=1e-12)
    with_zone = _effective_size(scene([1.0] * 3), 0, 0.85 * a, a)
    without = _effective_size(scene([1.0] * 3, patch=False), 0, 0.85 * a, a)
    assert with_zone < 1.14 * 0.05 < without
    mixed = scene([1.0, 0.5, 0.5])
    x_wall, y_wall = (_effective_size(mixed, axis, 0.85 * a, a) for axis in (0, 1))
    assert x_wall < 1.14 * 0.05 < y_wall
