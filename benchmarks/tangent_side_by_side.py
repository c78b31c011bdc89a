"""The exact and the symmetric tangent (newton.tangent) timed as a study runs them: one
serial run per MPI process, two processes side by side.

    .venv/bin/mpirun -n 2 .venv/bin/python benchmarks/tangent_side_by_side.py [--reps 3] \
        [--final 0.05] [--out benchmarks/results/newton_budget.md]

Every process runs 1:1:1 (sy 100 MPa, nu 0.3) on the paper preset's mesh and steps (0.08 mm,
pole 0.02 mm, symmetric octant, sub-steps of 0.0025, force_rtol 1e-4) to ``--final``,
alternating the two tangents (rank 0 starts with the exact one, rank 1 with the symmetric
one, so that each pairing occurs), ``--reps`` times each, after one warm-up run of each that
compiles the forms. The VM's wall times spread by +-15 % between equal runs, hence medians.
Rank 0 appends a table to ``--out`` with the machine, the command and the date.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import statistics
import sys
import time
from pathlib import Path

from mpi4py import MPI

from sphere_triax import compat  # noqa: F401  (dolfinx_solver before petsc4py)
from sphere_triax.files import atomic_append_text
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate

ROOT = Path(__file__).resolve().parent
TANGENTS = ("exact", "symmetric")


def scene(tangent: str, final: float):
    return scene_from_dict(
        {
            "material": {"yield_stress": 100.0, "poisson": 0.3},
            "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": final,
                        "steps": round(final / 0.0025)},  # reported every sub-step
            "mesh": {"size": 0.08, "pole_size": 0.02, "symmetric": True, "patch_refinement": False},
            "newton": {"force_rtol": 1e-4, "linear_solver": "mumps", "tangent": tangent},
            "stepping": {"max_strain_increment": 0.0025, "stiffening_limit": 0.0},
            "output": {"field_interval": 0},
        }
    )  # fmt: skip


def one_run(tangent: str, final: float) -> dict:
    t0 = time.perf_counter()
    outcome, problem = simulate(scene(tangent, final), None, MPI.COMM_SELF)
    wall = time.perf_counter() - t0
    t = problem.timings
    return {
        "tangent": tangent,
        "its": sum(r.newton_iterations for r in outcome.records),
        "wall": wall,
        "jacobian": t["jacobian"],
        "solve": t["snes"] - t["jacobian"] - t["residual"],
        "force": float(outcome.records[-1].force[0]),
        "done": outcome.completed,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--final", type=float, default=0.05)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "newton_budget.md")
    args = ap.parse_args()
    comm = MPI.COMM_WORLD
    order = TANGENTS if comm.rank % 2 == 0 else TANGENTS[::-1]
    for tangent in order:  # compile
        simulate(scene(tangent, 2 * 0.0025), None, MPI.COMM_SELF)
    comm.barrier()
    mine = [one_run(t, args.final) for _ in range(args.reps) for t in order]
    rows = [r for part in comm.gather(mine) or [] for r in part]
    if comm.rank != 0:
        return
    lines = []
    for tangent in TANGENTS:
        rs = [r for r in rows if r["tangent"] == tangent]
        med = {k: statistics.median(r[k] for r in rs) for k in ("wall", "jacobian", "solve")}
        lines.append(
            f"| {tangent} | {len(rs)} | {sorted({r['its'] for r in rs})} | "
            f"{min(r['wall'] for r in rs):.1f}-{max(r['wall'] for r in rs):.1f} | "
            f"{med['wall']:.1f} | {med['jacobian']:.1f} | {med['solve']:.1f} | "
            f"{rs[0]['force']:.6f} | {all(r['done'] for r in rs)} |"
        )
        print(lines[-1], flush=True)
    text = [
        f"\n## exact against symmetric tangent, {comm.size} runs side by side, 1:1:1 to "
        f"{args.final:g} (paper preset mesh and steps), {datetime.date.today().isoformat()}\n",
        f"Machine: {platform.node()} ({platform.machine()}), {comm.size} processes, one serial "
        f"run each. Command: `.venv/bin/mpirun -n {comm.size} .venv/bin/python "
        f"benchmarks/tangent_side_by_side.py {' '.join(sys.argv[1:])}`\n",
        "| tangent | runs | Newton its | wall s (range) | wall s (median) | Jacobian s "
        "(median) | linear solves s (median) | F_x at the end (N) | completed |",
        "|---|---|---|---|---|---|---|---|---|",
        *lines,
    ]
    atomic_append_text(args.out, "\n".join(text) + "\n")


if __name__ == "__main__":
    main()
