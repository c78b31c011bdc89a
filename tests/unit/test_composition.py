"""Simulate only what the scene calls for: the compiled residual holds one contact term per
declared wall and, for an elastic scene, no plastic history."""

from __future__ import annotations

from ufl.algorithms import expand_derivatives
from ufl.classes import Conditional, MaxValue
from ufl.corealg.traversal import unique_pre_traversal

from sphere_triax.mesh import build_octant
from sphere_triax.scene import scene_from_dict
from sphere_triax.solver import ParticleProblem


def _problem(**sections):
    sections.setdefault("mesh", {"size": 0.25, "pole_size": 0.25})
    scene = scene_from_dict(sections)
    return ParticleProblem(scene, build_octant(scene))


def _count(form, cls):
    found = set()
    for itg in expand_derivatives(form).integrals():
        for node in unique_pre_traversal(itg.integrand()):
            if isinstance(node, cls):
                found.add(node)
    return len(found)


def test_uniaxial_elastic_scene_has_one_wall_term_and_no_history():
    p = _problem(loading={"rates": [0.0, 0.0, 1.0], "walls": ["z"]})
    # one penetration max(x_z + u_z - w_z, 0) in the residual, no return-map conditional
    assert _count(p.residual_ufl, MaxValue) == 1
    assert _count(p.residual_ufl, Conditional) == 0
    # the only coefficient is the displacement: no quadrature-space history was allocated
    assert [c.name for c in p.residual_ufl.coefficients()] == ["displacement"]
    assert p.history == {}
    assert set(p.walls.positions) == {2}
    assert set(p.assembled_integrals()) == {"cell", "exterior_facet"}


def test_triaxial_plastic_scene_has_three_wall_terms_and_history():
    p = _problem(material={"yield_stress": 100.0})
    assert _count(p.residual_ufl, MaxValue) == 3
    assert _count(p.residual_ufl, Conditional) >= 1
    names = sorted(c.name for c in p.residual_ufl.coefficients())
    assert names == ["displacement", "plastic_metric"]
    assert set(p.history) == {"plastic_metric", "equivalent_plastic_strain", "yielding"}


def test_fixed_declared_wall_is_assembled():
    """A declared wall with rate 0 still adds its term (the particle may bulge against it)."""
    p = _problem(loading={"rates": [1.0, 1.0, 0.0], "walls": ["x", "y", "z"]})
    assert _count(p.residual_ufl, MaxValue) == 3


def test_mesh_does_not_depend_on_earlier_scenes():
    """gmsh keeps options between meshes of one session: a refined mesh built after a
    coarse one must be the same as when built first."""
    refined = scene_from_dict(
        {
            "loading": {"rates": [0, 0, 1.0], "walls": ["z"]},
            "mesh": {"size": 0.1, "pole_size": 0.01, "pole_radius": 0.1},
        }
    )
    first = build_octant(refined).num_cells
    build_octant(scene_from_dict({"mesh": {"size": 0.12}}))  # sets Mesh.MeshSizeMin = 0.12
    assert build_octant(refined).num_cells == first  # 571 cells; 381 when options leaked
