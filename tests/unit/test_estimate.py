"""The size estimate `check` prints and `run` enforces, against real gmsh meshes and DOLFINx
spaces (which the estimate never sees) and against sub-step counts derived by hand."""

from __future__ import annotations

import pytest
from dolfinx import fem

from sphere_triax.estimate import DOF_LIMIT, NODES_PER_CELL, estimate, load_substeps
from sphere_triax.mesh import build_octant
from sphere_triax.scene import scene_from_dict

UNIFORM = {"patch_refinement": False}  # with pole_size = size: one cell size throughout


@pytest.mark.parametrize(
    "mesh,walls",
    [
        ({"size": 0.1, "pole_size": 0.1, **UNIFORM}, "xyz"),
        ({"size": 0.07, "pole_size": 0.07, "degree": 1, **UNIFORM}, "xyz"),
        ({"size": 0.1}, "xyz"),
        ({"size": 0.07, "degree": 1}, "xyz"),
        ({"size": 0.1, "pole_size": 0.02}, "xyz"),
        ({"size": 0.1, "pole_size": 0.01, "degree": 3}, "z"),
        ({"size": 0.08}, "z"),  # pole and patch zones
        ({"size": 0.1, "patch_refinement": False}, "xyz"),
    ],
)
def test_cells_and_dofs_within_the_stated_error(mesh, walls):
    """The module states cells within -36 %/+17 % of real meshes (pole-refined or not), and
    dofs from the real cell count within 2.5 % on uniform meshes and from 14 % low to 2.5 %
    high on refined ones: each is held to that."""
    scene = scene_from_dict(
        {"loading": {"walls": list(walls), "rates": [1.0 * (a in walls) for a in "xyz"]},
         "mesh": mesh}
    )  # fmt: skip
    octant = build_octant(scene)
    V = fem.functionspace(octant.mesh, ("Lagrange", scene.mesh.degree, (3,)))
    dofs = V.dofmap.index_map.size_global * V.dofmap.index_map_bs
    est = estimate(scene)
    assert 0.64 <= est.cells / octant.num_cells <= 1.17, (est.cells, octant.num_cells)
    a, b = NODES_PER_CELL[scene.mesh.degree]
    cells = octant.num_cells
    ratio = 3.0 * (a * cells + b * cells ** (2 / 3)) / dofs
    uniform = mesh.get("pole_size") == mesh["size"] and not mesh.get("patch_refinement", True)
    low = 0.975 if uniform else 0.86
    assert low <= ratio <= 1.025, (ratio, dofs)


def test_load_substeps_by_hand():
    """20 reported steps of 0.01 with sub-steps <= 0.01: 20; with <= 0.004: ceil(2.5) = 3
    each, 60. Output strains 0.005, 0.1: 1 + ceil(0.095 / 0.01) = 11. A path 0.1 -> 0.05
    with steps 2 (increment 0.05): 0.05, 0.1, 0.05 at 0.01 each: 5 + 5 + 5 = 15."""

    def substeps(loading=None, largest=0.01):
        stepping = {"max_strain_increment": largest}
        return load_substeps(scene_from_dict({"loading": loading or {}, "stepping": stepping}))

    assert substeps() == 20
    assert substeps(largest=0.004) == 60
    assert substeps({"output_strains": [0.005, 0.1]}) == 11
    assert substeps({"path": [0.1, 0.05], "steps": 2}) == 15
    # the default sub-step, 0.0025: four per reported step of 0.01
    assert load_substeps(scene_from_dict({})) == 80


def test_limits():
    small, huge = scene_from_dict({}), scene_from_dict({"mesh": {"size": 1e-5}})
    assert small.mesh.size == 0.08 and estimate(small).beyond_limits(None) == []
    assert estimate(huge).dofs > 1e14 > DOF_LIMIT  # (0.08 / 1e-5)^3 = 5.1e11 x 10k dofs
    assert "dofs" in estimate(huge).beyond_limits(None)[0]
    assert "memory" in estimate(small).beyond_limits(memory_mb_available=1.0)[0]
