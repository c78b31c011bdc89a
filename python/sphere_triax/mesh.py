"""The octant of the sphere (x, y, z >= 0), meshed by gmsh on rank 0 and distributed.

Reflection symmetry in the three coordinate planes lets one octant stand for the particle.
Boundaries carry named physical groups, looked up through :data:`FACET_TAGS`; the geometry
is curved (gmsh order = displacement degree) so the contact surface is the true sphere to
the order of the elements. ``mesh.symmetric`` builds the octant from one meshed third and its
two copies under the rotation x -> y -> z, so that equal loadings on the three axes see the
same mesh.
"""

from __future__ import annotations

import contextlib
import signal
from dataclasses import dataclass

import gmsh
import numpy as np
from mpi4py import MPI
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from sphere_triax import compat, interrupt
from sphere_triax.scene import AXES, Scene
from sphere_triax.size_field import size_zones

CELL_TAGS = {"particle": 1}
FACET_TAGS = {"curved_surface": 10, "symmetry_x": 11, "symmetry_y": 12, "symmetry_z": 13}

#: The rotation by 120 degrees about (1, 1, 1): (x, y, z) -> (z, x, y). It maps the third of
#: the octant where x is the largest coordinate onto the third where y is, and that onto z's.
CYCLE = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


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


def _pole_points(radius: float, axis: int) -> list[int]:
    eps = 1e-6 * radius
    centre = np.zeros(3)
    centre[axis] = radius
    box = (*(centre - eps), *(centre + eps))
    return [t for _, t in gmsh.model.getEntitiesInBoundingBox(*box, dim=0)]


def _threshold(points: list[int], size_min: float, size: float, d0: float, d1: float) -> int:
    """gmsh field: size_min within d0 of ``points``, linear back to size at d1."""
    distance = gmsh.model.mesh.field.add("Distance")
    gmsh.model.mesh.field.setNumbers(distance, "PointsList", points)
    threshold = gmsh.model.mesh.field.add("Threshold")
    gmsh.model.mesh.field.setNumber(threshold, "InField", distance)
    gmsh.model.mesh.field.setNumber(threshold, "SizeMin", size_min)
    gmsh.model.mesh.field.setNumber(threshold, "SizeMax", size)
    gmsh.model.mesh.field.setNumber(threshold, "DistMin", d0)
    gmsh.model.mesh.field.setNumber(threshold, "DistMax", d1)
    return threshold


def _pole_refinement(radius: float, scene: Scene, axes: tuple[int, ...], zone_axis=None) -> None:
    """Background size field from size_field.size_zones around the poles on ``axes``: the
    pole zone (the same for every wall) and each wall's patch zone (that of ``zone_axis``
    for every pole when given: the symmetric third)."""
    spec = scene.mesh
    zones = {a: size_zones(scene, a if zone_axis is None else zone_axis) for a in axes}
    gmsh.option.setNumber("Mesh.MeshSizeMax", spec.size)
    if not any(zones.values()):
        gmsh.option.setNumber("Mesh.MeshSizeMin", spec.size)
        return
    # the pole zone (zones[a][0], the same for every wall): one field over all the poles,
    # so that a mesh without the patch zone is the pole zone's alone
    points = [t for a in axes for t in _pole_points(radius, a)]
    size_min, d0, d1 = zones[axes[0]][0]
    fields = [_threshold(points, size_min, spec.size, d0, d1)]
    for a in axes:  # each wall's patch zone
        for size_min, d0, d1 in zones[a][1:]:
            fields.append(_threshold(_pole_points(radius, a), size_min, spec.size, d0, d1))
    if len(fields) > 1:
        smallest = gmsh.model.mesh.field.add("Min")
        gmsh.model.mesh.field.setNumbers(smallest, "FieldsList", fields)
        fields = [smallest]
    gmsh.model.mesh.field.setAsBackgroundMesh(fields[0])
    for opt in ("MeshSizeExtendFromBoundary", "MeshSizeFromPoints", "MeshSizeFromCurvature"):
        gmsh.option.setNumber(f"Mesh.{opt}", 0)


