"""The octant meshes: the free one, and the one the rotation x -> y -> z maps onto itself."""

from __future__ import annotations

import math

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI
from scipy.spatial import cKDTree

from sphere_triax.mesh import FACET_TAGS, build_octant
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate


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
