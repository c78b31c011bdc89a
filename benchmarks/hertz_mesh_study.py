"""Hertz verification: force/Hertz ratio against d/R0 for a series of pole-refined meshes.

Elastic sphere, z wall only. Hertz: F = (4/3) E/(1 - nu^2) sqrt(R0) d^(3/2) for a half-space;
the finite sphere is stiffer by a term growing like the contact radius a = sqrt(R0 d), so the
ratio is fitted as 1 + c sqrt(d/R0) and its intercept should be 1.

    mpirun -n 2 .venv/bin/python benchmarks/hertz_mesh_study.py [size:pole_size:pole_radius ...]
"""

from __future__ import annotations

import sys
import time

import numpy as np
from mpi4py import MPI

from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate

STRAINS = [0.0005, 0.001, 0.0015, 0.002, 0.003]
DEFAULT_MESHES = ["0.1:0.004:0.1", "0.08:0.003:0.1", "0.06:0.002:0.1", "0.06:0.0015:0.08"]


def hertz(d, young=1e4, poisson=0.3, radius=0.5):
    return 4.0 / 3.0 * young / (1 - poisson**2) * np.sqrt(radius) * d**1.5


def main(meshes):
    comm = MPI.COMM_WORLD
    for spec in meshes:
        size, pole, prad = (float(v) for v in spec.split(":"))
        scene = scene_from_dict(
            {
                "loading": {"rates": [0, 0, 1.0], "walls": ["z"], "output_strains": STRAINS},
                "mesh": {
                    "size": size,
                    "pole_size": pole,
                    "pole_radius": prad,
                    "patch_refinement": False,
                },
                # the numerics these results were measured with, named (the defaults change)
                "newton": {"force_rtol": 0.0, "tangent": "exact"},
                "stepping": {"max_strain_increment": 0.01, "stiffening_limit": 0.0},
            }
        )
        t0 = time.perf_counter()
        outcome, problem = simulate(scene, comm=comm)
        wall = time.perf_counter() - t0
        rec = outcome.records[1:]
        d = np.array([r.displacement[2] for r in rec])
        ratio = np.array([r.force[2] for r in rec]) / hertz(d)
        slope, intercept = np.polyfit(np.sqrt(d / 0.5), ratio, 1)
        its = sum(r.newton_iterations for r in rec)
        if comm.rank == 0:
            cells = ", ".join(f"{q:.4f}" for q in ratio)
            print(
                f"| {size} | {pole} | {prad} | {problem.octant.num_cells} | {problem.num_dofs()} "
                f"| {cells} | {intercept:.4f} | {slope:.3f} | {its} | {wall:.1f} |",
                flush=True,
            )


if __name__ == "__main__":
    if MPI.COMM_WORLD.rank == 0:
        print(
            "| size | pole_size | pole_radius | cells | dofs | F/F_Hertz at d/R0 = "
            + ", ".join(str(s) for s in STRAINS)
            + " | intercept | slope | Newton its | wall s |"
        )
        print("|" + "---|" * 10)
    main(sys.argv[1:] or DEFAULT_MESHES)
