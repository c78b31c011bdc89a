"""Where GMRES + GAMG overtakes MUMPS, on one process and on two.

Per mesh size and law (elastic, plastic) this script runs a short 1:1:1 scene with MUMPS
to a representative state (elastic: strain 0.02; plastic: strain 0.05, where the plastic
zones have spread under the walls), then, on that state's own Jacobian, times what one
Newton iteration costs with each linear solver:

- ``assembly``: one Jacobian plus one residual assembly (the same for both solvers);
- ``solve``: a Newton-like re-solve. The KSP is set up and used once, the Jacobian is
  re-assembled (same pattern, so MUMPS redoes only the numeric factorisation and GAMG
  its whole set-up, as in a Newton iteration), then solved; best of three.

Both solvers solve the same system, so their solutions are compared too. The per-iteration
cost of a run is ``assembly + solve`` (benchmarks/results/iteration_floor.md shows a run's
s/it within 1.0-1.3x of this floor), and the Newton iteration count does not depend on the
linear solver (GAMG solves to ksp_rtol 1e-10), so the cheaper of the two per iteration is
the cheaper per run.

    .venv/bin/python benchmarks/solver_crossover.py --sizes 0.05 0.035 0.025 0.02 --json a.json
    .venv/bin/mpirun -n 2 .venv/bin/python benchmarks/solver_crossover.py ... --json b.json
    # the two-process ceiling: two serial copies side by side
    (.venv/bin/python benchmarks/solver_crossover.py ... --json c1.json &
     .venv/bin/python benchmarks/solver_crossover.py ... --json c2.json; wait)
    .venv/bin/python benchmarks/solver_crossover.py --summarise a.json b.json c1.json c2.json

``--summarise`` writes the table, the crossovers and the parallel efficiency (speed-up on
two processes over the ceiling 2 t_alone / t_side_by_side, the mean of the two copies) as
Markdown. Units: mm, s.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from sphere_triax import compat  # noqa: F401  (dolfinx_solver before petsc4py)
from sphere_triax.newton import LINEAR_SOLVERS
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate


def make_scene(size: float, plastic: bool):
    material = {"young": 1.0e4, "poisson": 0.3}
    if plastic:
        material["yield_stress"] = 100.0
    final = 0.05 if plastic else 0.02
    return scene_from_dict(
        {
            "material": material,
            "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": final, "steps": 2},
            "mesh": {"size": size, "pole_size": size / 4, "degree": 2, "patch_refinement": False},
            # force_rtol, tangent, stiffening_limit: the numerics these results were measured
            # with, named (the defaults change)
            "newton": {"linear_solver": "mumps", "force_rtol": 0.0, "tangent": "exact"},
            "stepping": {"max_strain_increment": 0.025, "stiffening_limit": 0.0},
            "output": {"field_interval": 0},
        }
    )


def slowest(comm, seconds: float) -> float:
    return comm.allreduce(seconds, op=MPI.MAX)


def time_solver(problem, solver: str, repeats: int = 3) -> dict:
    """Newton-like re-solve times of ``solver`` on ``problem``'s current Jacobian."""
    from petsc4py import PETSc  # after sphere_triax.compat (dolfinx_solver first)

    comm = problem.comm
    prefix = f"crossover_{solver}_"
    opts = PETSc.Options()
    for k, v in LINEAR_SOLVERS[solver].items():
        opts[prefix + k] = v
    if solver == "gamg":
        problem.newton.attach_rigid_body_modes()
    ksp = PETSc.KSP().create(comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(problem.newton.A)
    ksp.setFromOptions()
    y = problem.newton.b.duplicate()
    comm.barrier()
    t0 = time.perf_counter()
    ksp.solve(problem.newton.b, y)  # first solve: symbolic analysis / first set-up
    first = slowest(comm, time.perf_counter() - t0)
    times, its = [], []
    for _ in range(repeats):
        problem.newton.assemble_system()  # new values, same pattern: what Newton sees
        ksp.setOperators(problem.newton.A)
        comm.barrier()
        t0 = time.perf_counter()
        ksp.solve(problem.newton.b, y)
        times.append(slowest(comm, time.perf_counter() - t0))
        its.append(ksp.getIterationNumber())
    reason = ksp.getConvergedReason()
    solution = y.copy()
    ksp.destroy()
    y.destroy()
    return {"first": first, "solve": min(times), "ksp_its": max(its), "reason": int(reason),
            "x": solution}  # fmt: skip


def measure(size: float, plastic: bool, solvers: list[str]) -> dict:
    comm = MPI.COMM_WORLD
    scene = make_scene(size, plastic)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(comm.bcast(tmp if comm.rank == 0 else None))
        t0 = time.perf_counter()
        outcome, problem = simulate(scene, folder / "run", comm)
        run_time = slowest(comm, time.perf_counter() - t0)
        trials = []
        for _ in range(3):
            before = dict(problem.timings)
            problem.newton.assemble_system()
            trials.append(
                sum(slowest(comm, problem.timings[k] - before[k]) for k in ("jacobian", "residual"))
            )
        row = {
            "size": size,
            "plastic": plastic,
            "dofs": problem.num_dofs(),
            "ranks": comm.size,
            "completed": outcome.completed,
            "run_time": run_time,
            "assembly": min(trials),
        }
        results = {s: time_solver(problem, s) for s in solvers}
        if len(results) > 1:
            a, b = (results[s]["x"] for s in solvers[:2])
            diff = a.copy()
            diff.axpy(-1.0, b)
            row["solution_rel_diff"] = diff.norm() / a.norm()
        for s, r in results.items():
            r.pop("x").destroy()
            row[s] = r
        # peak resident memory of this process so far (the largest size so far: sizes ascend)
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB -> GB
        row["peak_rss_gb"] = comm.allreduce(rss, op=MPI.MAX)
        comm.barrier()
    return row


def crossover(rows: list[dict], plastic: bool, ranks: int) -> str:
    """The dof count where GAMG's per-iteration cost falls below MUMPS', interpolated
    log-linearly in the ratio between the two sizes that bracket it."""
    import math

    pts = sorted(
        (r["dofs"], (r["assembly"] + r["gamg"]["solve"]) / (r["assembly"] + r["mumps"]["solve"]))
        for r in rows
        if r["plastic"] == plastic and r["ranks"] == ranks and r.get("copy") is None
    )
    if not pts:
        return "not measured"
    for (n0, q0), (n1, q1) in zip(pts, pts[1:], strict=False):
        if q0 >= 1.0 > q1:
            t = math.log(q0) / (math.log(q0) - math.log(q1))
            return f"{math.exp(math.log(n0) + t * (math.log(n1) - math.log(n0))):.0f} dofs"
    if pts[0][1] < 1.0:
        return f"below {pts[0][0]} dofs (GAMG cheaper at every size measured)"
    return (
        f"above {pts[-1][0]} dofs (MUMPS cheaper at every size measured; GAMG/MUMPS "
        f"{pts[-1][1]:.2f} there)"
    )


def per_it(r: dict, solver: str) -> float:
    return r["assembly"] + r[solver]["solve"]


def summarise(paths: list[Path]) -> str:
    rows = []
    for p in paths:
        data = json.loads(p.read_text())
        for r in data["rows"]:
            r["copy"] = data.get("copy")
            r["load"] = data["load_end"]
            rows.append(r)
    alone = [r for r in rows if r["ranks"] == 1 and r["copy"] is None]
    lines = [
        "| mesh mm | law | ranks | dofs | assembly s | MUMPS solve s (first) | GAMG solve s "
        "(first) | GAMG its | MUMPS s / it | GAMG s / it | GAMG / MUMPS | solutions differ by |",
        "|" + "---|" * 12,
    ]
    for r in sorted(rows, key=lambda r: (r["copy"] or "", r["ranks"], r["plastic"], r["dofs"])):
        if r["copy"] is not None:
            continue
        m, g = r["mumps"], r["gamg"]
        lines.append(
            f"| {r['size']:g} | {'plastic' if r['plastic'] else 'elastic'} | {r['ranks']} "
            f"| {r['dofs']} | {r['assembly']:.3f} | {m['solve']:.3f} ({m['first']:.3f}) "
            f"| {g['solve']:.3f} ({g['first']:.3f}) | {g['ksp_its']} | {per_it(r, 'mumps'):.3f} "
            f"| {per_it(r, 'gamg'):.3f} | {per_it(r, 'gamg') / per_it(r, 'mumps'):.2f} "
            f"| {r.get('solution_rel_diff', float('nan')):.1e} |"
        )
    lines += ["", "Crossover (GAMG cheaper per Newton iteration above):", ""]
    for ranks in sorted({r["ranks"] for r in rows}):
        for plastic in (False, True):
            law = "plastic" if plastic else "elastic"
            lines.append(f"- {ranks} process(es), {law}: {crossover(rows, plastic, ranks)}")
    two = [r for r in rows if r["ranks"] == 2]
    copies = [r for r in rows if r["copy"] is not None]
    if two and alone and copies:
        lines += [
            "",
            "Two processes against the ceiling (speed-up = t_1 / t_2 per iteration; ceiling = "
            "2 t_1 / mean(t_copyA, t_copyB): the throughput of two serial copies side by side "
            "over one alone; efficiency = speed-up / ceiling):",
            "",
            "| mesh mm | law | solver | t_1 s / it | t_2 s / it | speed-up | ceiling "
            "| efficiency |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r2 in sorted(two, key=lambda r: (r["plastic"], r["dofs"])):
            key = (r2["size"], r2["plastic"])
            r1 = next((r for r in alone if (r["size"], r["plastic"]) == key), None)
            cs = [r for r in copies if (r["size"], r["plastic"]) == key]
            if r1 is None or len(cs) < 2:
                continue
            for s in ("mumps", "gamg"):
                t1, t2 = per_it(r1, s), per_it(r2, s)
                ceiling = 2 * t1 / (0.5 * sum(per_it(c, s) for c in cs[:2]))  # 2 t1 / mean
                lines.append(
                    f"| {r2['size']:g} | {'plastic' if r2['plastic'] else 'elastic'} | {s} "
                    f"| {t1:.3f} | {t2:.3f} | {t1 / t2:.2f} | {ceiling:.2f} "
                    f"| {t1 / t2 / ceiling:.0%} |"
                )
    lines += ["", cluster_estimate(rows)]
    return "\n".join(lines) + "\n"


#: Newton iterations of a paper-grade 1:1:1 run to strain 0.15 (steps of 0.0025: the front's
#: h0.1_pole0.025_de0.0025, benchmarks/results/front/front.md); the step count, not the
#: mesh, sets it
PAPER_GRADE_NEWTON_ITERATIONS = 349


def cluster_estimate(rows: list[dict], dofs: float = 1e7, ranks: int = 64) -> str:
    """Wall time and core-hours of a plastic 1:1:1 run with ``dofs`` on ``ranks`` processes,
    GMRES + GAMG, from the measured serial plastic rows (see the text it returns)."""
    serial = sorted(
        (r for r in rows if r["plastic"] and r["ranks"] == 1 and r["copy"] is None),
        key=lambda r: r["dofs"],
    )
    two = {r["size"]: r for r in rows if r["plastic"] and r["ranks"] == 2}
    if len(serial) < 3:
        return "Cluster estimate: needs three serial plastic sizes."
    n = [r["dofs"] for r in serial]
    k = [r["gamg"]["ksp_its"] for r in serial]
    alpha = float(np.polyfit(np.log(n), np.log(k), 1)[0])  # GMRES iterations ~ N^alpha
    top = serial[-1]
    per_rank = dofs / ranks
    its = top["gamg"]["ksp_its"] * (dofs / top["dofs"]) ** alpha
    per_ksp_it = top["gamg"]["solve"] / (top["dofs"] * top["gamg"]["ksp_its"])  # s / dof / it
    assembly = top["assembly"] / top["dofs"]  # s / dof
    ideal = per_rank * (assembly + per_ksp_it * its)  # s per Newton iteration, no parallel loss
    # per GMRES iteration (GAMG's aggregation, and so its iteration count, differs between
    # one and two processes), capped at 1: cache effects make two processes look superlinear
    eff = [
        (r1["gamg"]["solve"] / r1["gamg"]["ksp_its"])
        / (2 * two[r1["size"]]["gamg"]["solve"] / two[r1["size"]]["gamg"]["ksp_its"])
        for r1 in serial
        if r1["size"] in two
    ]
    e_hi = min(1.0, eff[-1]) if eff else 0.8  # at the largest size run on both
    e_lo = 0.5 * e_hi
    lines = [
        f"Cluster estimate ({dofs:.0e} dofs, {ranks} ranks, GMRES + GAMG, plastic 1:1:1 to "
        f"strain 0.15 at the paper-grade step of 0.0025, {PAPER_GRADE_NEWTON_ITERATIONS} "
        "Newton iterations):",
        "",
        f"- per rank {per_rank:.3g} dofs; GMRES iterations grow as N^{alpha:.2f} over the serial "
        f"plastic sizes ({', '.join(f'{x}: {y}' for x, y in zip(n, k, strict=True))}), so "
        f"{its:.0f} per solve at {dofs:.0e} dofs (from {top['gamg']['ksp_its']} at "
        f"{top['dofs']});",
        f"- per dof, measured at {top['dofs']} dofs on one process: assembly "
        f"{1e6 * assembly:.2f} us, one GAMG-preconditioned GMRES iteration {1e6 * per_ksp_it:.3f} "
        f"us; without parallel loss a Newton iteration takes {ideal:.1f} s;",
        f"- parallel efficiency: {100 * e_hi:.0f} % (two processes here, per GMRES iteration at "
        f"the largest size run on both: speed-up / 2, capped at 100 %) as the optimistic "
        f"bound, half of it ({100 * e_lo:.0f} %: communication and AMG coarse levels across "
        "nodes) as the pessimistic one; the Newton count is the 0.1 mm front run's, and a "
        "finer mesh may need a few more per step;",
    ]
    for e, word in ((e_hi, "optimistic"), (e_lo, "pessimistic")):
        wall = PAPER_GRADE_NEWTON_ITERATIONS * ideal / e
        lines.append(
            f"- {word}: {ideal / e:.1f} s per Newton iteration, {wall / 3600:.1f} h wall, "
            f"{ranks * wall / 3600:.0f} core-hours per run"
        )
    mumps_rss = max((r.get("peak_rss_gb") or 0.0) for r in serial)
    if mumps_rss:
        lines.append(
            f"- LU instead: the serial process peaked at {mumps_rss:.1f} GB at {top['dofs']} dofs; "
            f"3-D nested-dissection fill grows as N^(4/3), so about "
            f"{mumps_rss * (dofs / top['dofs']) ** (4 / 3) / 1000:.1f} TB at {dofs:.0e} dofs"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[0.05])
    ap.add_argument("--laws", nargs="+", default=["elastic", "plastic"],
                    choices=["elastic", "plastic"])  # fmt: skip
    ap.add_argument("--json", type=Path, help="write the measurements here (rank 0)")
    ap.add_argument("--copy", default=None, help="label of a side-by-side copy (the ceiling)")
    ap.add_argument("--summarise", type=Path, nargs="+", help="summarise these JSON files")
    args = ap.parse_args()
    comm = MPI.COMM_WORLD
    if args.summarise:
        if comm.rank == 0:
            print(summarise(args.summarise))
        return
    rows = []
    for size in args.sizes:
        for law in args.laws:
            row = measure(size, law == "plastic", ["mumps", "gamg"])
            rows.append(row)
            if comm.rank == 0:
                print(
                    f"{size:g} mm {law} {row['dofs']} dofs: assembly {row['assembly']:.3f} s, "
                    f"MUMPS {row['mumps']['solve']:.3f} s, GAMG {row['gamg']['solve']:.3f} s "
                    f"({row['gamg']['ksp_its']} its), differ {row['solution_rel_diff']:.1e}",
                    flush=True,
                )
                if args.json:  # after every row: a long run killed keeps what it measured
                    write_json(args.json, rows, comm.size, args.copy)


def write_json(path: Path, rows: list[dict], ranks: int, copy: str | None) -> None:
    data = {
        "date": str(datetime.date.today()),
        "machine": f"{platform.node()} ({os.cpu_count()} cores, {platform.machine()})",
        "ranks": ranks,
        "copy": copy,
        "load_end": os.getloadavg()[0],
        "rows": rows,
    }
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(path)


if __name__ == "__main__":
    main()
