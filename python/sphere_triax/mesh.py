"""The octant of the sphere (x, y, z >= 0), meshed by gmsh on rank 0 and distributed.

Reflection symmetry in the three coordinate planes lets one octant stand for the particle.
Boundaries carry named physical groups, looked up through :data:`FACET_TAGS`; the geometry
is curved (gmsh order = displacement degree) so the contact surface is the true sphere to
the order of the elements.
"""

from __future__ import annotations

import contextlib
import signal
from dataclasses import dataclass

import gmsh
import numpy as np
from mpi4py import MPI

from sphere_triax import compat, interrupt
from sphere_triax.scene import AXES, Scene

CELL_TAGS = {"particle": 1}
FACET_TAGS = {"curved_surface": 10, "symmetry_x": 11, "symmetry_y": 12, "symmetry_z": 13}


@dataclass
class OctantMesh:
    """A distributed octant mesh with its tags and the sizes the contact law needs."""

    mesh: object  # dolfinx.mesh.Mesh
    cell_tags: object
    facet_tags: object
    radius: float
    pole_size: float  # mm, element size at the contact poles (scales the penalty)
    num_cells: int  # global

    def symmetry_tag(self, axis: int) -> int:
        return FACET_TAGS[f"symmetry_{AXES[axis]}"]


def _classify_surfaces(radius: float) -> dict[str, list[int]]:
    """Split the octant's surfaces into the three planes and the curved cap, by centroid."""
    groups: dict[str, list[int]] = {name: [] for name in FACET_TAGS}
    tol = 1e-6 * radius
    for _, tag in gmsh.model.getEntities(2):
        com = gmsh.model.occ.getCenterOfMass(2, tag)
        on_plane = [abs(c) < tol for c in com]
        if any(on_plane):
            groups[f"symmetry_{AXES[on_plane.index(True)]}"].append(tag)
        else:
            groups["curved_surface"].append(tag)
    return groups


def _pole_refinement(radius: float, scene: Scene) -> None:
    """Size field: pole_size within 0.25 pole_radius of a declared wall's pole, growing
    linearly to mesh.size at pole_radius."""
    spec = scene.mesh
    pole_size = spec.resolved_pole_size()
    if pole_size >= spec.size:
        gmsh.option.setNumber("Mesh.MeshSizeMax", spec.size)
        gmsh.option.setNumber("Mesh.MeshSizeMin", spec.size)
        return
    eps = 1e-6 * radius
    poles = []
    for axis in scene.wall_axes():
        centre = np.zeros(3)
        centre[axis] = radius
        poles += [
            t
            for _, t in gmsh.model.getEntitiesInBoundingBox(*(centre - eps), *(centre + eps), dim=0)
        ]
    distance = gmsh.model.mesh.field.add("Distance")
    gmsh.model.mesh.field.setNumbers(distance, "PointsList", poles)
    threshold = gmsh.model.mesh.field.add("Threshold")
    gmsh.model.mesh.field.setNumber(threshold, "InField", distance)
    gmsh.model.mesh.field.setNumber(threshold, "SizeMin", pole_size)
    gmsh.model.mesh.field.setNumber(threshold, "SizeMax", spec.size)
    gmsh.model.mesh.field.setNumber(threshold, "DistMin", 0.25 * spec.resolved_pole_radius())
    gmsh.model.mesh.field.setNumber(threshold, "DistMax", spec.resolved_pole_radius())
    gmsh.model.mesh.field.setAsBackgroundMesh(threshold)
    for opt in ("MeshSizeExtendFromBoundary", "MeshSizeFromPoints", "MeshSizeFromCurvature"):
        gmsh.option.setNumber(f"Mesh.{opt}", 0)
    gmsh.option.setNumber("Mesh.MeshSizeMax", spec.size)


@contextlib.contextmanager
def _keep_signal_handlers():
    """gmsh.initialize puts SIGINT and SIGTERM back to the system default behind Python's
    back (so a SIGTERM would kill the run without writing its state: interrupt.py); this
    installs Python's handlers again afterwards (for every signal interrupt.py handles)."""
    handlers = {s: signal.getsignal(s) for s in interrupt.SIGNALS}
    try:
        yield
    finally:
        for s, h in handlers.items():
            # ValueError: not the main thread; TypeError: a handler not set from Python
            with contextlib.suppress(ValueError, TypeError):
                signal.signal(s, h)


def build_octant(scene: Scene, comm: MPI.Comm = MPI.COMM_WORLD) -> OctantMesh:
    """Mesh the octant on rank 0 (deterministic: one gmsh thread, fixed algorithms)."""
    with _keep_signal_handlers():
        return _build_octant(scene, comm)


def _build_octant(scene: Scene, comm: MPI.Comm) -> OctantMesh:
    radius = scene.particle.radius
    # A fresh gmsh session per mesh: options such as Mesh.MeshSizeMin persist in a session
    # and would make one scene's mesh depend on the scenes meshed before it.
    if gmsh.isInitialized():
        gmsh.finalize()
    gmsh.initialize(interruptible=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("General.NumThreads", 1)
    gmsh.model.add("octant")
    if comm.rank == 0:
        sphere = gmsh.model.occ.addSphere(0, 0, 0, radius)
        box = gmsh.model.occ.addBox(0, 0, 0, 2 * radius, 2 * radius, 2 * radius)
        gmsh.model.occ.intersect([(3, sphere)], [(3, box)])
        gmsh.model.occ.synchronize()
        volumes = [t for _, t in gmsh.model.getEntities(3)]
        gmsh.model.addPhysicalGroup(3, volumes, CELL_TAGS["particle"], name="particle")
        for name, tags in _classify_surfaces(radius).items():
            gmsh.model.addPhysicalGroup(2, tags, FACET_TAGS[name], name=name)
        _pole_refinement(radius, scene)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        gmsh.model.mesh.generate(3)
        if scene.mesh.degree > 1:
            gmsh.model.mesh.setOrder(scene.mesh.degree)
    mesh, cell_tags, facet_tags = compat.model_to_mesh(gmsh.model, comm, 0, gdim=3)
    gmsh.finalize()
    num_cells = mesh.topology.index_map(3).size_global
    mesh.topology.create_connectivity(2, 3)
    return OctantMesh(
        mesh=mesh,
        cell_tags=cell_tags,
        facet_tags=facet_tags,
        radius=radius,
        pole_size=scene.mesh.resolved_pole_size(),
        num_cells=num_cells,
    )
