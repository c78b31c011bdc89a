"""Newton iterations at fixed accuracy: 1:1:1 (sy 100, nu 0.3) to strain 0.2, with
Newton's convergence stated relative to the load (``newton.force_rtol``).

    .venv/bin/python benchmarks/newton_budget.py SIZE POLE STEP [--symmetric] \
        [--force-rtol 0 1e-4 ...] [--tangent exact symmetric] [--return-map radial midpoint] \
        [--penalty 10 30 100 ...] \
        [--out benchmarks/results/newton_budget.md]
    .venv/bin/python benchmarks/newton_budget.py --coarse [--force-rtol 0 1e-5 1e-4 3e-4]

``--coarse``: the scene of tests/test_newton_tolerance.py (0.15 mm, 1:1:1 to 0.06, steps
0.005); prints the iterations per reported interval and the largest relative force change
against the first tolerance given (no reference, no file written).

Each variant runs in this process, after a warm-up that compiles the forms, so the wall
times exclude JIT compilation. The error is against the front's reference (0.04 mm mesh,
Richardson in the load step, averaged over the three walls; stored in
benchmarks/results/front/front.json, which says how it was made) at strains 0.05, 0.10,
0.15 (the reference ends there); the Newton count is the whole run to 0.2. Appends a table
to ``--out`` with the machine, the command and the date.
"""

from __future__ import annotations

import argparse
import datetime
import itertools
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from sphere_triax import compat  # noqa: F401  (dolfinx_solver before petsc4py)
from sphere_triax.files import atomic_append_text, read_toml
from sphere_triax.scene import SceneError, scene_from_dict
from sphere_triax.simulation import simulate

ROOT = Path(__file__).resolve().parent
COARSE_SCENE = ROOT / "scenes" / "newton_1-1-1_h0.15_coarse.toml"  # the tests' coarse scene
FRONT = ROOT / "results" / "front" / "front.json"
CHECK = (0.05, 0.10, 0.15)
FINAL = 0.2


def reference() -> np.ndarray:
    """The front's 1:1:1 reference: mean wall force (N) at CHECK."""
    ref = json.loads(FRONT.read_text())
    assert tuple(ref["strains"]) == CHECK, ref["strains"]
    return np.array([np.mean(f) for f in ref["references"]["1:1:1"]["forces"]])


def scene(size, pole, step, symmetric, force_rtol, final=FINAL, tangent="exact", rmap="radial",
          penalty=100.0):  # fmt: skip
    return scene_from_dict(
        {
            "material": {"yield_stress": 100.0, "poisson": 0.3},
            "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": final,
                        "output_strains": [s for s in CHECK if s < final] + [final]},
            "mesh": {"size": size, "pole_size": pole, "symmetric": symmetric,
                     "patch_refinement": False},
            "newton": {"force_rtol": force_rtol, "linear_solver": "mumps", "tangent": tangent},
            # cutback_factor 0.5: halving, as the recorded results were measured
            "stepping": {"max_strain_increment": step, "cutback_factor": 0.5,
                         "stiffening_limit": 0.0},
            "constitutive": {"return_map": rmap},
            "contact": {"penalty_factor": penalty},
            "output": {"field_interval": 0},
        }
    )  # fmt: skip


def measure(size, pole, step, symmetric, force_rtol, tangent="exact", rmap="radial",
            penalty=100.0):  # fmt: skip
    t0 = time.perf_counter()
    outcome, problem = simulate(
        scene(size, pole, step, symmetric, force_rtol, tangent=tangent, rmap=rmap,
              penalty=penalty)
    )  # fmt: skip
    wall = time.perf_counter() - t0
    at_check = outcome.records[1 : 1 + len(CHECK)]  # reported at CHECK, then at FINAL
    forces = np.array([np.mean(r.force) for r in at_check])
    spread = max(np.ptp(r.force) / np.max(r.force) for r in at_check)
    return {
        "done": outcome.completed,
        "its": sum(r.newton_iterations for r in outcome.records),
        "its_to_0.15": sum(r.newton_iterations for r in outcome.records[: 1 + len(CHECK)]),
        "cutbacks": sum(r.cutbacks for r in outcome.records),
        "failed": sum(r.failed_iterations for r in outcome.records),
        "forces": forces,
        "penetration": [r.mean_penetration for r in at_check],
        "spread": spread,
        "wall": wall,
        "dofs": problem.num_dofs(),
    }


