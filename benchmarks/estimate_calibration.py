"""Calibration of the size estimate `sphere-triax check` prints (sphere_triax.estimate).

    python benchmarks/estimate_calibration.py meshes    # cells and nodes of real meshes
    python benchmarks/estimate_calibration.py run SIZE  # one short plastic run: its, s, RSS

`meshes` builds gmsh octants (uniform and pole-refined) and counts cells and the nodes of
P1, P2, P3; `run` times a short uniaxial plastic run (sy = 100 MPa, strain 0.02 in 2 steps,
forms compiled before the clock starts) and reports the peak resident memory of the process.
Results and the constants taken from them: benchmarks/results/estimate.md.
"""

from __future__ import annotations

import resource
import sys
import time

from mpi4py import MPI

from sphere_triax.estimate import estimated_cells
from sphere_triax.mesh import build_octant
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate
from sphere_triax.size_field import size_zones

_OFF = {"patch_refinement": False}  # the calibration's meshes without the patch zone
MESHES = [
    *({"size": h, "pole_size": h, **_OFF} for h in (0.25, 0.15, 0.12, 0.1, 0.08, 0.06, 0.05, 0.04)),
    {"size": 0.1, "pole_size": 0.04, **_OFF}, {"size": 0.08, "pole_size": 0.02, **_OFF},
    {"size": 0.1, "pole_size": 0.01, **_OFF},
    {"size": 0.06, "pole_size": 0.002, "pole_radius": 0.1, **_OFF},
    # the pole and patch zones (mesh.patch_refinement, the patch to the default loading's
    # strain 0.2)
    *({"size": h, "patch_refinement": True} for h in (0.12, 0.1, 0.08, 0.06)),
]  # fmt: skip
#: the numerics these results were measured with, named (the defaults change)
NUMERICS = {
    "newton": {"force_rtol": 0.0, "tangent": "exact"},
    "stepping": {"max_strain_increment": 0.01, "stiffening_limit": 0.0},
}


def meshes() -> None:
    from dolfinx import fem  # after sphere_triax (which loads dolfinx_solver first)

    print(
        "| walls | size | pole_size | pole_radius | patch zone | cells | nodes P1 | nodes P2 "
        "| nodes P3 | estimated cells |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for walls in (["x", "y", "z"], ["z"]):
        for spec in MESHES:
            if walls == ["z"] and spec.get("pole_size") == spec["size"]:
                continue  # uniform meshes do not depend on the walls
            scene = scene_from_dict(
                {"loading": {"walls": walls, "rates": [1.0 * (a in walls) for a in "xyz"]},
                 "mesh": spec, **NUMERICS}
            )  # fmt: skip
            octant = build_octant(scene, MPI.COMM_WORLD)
            nodes = []
            for k in (1, 2, 3):
                V = fem.functionspace(octant.mesh, ("Lagrange", k))
                nodes.append(V.dofmap.index_map.size_global)
            m = scene.mesh
            print(
                f"| {''.join(walls)} | {m.size} | {m.resolved_pole_size()} | {m.pole_radius} "
                f"| {len(size_zones(scene, scene.wall_axes()[0])) > 1} "
                f"| {octant.num_cells} | {nodes[0]} | {nodes[1]} | {nodes[2]} "
                f"| {estimated_cells(scene):.0f} |",
                flush=True,
            )


def run(size: float) -> None:
    def scene(final_strain):
        return scene_from_dict(
            {
                "material": {"yield_stress": 100.0},
                "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": final_strain, "steps": 2},
                "mesh": {"size": size, "patch_refinement": False},
                **NUMERICS,
            }
        )

    simulate(scene(0.002))  # compiles the forms (cached on disk afterwards)
    t0 = time.perf_counter()
    outcome, problem = simulate(scene(0.02))
    wall = time.perf_counter() - t0
    its = sum(r.newton_iterations for r in outcome.records)
    substeps = sum(r.substeps for r in outcome.records)
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"| {size} | {problem.octant.num_cells} | {problem.num_dofs()} | {substeps} | {its} "
        f"| {wall:.2f} | {wall / its:.4f} | {rss_mb:.0f} |"
    )


if __name__ == "__main__":
    if sys.argv[1] == "meshes":
        meshes()
    else:
        run(float(sys.argv[2]))