def _mesh_free_octant(radius: float, scene: Scene) -> None:
    """The whole octant, meshed as one volume (mesh.symmetric = false)."""
    sphere = gmsh.model.occ.addSphere(0, 0, 0, radius)
    box = gmsh.model.occ.addBox(0, 0, 0, 2 * radius, 2 * radius, 2 * radius)
    gmsh.model.occ.intersect([(3, sphere)], [(3, box)])
    gmsh.model.occ.synchronize()
    volumes = [t for _, t in gmsh.model.getEntities(3)]
    gmsh.model.addPhysicalGroup(3, volumes, CELL_TAGS["particle"], name="particle")
    for name, tags in _classify_surfaces(radius).items():
        gmsh.model.addPhysicalGroup(2, tags, FACET_TAGS[name], name=name)
    _pole_refinement(radius, scene, scene.wall_axes())  # the declared walls' poles
    _generate(scene.mesh.degree)


def _generate(degree: int) -> None:
    gmsh.option.setNumber("Mesh.Algorithm", 6)
    gmsh.option.setNumber("Mesh.Algorithm3D", 1)
    gmsh.model.mesh.generate(3)
    if degree > 1:
        gmsh.model.mesh.setOrder(degree)


def _mesh_symmetric_octant(radius: float, scene: Scene) -> None:
    """An octant mesh that the rotation CYCLE maps onto itself (mesh.symmetric = true).

    gmsh meshes one third, {x >= y, x >= z} of the octant, with its face x = y made the
    CYCLE image of its face x = z (a periodic constraint); the mesh of the octant is that
    third and its two rotated copies, nodes merged on the cuts. A 1:1:1 scene then gives
    three equal walls, where a free mesh gives walls 0.6-2 % apart
    (benchmarks/results/front/front.md, wall spread). Pole refinement around the third's own
    pole is the refinement around all three poles: in the third, that pole is the nearest."""
    third = _meshed_third(radius, scene)
    coords, cells, triangles = _three_copies(*third[:3], radius)
    _add_discrete_octant(coords, cells, triangles, *third[3:])


def _meshed_third(radius: float, scene: Scene):
    """Mesh {0 <= y, z <= x} of the octant; return its node coordinates, cells and boundary
    triangles (node indices; the curved cap and the planes y = 0, z = 0) and the gmsh
    element types of both."""
    occ = gmsh.model.occ
    L = 2 * radius
    corners = [occ.addPoint(*p) for p in ((0, 0, 0), (L, 0, 0), (L, L, 0), (L, L, L), (L, 0, L))]
    apex, base = corners[0], corners[1:]
    rim = [occ.addLine(base[i], base[(i + 1) % 4]) for i in range(4)]
    spokes = [occ.addLine(apex, b) for b in base]
    faces = [occ.addPlaneSurface([occ.addCurveLoop(rim)])]
    for i in range(4):
        faces.append(
            occ.addPlaneSurface([occ.addCurveLoop([spokes[i], rim[i], spokes[(i + 1) % 4]])])
        )
    pyramid = occ.addVolume([occ.addSurfaceLoop(faces)])  # {0 <= y, z <= x <= L}
    sphere = occ.addSphere(0, 0, 0, radius)
    occ.intersect([(3, sphere)], [(3, pyramid)])
    occ.synchronize()
    tol = 1e-6 * radius
    kinds: dict[str, list[int]] = {}
    for _, tag in gmsh.model.getEntities(2):
        x, y, z = occ.getCenterOfMass(2, tag)
        kind = (
            "symmetry_y" if abs(y) < tol else "symmetry_z" if abs(z) < tol
            else "cut_xy" if abs(x - y) < tol else "cut_xz" if abs(x - z) < tol
            else "curved_surface"
        )  # fmt: skip
        kinds.setdefault(kind, []).append(tag)
    if sorted(len(v) for v in kinds.values()) != [1] * 5:
        raise RuntimeError(f"symmetric octant: unexpected faces {kinds}")
    affine = np.eye(4)
    affine[:3, :3] = CYCLE
    gmsh.model.mesh.setPeriodic(2, kinds["cut_xy"], kinds["cut_xz"], affine.ravel().tolist())
    # the third's pole stands for all three, by symmetry: the zones of the wall that moves most
    widest = max(scene.wall_axes(), key=scene.largest_wall_strain)
    _pole_refinement(radius, scene, (0,), zone_axis=widest)
    degree = scene.mesh.degree
    _generate(degree)

    tags, coords, _ = gmsh.model.mesh.getNodes()
    index = np.zeros(int(tags.max()) + 1, dtype=np.int64)
    index[tags.astype(np.int64)] = np.arange(len(tags))
    tet = gmsh.model.mesh.getElementType("tetrahedron", degree)
    tri = gmsh.model.mesh.getElementType("triangle", degree)

    def elements(kind: int, entity: int = -1) -> np.ndarray:
        nodes = gmsh.model.mesh.getElementsByType(kind, entity)[1].astype(np.int64)
        return index[nodes].reshape(-1, gmsh.model.mesh.getElementProperties(kind)[3])

    boundary = {
        k: elements(tri, kinds[k][0]) for k in ("curved_surface", "symmetry_y", "symmetry_z")
    }
    return coords.reshape(-1, 3), elements(tet), boundary, tet, tri