def coarse(tolerances):
    """The test's coarse scene at each tolerance: iterations and force change."""
    first = None
    for tol in tolerances:
        data = read_toml(COARSE_SCENE, "scene file", SceneError)
        data["newton"]["force_rtol"] = tol
        outcome, _ = simulate(scene_from_dict(data))
        forces = np.array([r.force for r in outcome.records[1:]])
        first = forces if first is None else first
        its = [r.newton_iterations for r in outcome.records[1:]]
        print(f"force_rtol {tol:g}: its {its} = {sum(its)}, "
              f"max |F / F_first - 1| = {np.max(np.abs(forces / first - 1)):.2e}")  # fmt: skip


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("size", type=float, nargs="?")
    ap.add_argument("pole", type=float, nargs="?")
    ap.add_argument("step", type=float, nargs="?")
    ap.add_argument("--symmetric", action="store_true")
    ap.add_argument("--coarse", action="store_true")
    ap.add_argument("--force-rtol", type=float, nargs="+", default=[0.0, 1e-4])
    ap.add_argument(
        "--tangent", nargs="+", default=["exact"], choices=["exact", "symmetric"],
        help="newton.tangent: each with each --force-rtol",
    )  # fmt: skip
    ap.add_argument(
        "--return-map",
        nargs="+",
        default=["radial"],
        choices=["radial", "midpoint"],
        help="constitutive.return_map: each with each tangent and --force-rtol",
    )
    ap.add_argument(
        "--penalty", nargs="+", type=float, default=[100.0],
        help="contact.penalty_factor: each with each variant",
    )  # fmt: skip
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "newton_budget.md")
    args = ap.parse_args()
    if args.coarse:
        return coarse(args.force_rtol)
    if args.step is None:
        ap.error("SIZE POLE STEP are required without --coarse")
    ref = reference()
    variants = list(itertools.product(args.return_map, args.tangent))
    for rmap, tangent in variants:  # compile every variant's forms before timing
        simulate(
            scene(args.size, args.pole, args.step, args.symmetric, 0.0, 2 * args.step, tangent,
                  rmap)
        )  # fmt: skip
    rows = []
    for (rmap, tangent), pen, tol in itertools.product(variants, args.penalty, args.force_rtol):
        m = measure(args.size, args.pole, args.step, args.symmetric, tol, tangent, rmap, pen)
        err = 100 * (m["forces"] / ref - 1)
        rows.append(
            f"| {rmap} | {tangent} | {pen:g} | {tol:g} | {m['its']} | "
            f"{m['its_to_0.15']} | {m['cutbacks']} | {m['failed']} | "
            + " | ".join(f"{e:+.2f} %" for e in err)
            + f" | {np.max(np.abs(err)):.2f} % | "
            + " / ".join(f"{1e6 * g:.1f}" for g in m["penetration"])
            + f" | {100 * m['spread']:.2f} % | {m['wall']:.1f} |"
            + ("" if m["done"] else " not completed |")
        )
        print(rows[-1], flush=True)
    mesh = f"{args.size:g} mm, pole {args.pole:g} mm" + (", symmetric" if args.symmetric else "")
    text = [
        f"\n## 1:1:1 to {FINAL:g}, {mesh}, steps {args.step:g} ({m['dofs']} dofs), "
        f"{datetime.date.today().isoformat()}\n",
        f"Machine: {platform.node()} ({platform.machine()}), one process, MUMPS. Command: "
        f"`.venv/bin/python benchmarks/newton_budget.py {' '.join(sys.argv[1:])}`\n",
        "| return map | tangent | penalty factor | force_rtol | Newton its to 0.2 | "
        "to 0.15 | cutbacks | failed its | err 0.05 | err 0.1 | err 0.15 | max | "
        "mean penetration (nm) 0.05 / 0.1 / 0.15 | wall spread | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
    ]
    atomic_append_text(args.out, "\n".join(text) + "\n")


if __name__ == "__main__":
    main()
