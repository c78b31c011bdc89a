"""What one Newton iteration costs against its floor.

The floor of an iteration is one Jacobian assembly, one residual assembly and one linear
solve as the run does it: for MUMPS, a numeric factorisation and the triangular solves of a
matrix whose pattern has been analysed before (the run analyses once, on its first
Jacobian; a floor that solved from scratch, analysis included, would put elastic runs below
it: benchmarks/results/iteration_floor.md); for GAMG, set-up and GMRES.  Everything else an
iteration does is overhead: the line search's extra residual evaluations, PETSc and Python
bookkeeping.  The time per iteration counts every iteration SNES made, those of failed
(cut-back) sub-steps included, since the run's SNES time includes them.
This script runs a short 1:1:1 scene (sy 100, nu 0.3, to strain 0.06 in steps of 0.01),
plastic and purely elastic, on the same mesh, and then times the floor's three parts at the
run's final state in the same process (each the best of three), so that the ratio holds
even when the machine is not idle.

The profile (second table) splits the run's and the floor's time by PETSc's own log
events, per Newton iteration: the numeric factorisation (MatLUFactorNum or
MatCholeskyFactorNum), the symbolic one (analysis; how many times it ran), the triangular
solves (MatSolve), the Jacobian and residual callbacks (SNESJacobianEval,
SNESFunctionEval), and what SNESSolve spends outside all of these (line search vector
work, norms, the monitor): so a ratio above 1 says where it comes from.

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
            "newton": {"linear_solver": solver, "force_rtol": force_rtol, "tangent": "exact"},
            "stepping": {"max_strain_increment": 0.01, "stiffening_limit": 0.0},
            "output": {"field_interval": 0},
        }
    )


#: PETSc log events of the profile (petsc4py registers a name once; asking again returns it)
EVENTS = (
    "SNESSolve", "SNESJacobianEval", "SNESFunctionEval", "SNESLineSearch", "KSPSolve",
    "PCSetUp", "MatLUFactorSym", "MatLUFactorNum", "MatCholFctrSym", "MatCholFctrNum",
    "MatSolve",
)  # fmt: skip


def petsc_events() -> dict[str, tuple[int, float]]:
    """(count, seconds) of each event so far on this rank (PETSc.Log.begin() in main)."""
    from petsc4py import PETSc  # after sphere_triax.compat (dolfinx_solver first)

    out = {}
    for name in EVENTS:
        info = PETSc.Log.Event(name).getPerfInfo()
        out[name] = (int(info["count"]), float(info["time"]))
    return out


def event_delta(before, after) -> dict[str, tuple[int, float]]:
    """Counts and the slowest rank's seconds between two snapshots."""
    comm = MPI.COMM_WORLD
    return {
        k: (after[k][0] - before[k][0], comm.allreduce(after[k][1] - before[k][1], op=MPI.MAX))
        for k in EVENTS
    }


def profile(ev: dict[str, tuple[int, float]], its: int) -> dict[str, float]:
    """Seconds per iteration by part; the factorisation is LU's or Cholesky's (whichever ran)."""
    num = ev["MatLUFactorNum"][1] + ev["MatCholFctrNum"][1]
    sym = ev["MatLUFactorSym"][1] + ev["MatCholFctrSym"][1]
    n_sym = ev["MatLUFactorSym"][0] + ev["MatCholFctrSym"][0]
    jac, res, ksp, pc = (ev[k][1] for k in ("SNESJacobianEval", "SNESFunctionEval",
                                             "KSPSolve", "PCSetUp"))  # fmt: skip
    total = ev["SNESSolve"][1]
    return {
        "total": total / its,
        "factor_num": num / its,
        "factor_sym": sym / its,
        "n_sym": n_sym,
        "n_num": ev["MatLUFactorNum"][0] + ev["MatCholFctrNum"][0],
        "matsolve": ev["MatSolve"][1] / its,
        "pc_other": (pc - num - sym) / its,
        "ksp_other": (ksp - ev["MatSolve"][1]) / its,
        "jacobian": jac / its,
        "residual": res / its,
        "rest": (total - jac - res - pc - ksp) / its,
    }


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
        problem.newton.assemble_system()
        mine = [problem.timings[k] - before[k] for k in ("jacobian", "residual")]
        trials.append([MPI.COMM_WORLD.allreduce(t, op=MPI.MAX) for t in mine])
    t_jac, t_res = (min(column) for column in zip(*trials, strict=True))
    problem.timings.update(saved_t)
    problem.evaluations.update(saved_n)

    def first_solve():
        """A KSP with the run's options, set up and solved once (analysis included)."""
        ksp = PETSc.KSP().create(problem.comm)
        ksp.setOptionsPrefix(problem.newton.prefix)
        ksp.setOperators(problem.newton.A)
        ksp.setFromOptions()
        y = problem.newton.b.duplicate()
        ksp.solve(problem.newton.b, y)
        return ksp, y

    def solve():
        for obj in first_solve():
            obj.destroy()

    before = petsc_events()
    t_scratch = best_of(3, solve)
    ev = event_delta(before, petsc_events())

    # As in the run: the symbolic analysis once, then per iteration a new matrix state
    # (same pattern) refactorised numerically and solved.
    ksp, y = first_solve()

    def refactor_and_solve():
        problem.newton.A.assemble()  # a new state: PCSetUp refactorises, reusing the analysis
        ksp.solve(problem.newton.b, y)

    t_solve = best_of(3, refactor_and_solve)
    ksp.destroy()
    y.destroy()
    # the profile of a solve from scratch: the mean of the three
    return {"jacobian": t_jac, "residual": t_res, "solve": t_solve, "scratch": t_scratch}, (
        profile(ev, 3)
    )