def _three_copies(coords, cells, boundary, radius: float):
    """The third and its images under CYCLE and CYCLE^2, nodes closer than 1e-9 R merged;
    the boundary triangles grouped by FACET_TAGS (each plane's from two copies)."""
    n = len(coords)
    all_coords = np.vstack([coords @ np.linalg.matrix_power(CYCLE, k).T for k in range(3)])
    pairs = cKDTree(all_coords).query_pairs(1e-9 * radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(3 * n, 3 * n))
    _, label = connected_components(graph, directed=False)
    _, first = np.unique(label, return_index=True)  # each merged node at its first copy
    merged = all_coords[first]
    triangles: dict[str, list[np.ndarray]] = {name: [] for name in FACET_TAGS}
    tol = 1e-6 * radius
    for k in range(3):
        for kind, tris in boundary.items():
            nodes = label[tris + k * n]
            if kind != "curved_surface":
                on_plane = [np.all(np.abs(merged[nodes, a]) < tol) for a in range(3)]
                kind = f"symmetry_{AXES[on_plane.index(True)]}"
            triangles[kind].append(nodes)
    all_cells = np.vstack([label[cells + k * n] for k in range(3)])
    return merged, all_cells, {k: np.vstack(v) for k, v in triangles.items()}


def _add_discrete_octant(coords, cells, triangles, tet: int, tri: int) -> None:
    """The merged octant as a discrete gmsh model with the usual physical groups (what
    model_to_mesh reads)."""
    gmsh.model.add("octant_symmetric")
    volume = gmsh.model.addDiscreteEntity(3)
    gmsh.model.mesh.addNodes(3, volume, np.arange(1, len(coords) + 1), coords.ravel())
    surfaces = {name: gmsh.model.addDiscreteEntity(2) for name in triangles}
    blocks = [(volume, tet, cells)] + [(surfaces[k], tri, t) for k, t in triangles.items()]
    next_tag = 1
    for entity, kind, elems in blocks:
        tags = np.arange(next_tag, next_tag + len(elems))
        gmsh.model.mesh.addElementsByType(entity, kind, tags, (elems + 1).ravel())
        next_tag += len(elems)
    gmsh.model.addPhysicalGroup(3, [volume], CELL_TAGS["particle"], name="particle")
    for name, surface in surfaces.items():
        gmsh.model.addPhysicalGroup(2, [surface], FACET_TAGS[name], name=name)


def _check_conforming(mesh, facet_tags) -> None:
    """Every exterior facet is a tagged boundary facet: a cut whose nodes did not merge
    would show as exterior facets inside the particle."""
    import dolfinx.mesh  # noqa: PLC0415

    mesh.topology.create_connectivity(2, 3)
    exterior = dolfinx.mesh.exterior_facet_indices(mesh.topology)
    fmap = mesh.topology.index_map(2)
    owned = lambda f: f[f < fmap.size_local]  # noqa: E731
    n_exterior = mesh.comm.allreduce(len(owned(exterior)), op=MPI.SUM)
    n_tagged = mesh.comm.allreduce(len(owned(np.unique(facet_tags.indices))), op=MPI.SUM)
    if n_exterior != n_tagged:
        raise RuntimeError(
            f"symmetric octant mesh is not conforming: {n_exterior} exterior facets, "
            f"{n_tagged} tagged boundary facets"
        )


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
    # gmsh initialised afresh per mesh: options such as Mesh.MeshSizeMin persist until
    # gmsh.finalize and would make one scene's mesh depend on the scenes meshed before it.
    if gmsh.isInitialized():
        gmsh.finalize()
    gmsh.initialize(interruptible=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("General.NumThreads", 1)
    gmsh.model.add("octant")
    if comm.rank == 0:
        if scene.mesh.symmetric:
            _mesh_symmetric_octant(radius, scene)
        else:
            _mesh_free_octant(radius, scene)
    mesh, cell_tags, facet_tags = compat.model_to_mesh(gmsh.model, comm, 0, gdim=3)
    gmsh.finalize()
    if scene.mesh.symmetric:
        _check_conforming(mesh, facet_tags)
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
