"""What one Newton iteration costs against its floor (issue 8, item 6).

The floor of an iteration is one Jacobian assembly, one residual assembly and one linear
solve from scratch (for MUMPS: analysis, factorisation and solve; for GAMG: set-up and
GMRES).  Everything else an iteration does is overhead: the line search's extra residual
evaluations, PETSc and Python bookkeeping.  This script runs a short 1:1:1 scene (sy 100,
nu 0.3, to strain 0.06 in steps of 0.01), plastic and purely elastic, on the same mesh, and
then times the floor's three parts at the run's final state in the same process (each the
best of three), so that the ratio holds even when the machine is not idle.

    .venv/bin/python benchmarks/iteration_floor.py --sizes 0.08 0.05 --solvers mumps gamg
    .venv/bin/mpirun -n 2 .venv/bin/python benchmarks/iteration_floor.py --sizes 0.05

writes (rank 0) a Markdown table to --out (default: print only).  Units: mm, s.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import tempfile
import time
from pathlib import Path

from mpi4py import MPI

from sphere_triax import compat  # noqa: F401  (dolfinx_solver before petsc4py)
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate


def make_scene(size: float, plastic: bool, solver: str, force_rtol: float = 0.0):
    material = {"young": 1.0e4, "poisson": 0.3}
    if plastic:
        material["yield_stress"] = 100.0
    return scene_from_dict(
        {
            "material": material,
            "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": 0.06, "steps": 6},
            "mesh": {"size": size, "pole_size": size / 4, "degree": 2, "patch_refinement": False},
            "solver": {
                "max_strain_increment": 0.01,
                "linear_solver": solver,
                "force_rtol": force_rtol,
            },
            "output": {"field_interval": 0},
        }
    )


def best_of(n: int, fn) -> float:
    times = []
    for _ in range(n):
        MPI.COMM_WORLD.barrier()
        t0 = time.perf_counter()
        fn()
        times.append(MPI.COMM_WORLD.allreduce(time.perf_counter() - t0, op=MPI.MAX))
    return min(times)


def floor_parts(problem) -> dict[str, float]:
    """Best-of-3 times of one Jacobian assembly, one residual assembly and one linear solve
    from scratch with the run's own KSP options, at the problem's current state."""
    from petsc4py import PETSc  # after sphere_triax.compat (dolfinx_solver first)

    saved_t, saved_n = dict(problem.timings), dict(problem.evaluations)
    trials = []
    for _ in range(3):  # per trial the slowest rank, then the best trial (as best_of)
        before = dict(problem.timings)
        problem.assemble_system()
        mine = [problem.timings[k] - before[k] for k in ("jacobian", "residual")]
        trials.append([MPI.COMM_WORLD.allreduce(t, op=MPI.MAX) for t in mine])
    t_jac, t_res = (min(column) for column in zip(*trials, strict=True))
    problem.timings.update(saved_t)
    problem.evaluations.update(saved_n)

    def solve():
        ksp = PETSc.KSP().create(problem.comm)
        ksp.setOptionsPrefix(problem.prefix)
        ksp.setOperators(problem.A)
        ksp.setFromOptions()
        y = problem.b.duplicate()
        ksp.solve(problem.b, y)
        ksp.destroy()
        y.destroy()

    t_solve = best_of(3, solve)
    return {"jacobian": t_jac, "residual": t_res, "solve": t_solve}


def measure(size: float, plastic: bool, solver: str, force_rtol: float = 0.0) -> dict:
    scene = make_scene(size, plastic, solver, force_rtol)
    comm = MPI.COMM_WORLD
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(comm.bcast(tmp if comm.rank == 0 else None))
        outcome, problem = simulate(scene, folder / "run", comm)
        its = sum(r.newton_iterations for r in outcome.records)
        steps = sum(r.substeps for r in outcome.records)
        t = {k: comm.allreduce(v, op=MPI.MAX) for k, v in problem.timings.items()}
        parts = floor_parts(problem)
        row = {
            "size": size,
            "plastic": plastic,
            "solver": solver,
            "dofs": problem.num_dofs(),
            "iterations": its,
            "substeps": steps,
            "residual_per_it": problem.evaluations["residual"] / its,
            "jacobian_per_it": problem.evaluations["jacobian"] / its,
            "per_it": t["snes"] / its,
            "assembly_per_it": (t["jacobian"] + t["residual"]) / its,
            "solve_per_it": (t["snes"] - t["jacobian"] - t["residual"]) / its,
            "history_per_step": t["history"] / max(steps, 1),
            "floor": sum(parts.values()),
            **{f"floor_{k}": v for k, v in parts.items()},
            "completed": outcome.completed,
        }
        comm.barrier()
    return row


def table(rows: list[dict]) -> str:
    head = (
        "| mesh mm | law | solver | dofs | Newton its | residuals / it | s / it | floor s "
        "(J + F + solve) | s / it / floor | assembly s / it | solve s / it | history s / step |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        lines.append(
            f"| {r['size']:g} | {'plastic' if r['plastic'] else 'elastic'} | {r['solver']} "
            f"| {r['dofs']} | {r['iterations']} | {r['residual_per_it']:.2f} "
            f"| {r['per_it']:.3f} | {r['floor']:.3f} ({r['floor_jacobian']:.3f} + "
            f"{r['floor_residual']:.3f} + {r['floor_solve']:.3f}) | {r['per_it'] / r['floor']:.2f} "
            f"| {r['assembly_per_it']:.3f} | {r['solve_per_it']:.3f} "
            f"| {r['history_per_step']:.3f} |"
        )
    lines.append("")
    lines.append("| mesh mm | solver | plastic s / it over elastic s / it |")
    lines.append("|---|---|---|")
    for r in rows:
        if r["plastic"]:
            e = next(
                (x for x in rows if not x["plastic"] and (x["size"], x["solver"]) ==
                 (r["size"], r["solver"])),
                None,
            )  # fmt: skip
            if e is not None:
                lines.append(f"| {r['size']:g} | {r['solver']} | {r['per_it'] / e['per_it']:.2f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[0.05])
    ap.add_argument("--solvers", nargs="+", default=["mumps"], choices=["mumps", "gamg"])
    ap.add_argument("--out", type=Path, default=None, help="append the table to this file")
    ap.add_argument("--force-rtol", type=float, default=0.0, help="solver.force_rtol")
    args = ap.parse_args()
    comm = MPI.COMM_WORLD
    rows = []
    for size in args.sizes:
        for solver in args.solvers:
            for plastic in (False, True):
                rows.append(measure(size, plastic, solver, args.force_rtol))
                if comm.rank == 0:
                    r = rows[-1]
                    print(
                        f"{size:g} mm {solver} {'plastic' if plastic else 'elastic'}: "
                        f"{r['iterations']} its, {r['per_it']:.3f} s/it, floor {r['floor']:.3f} s",
                        flush=True,
                    )
    if comm.rank == 0:
        load = os.getloadavg()[0]
        text = (
            f"\n## {datetime.date.today()}, {platform.node()} ({os.cpu_count()} cores), "
            f"{comm.size} MPI process(es), load average {load:.2f} at the end\n\n"
            f"Command: `python benchmarks/iteration_floor.py --sizes "
            f"{' '.join(f'{s:g}' for s in args.sizes)} --solvers {' '.join(args.solvers)}"
            f" --force-rtol {args.force_rtol:g}`"
            f"{' under mpirun -n ' + str(comm.size) if comm.size > 1 else ''}\n\n" + table(rows)
        )
        print(text)
        if args.out is not None:
            with open(args.out, "a") as f:
                f.write(text)


if __name__ == "__main__":
    main()
