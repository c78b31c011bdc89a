"""Accuracy against cost for the plastic runs: force at strains 0.02 ... 0.2 for uniaxial
and 1:1:1 loading (nu = 0.3, sy = 100 MPa), over mesh size, load-step size and degree.

    .venv/bin/python benchmarks/plastic_convergence.py uniaxial 0.1,0.07,0.05 0.01,0.005 [degree]

Prints one markdown row per run (also appended to benchmarks/results/plastic_convergence.md
with the machine and the command).
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from sphere_triax.files import atomic_append_text
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate

REPORT = [0.02, 0.05, 0.1, 0.15, 0.2]
RESULTS = Path(__file__).parent / "results" / "plastic_convergence.md"


def scene(loading: str, size: float, dstrain: float, degree: int):
    n = round(0.2 / dstrain)
    strains = [round(dstrain * (k + 1), 10) for k in range(n)]
    if loading == "uniaxial":
        ld = {"rates": [0.0, 0.0, 1.0], "walls": ["z"], "output_strains": strains}
    else:
        ld = {"rates": [1.0, 1.0, 1.0], "output_strains": strains}
    return scene_from_dict(
        {
            "material": {"yield_stress": 100.0, "poisson": 0.3},
            "loading": ld,
            # the numerics these results were measured with, named (the defaults change)
            "mesh": {"size": size, "pole_size": size, "degree": degree, "patch_refinement": True},
            "newton": {"force_rtol": 0.0, "tangent": "exact"},
            # stiffening_limit 0: as measured, without the step control
            "stepping": {"max_strain_increment": 0.01, "stiffening_limit": 0.0},
            "output": {"field_interval": 0},
        }
    )


def main():
    loading = sys.argv[1]
    sizes = [float(s) for s in sys.argv[2].split(",")]
    steps = [float(s) for s in sys.argv[3].split(",")]
    degree = int(sys.argv[4]) if len(sys.argv) > 4 else 2
    comm = MPI.COMM_WORLD
    rows = []
    for size in sizes:
        for dstrain in steps:
            sc = scene(loading, size, dstrain, degree)
            t0 = time.perf_counter()
            outcome, problem = simulate(sc, comm=comm)
            wall = time.perf_counter() - t0
            axis = 2 if loading == "uniaxial" else 0
            strain = np.array([r.displacement[axis] for r in outcome.records]) / 0.5
            force = np.array([r.force[axis] for r in outcome.records])
            its = [r.newton_iterations for r in outcome.records[1:]]
            subs = sum(r.substeps for r in outcome.records[1:])
            forces = [
                f"{force[np.argmin(abs(strain - e))]:.2f}" if strain[-1] >= e - 1e-9 else "-"
                for e in REPORT
            ]
            rows.append(
                f"| {loading} | {size} | {degree} | {dstrain} | {problem.octant.num_cells} | "
                f"{problem.num_dofs()} | " + " | ".join(forces) + f" | {wall:.0f} | "
                f"{sum(its) / max(subs, 1):.1f} | {'ok' if outcome.completed else 'stopped'} |"
            )
            if comm.rank == 0:
                print(rows[-1], flush=True)
    if comm.rank == 0:
        head = "" if RESULTS.exists() else (
            "| loading | size mm | degree | d strain | cells | dofs | "
            + " | ".join(f"F({e})" for e in REPORT)
            + " | wall s | Newton its/step | status |\n"
            + "|---" * 14
            + "|\n"
        )  # fmt: skip
        atomic_append_text(
            RESULTS,
            head + f"<!-- {time.strftime('%Y-%m-%d')} {platform.node()} "
            f"{platform.processor() or platform.machine()}, {comm.size} MPI process(es): "
            f"python benchmarks/plastic_convergence.py {' '.join(sys.argv[1:])} -->\n"
            + "\n".join(rows)
            + "\n",
        )


if __name__ == "__main__":
    main()