def measure(size: float, plastic: bool, solver: str, force_rtol: float = 0.0) -> dict:
    scene = make_scene(size, plastic, solver, force_rtol)
    comm = MPI.COMM_WORLD
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(comm.bcast(tmp if comm.rank == 0 else None))
        before = petsc_events()
        outcome, problem = simulate(scene, folder / "run", comm)
        run_events = event_delta(before, petsc_events())
        its = sum(r.newton_iterations for r in outcome.records)
        steps = sum(r.substeps for r in outcome.records)
        t = {k: comm.allreduce(v, op=MPI.MAX) for k, v in problem.timings.items()}
        parts, floor_profile = floor_parts(problem)
        # every iteration of the run, failed sub-steps' included (SNESSolve counts them all)
        its_all = run_events["SNESJacobianEval"][0]
        row = {
            "size": size,
            "plastic": plastic,
            "solver": solver,
            "dofs": problem.num_dofs(),
            "iterations": its,
            "substeps": steps,
            "residual_per_it": problem.evaluations["residual"] / its_all,
            "jacobian_per_it": problem.evaluations["jacobian"] / its_all,
            # every iteration the SNES made, failed sub-steps' included: the time is theirs too
            "per_it": t["snes"] / its_all,
            "assembly_per_it": (t["jacobian"] + t["residual"]) / its_all,
            "solve_per_it": (t["snes"] - t["jacobian"] - t["residual"]) / its_all,
            "history_per_step": t["history"] / max(steps, 1),
            "floor": parts["jacobian"] + parts["residual"] + parts["solve"],
            **{f"floor_{k}": v for k, v in parts.items()},
            "completed": outcome.completed,
            "iterations_all": its_all,
            "run_profile": profile(run_events, max(its_all, 1)),
            "floor_profile": floor_profile,
        }
        comm.barrier()
    return row


def table(rows: list[dict]) -> str:
    head = (
        "| mesh mm | law | solver | dofs | Newton its (all) | residuals / it | s / it | floor s "
        "(J + F + solve) | s / it / floor | assembly s / it | solve s / it | history s / step |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        lines.append(
            f"| {r['size']:g} | {'plastic' if r['plastic'] else 'elastic'} | {r['solver']} "
            f"| {r['dofs']} | {r['iterations']} ({r['iterations_all']}) "
            f"| {r['residual_per_it']:.2f} "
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
    lines.append("")
    lines.append(
        "Profile, s per Newton iteration (PETSc log events, slowest rank; run: every "
        "iteration including failed sub-steps'; floor: the mean of its three solves from "
        "scratch, with the floor's own Jacobian and residual assemblies):"
    )
    lines.append("")
    lines.append(
        "| mesh mm | law | solver | what | total | factorisation, numeric | symbolic "
        "(times run) | triangular solves | rest of PC set-up | rest of KSP | Jacobian "
        "callback | residual callbacks | rest of SNES |"
    )
    lines.append("|" + "---|" * 13)
    for r in rows:
        law = "plastic" if r["plastic"] else "elastic"
        for what, p in (("run", r["run_profile"]), ("floor", r["floor_profile"])):
            jac = p["jacobian"] if what == "run" else r["floor_jacobian"]
            res = p["residual"] if what == "run" else r["floor_residual"]
            total = p["total"] if what == "run" else (
                p["factor_num"] + p["factor_sym"] + p["matsolve"] + p["pc_other"]
                + p["ksp_other"] + jac + res
            )  # fmt: skip
            lines.append(
                f"| {r['size']:g} | {law} | {r['solver']} | {what} | {total:.3f} "
                f"| {p['factor_num']:.3f} | {p['factor_sym']:.3f} ({p['n_sym']}) "
                f"| {p['matsolve']:.3f} | {p['pc_other']:.3f} | {p['ksp_other']:.3f} "
                f"| {jac:.3f} | {res:.3f} | {p['rest'] if what == 'run' else 0.0:.3f} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[0.05])
    ap.add_argument("--solvers", nargs="+", default=["mumps"], choices=["mumps", "gamg"])
    ap.add_argument("--out", type=Path, default=None, help="append the table to this file")
    ap.add_argument("--force-rtol", type=float, default=0.0, help="newton.force_rtol")
    args = ap.parse_args()
    from petsc4py import PETSc  # after sphere_triax.compat (dolfinx_solver first)

    PETSc.Log.begin()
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
