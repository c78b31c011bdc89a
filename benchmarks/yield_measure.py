"""How the yield measure (material.yield_measure: Kirchhoff or Cauchy) moves H in Table 1.

    .venv/bin/mpirun -n 2 .venv/bin/python benchmarks/yield_measure.py [PRESET] [OUT]
    (defaults: ci, results/yield_measure)

Runs the Table 1 matrix of the preset (python/sphere_triax/presets/; its 16 triaxial runs)
once per measure,
skipping runs already completed in OUT, fits H per material for each, and appends the
table (H, RMS, relative change Cauchy vs Kirchhoff, the paper's H) to
benchmarks/results/yield_measure.md with the machine, the command and the date.
"""

from __future__ import annotations

import dataclasses
import datetime
import platform
import sys
import time
from pathlib import Path

from mpi4py import MPI

from sphere_triax import compat  # noqa: F401  (dolfinx_solver before petsc4py)
from sphere_triax.analysis.table1 import PAPER_TABLE1, table1
from sphere_triax.batch import folder_state
from sphere_triax.files import atomic_append_text
from sphere_triax.simulation import simulate
from sphere_triax.study import load_preset

RESULTS = Path(__file__).parent / "results" / "yield_measure.md"


def main():
    preset = sys.argv[1] if len(sys.argv) > 1 else "ci"
    out = Path(sys.argv[2] if len(sys.argv) > 2 else "results/yield_measure")
    comm = MPI.COMM_WORLD
    fits, times = {}, {}
    for measure in ("kirchhoff", "cauchy"):
        t0 = time.perf_counter()
        folders = []
        triaxial = [r for r in load_preset(preset).runs if r.scene.loading.walls == ("x", "y", "z")]
        for name, scene in ((r.name, r.scene) for r in triaxial):
            material = dataclasses.replace(scene.material, yield_measure=measure)
            scene = dataclasses.replace(scene, material=material)
            folder = out / measure / name
            if folder_state(folder, scene) != "completed":
                if comm.rank == 0 and folder.exists():
                    for f in folder.rglob("*"):
                        if f.is_file():
                            f.unlink()
                comm.barrier()
                outcome, _ = simulate(scene, folder, comm)
                assert outcome.completed, (name, outcome.message)
            folders.append(folder)
        times[measure] = time.perf_counter() - t0
        if comm.rank == 0:
            fits[measure] = {m.key: m for m in table1(folders).materials}
    if comm.rank != 0:
        return
    paper = {(sy, nu): h for sy, nu, h, _ in PAPER_TABLE1}
    cmd = f"mpirun -n {comm.size} python benchmarks/yield_measure.py {' '.join(sys.argv[1:])}"
    lines = [
        f"\n## preset {preset} ({datetime.date.today()}, {platform.node()} "
        f"{platform.machine()}: `{cmd}`)\n\n",
        "| sy | nu | paper H | H kirchhoff | RMS | H cauchy | RMS | cauchy vs kirchhoff |\n",
        "|---|---|---|---|---|---|---|---|\n",
    ]
    for key in fits["kirchhoff"]:
        k, c = fits["kirchhoff"][key].fit, fits["cauchy"][key].fit
        lines.append(
            f"| {key[0]:g} | {key[1]:g} | {paper[key]} | {k.H:.1f} | {k.rms:.2f} | "
            f"{c.H:.1f} | {c.rms:.2f} | {100 * (c.H / k.H - 1):+.2f} % |\n"
        )
    lines.append(
        f"\nRun time: kirchhoff {times['kirchhoff']:.0f} s, cauchy {times['cauchy']:.0f} s "
        "(0 s = all runs found completed in the output folder).\n"
    )
    atomic_append_text(RESULTS, "".join(lines))
    print("".join(lines))


if __name__ == "__main__":
    main()
