"""The measured model assumptions of the curves: contact area per wall and the
free surface's best-fit radius, on a state whose answer is known in closed form.

A uniform dilation u = alpha X (no solve: the measurements only read u and the walls)
turns the sphere into one of radius R' = (1 + alpha) R0; with the walls at R0 each wall
cuts a spherical cap of height R' - R0 off it, of area 2 pi R' (R' - R0) on the whole
particle. What is left is the free surface: a sphere about the centre, so its best-fit
radius is R' and its spread only the polygonal geometry's. The Hertz test
(test_elastic.py) checks the area against pi R0 d where the solver made the state.
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from sphere_triax.mesh import build_octant
from sphere_triax.scene import scene_from_dict
from sphere_triax.solver import ParticleProblem

R0, ALPHA = 0.5, 0.1


@pytest.fixture(scope="module", params=[["z"], ["x", "y", "z"]], ids=["one_wall", "three_walls"])
def dilated(request):
    walls = request.param
    rates = [1.0 if a in walls else 0.0 for a in "xyz"]
    scene = scene_from_dict(
        {
            "loading": {"rates": rates, "walls": walls, "final_strain": 0.01, "steps": 1},
            "mesh": {"size": 0.05, "pole_size": 0.02},
        }
    )
    problem = ParticleProblem(scene, build_octant(scene, MPI.COMM_WORLD))
    problem.set_time(0.0)  # walls at R0
    problem.u.interpolate(lambda x: ALPHA * x)
    problem.u.x.scatter_forward()
    return walls, problem


def test_contact_area_of_each_wall_is_the_cut_cap(dilated):
    walls, problem = dilated
    radius = (1.0 + ALPHA) * R0
    cap = 2.0 * np.pi * radius * (radius - R0)
    areas = problem.measurements.contact_areas()
    for i, a in enumerate("xyz"):
        if a in walls:
            # the cap edge falls between quadrature points: a ring of facets (0.02 mm wide
            # on a 0.23 mm cap radius) decides the error
            assert areas[i] == pytest.approx(cap, rel=0.02), (a, areas[i], cap)
        else:
            assert areas[i] == 0.0


def test_free_surface_radius_is_the_dilated_radius(dilated):
    _, problem = dilated
    radius, spread = problem.measurements.free_surface_radius()
    assert radius == pytest.approx((1.0 + ALPHA) * R0, rel=1e-4)
    assert 0.0 <= spread < 1e-4 * R0


def test_no_free_surface_gives_nan():
    """Dilated to R' = 2 R0 between three walls at R0, every surface point has a coordinate
    above R0 (the least is (1, 1, 1) R'/sqrt(3) = 0.58 mm): nothing is free, and the radius
    is NaN rather than 0/0 noise."""
    scene = scene_from_dict(
        {"loading": {"rates": [1.0, 1.0, 1.0], "final_strain": 0.01, "steps": 1},
         "mesh": {"size": 0.1}}
    )  # fmt: skip
    problem = ParticleProblem(scene, build_octant(scene, MPI.COMM_WORLD))
    problem.set_time(0.0)
    problem.u.interpolate(lambda x: 1.0 * x)
    problem.u.x.scatter_forward()
    radius, spread = problem.measurements.free_surface_radius()
    assert np.isnan(radius) and np.isnan(spread)
    assert problem.measurements.free_surface_fraction() == 0.0
