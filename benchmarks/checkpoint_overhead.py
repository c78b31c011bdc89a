"""What checkpoints cost: the share of the stepping time spent writing DIR/checkpoint.h5.

    python benchmarks/checkpoint_overhead.py            # small scenes, one process
    mpirun -n 2 python benchmarks/checkpoint_overhead.py

For each scene (sy = 100 MPa, no field output, output.checkpoint_interval = 1) the run is
made twice: with the default budget (RunWriter skips a checkpoint until the run has worked
1 / CHECKPOINT_BUDGET times as long as the last one took) and with a checkpoint at every
reported step. The clock is RunWriter.write_checkpoint's (gather + write + rename, and the
decision); the share is of the stepping time (the last record's wall_time: meshing and form
compilation excluded, so it is the worst case). Results: benchmarks/results/checkpoint.md.
"""

from __future__ import annotations

import os
import tempfile
import time

from mpi4py import MPI

import sphere_triax.checkpoint as checkpoint
import sphere_triax.output as output
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate

SCENES = [  # (size, degree, walls, final strain, reported steps)
    (0.25, 1, "z", 0.2, 20),
    (0.15, 1, "xyz", 0.2, 20),
    (0.15, 2, "z", 0.06, 6),
    (0.15, 2, "xyz", 0.2, 20),
    (0.1, 2, "xyz", 0.1, 10),
    (0.05, 2, "xyz", 0.02, 2),
]

DEFAULT_BUDGET = output.CHECKPOINT_BUDGET
spent = {"seconds": 0.0, "written": 0, "calls": 0, "bytes": 0}
_write_checkpoint, _write_file = output.RunWriter.write_checkpoint, checkpoint.write_file


def _timed(self, loading, records, final=False):
    start = time.perf_counter()
    _write_checkpoint(self, loading, records, final)
    spent["seconds"] += time.perf_counter() - start
    spent["calls"] += 1


def _counted(path, data):
    spent["written"] += 1
    _write_file(path, data)
    spent["bytes"] = os.path.getsize(path)


output.RunWriter.write_checkpoint = _timed
checkpoint.write_file = _counted


def run(size, degree, walls, strain, steps, budget) -> str:
    output.CHECKPOINT_BUDGET = budget
    spent.update(seconds=0.0, written=0, calls=0, bytes=0)
    scene = scene_from_dict(
        {
            "material": {"yield_stress": 100.0},
            "loading": {
                "rates": [1.0, 1.0, 1.0] if walls == "xyz" else [0.0, 0.0, 1.0],
                "walls": list(walls),
                "final_strain": strain,
                "steps": steps,
            },
            "mesh": {"size": size, "degree": degree, "patch_refinement": False},
            # the numerics these results were measured with, named (the defaults change)
            "newton": {"force_rtol": 0.0, "tangent": "exact"},
            "stepping": {"max_strain_increment": 0.01, "stiffening_limit": 0.0},
            "output": {"field_interval": 0, "checkpoint_interval": 1},
        }
    )
    comm = MPI.COMM_WORLD
    out = comm.bcast(tempfile.mkdtemp() if comm.rank == 0 else None, root=0)
    simulate(scene, None)  # compile the forms first
    outcome, problem = simulate(scene, out)
    stepping = outcome.records[-1].wall_time
    share = 100 * spent["seconds"] / stepping
    each = 1e3 * spent["seconds"] / max(spent["written"], 1)
    label = "every step" if budget == float("inf") else f"budget {budget:g}"
    return (
        f"| {size} | P{degree} | {walls} | {steps} | {problem.num_dofs()} | {label} | "
        f"{stepping:.2f} | {spent['written']} / {spent['calls']} | {spent['bytes'] / 1e3:.0f} | "
        f"{each:.1f} | {share:.1f} |"
    )


def main() -> None:
    rows = []
    for spec in SCENES:
        for budget in (DEFAULT_BUDGET, float("inf")):
            rows.append(run(*spec, budget))
    if MPI.COMM_WORLD.rank == 0:
        print(f"MPI processes: {MPI.COMM_WORLD.size}")
        print(
            "| size | degree | walls | steps | dofs | policy | stepping s | written / calls "
            "| kB | ms per checkpoint | % of stepping |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        print("\n".join(rows))


if __name__ == "__main__":
    main()
