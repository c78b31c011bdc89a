"""What load-step accuracy costs: plain runs, the midpoint return and Richardson
extrapolation, for 1:1:1 and uniaxial loading (nu 0.3, sy 100 MPa) to strain 0.15.

    .venv/bin/python benchmarks/step_accuracy.py [SIZE POLE_SIZE [LOADING...]] [--only METHOD...]
    (default 0.08 0.02 1:1:1 uniaxial, every method)

Reference: Richardson extrapolation of the two finest plain runs (80 and 160 steps), after
the observed order from 40/80/160 steps is printed (it should be near 1 for the
extrapolation to hold). Every method is measured in the same process, forms compiled by a
warm-up first, so the wall times exclude JIT compilation. Appends a markdown table to
benchmarks/results/step_accuracy.md with the machine, the command and the date.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import sys
import time
from pathlib import Path

import numpy as np

from sphere_triax import compat  # noqa: F401  (dolfinx_solver before petsc4py)
from sphere_triax.files import atomic_append_text
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate

RESULTS = Path(__file__).parent / "results" / "step_accuracy.md"
FINAL = 0.15
CHECK = (0.05, 0.10, 0.15)
LOADINGS = {
    "1:1:1": {"rates": [1.0, 1.0, 1.0]},
    "uniaxial": {"rates": [0.0, 0.0, 1.0], "walls": ["z"]},
}
#: name -> (sub-steps to 0.15, scene keys by section)
METHODS = {
    "plain 20": (20, {}),
    "richardson 10+20": (20, {"stepping": {"richardson": True}}),
    "richardson 20+40": (40, {"stepping": {"richardson": True}}),
    "midpoint 10": (10, {"constitutive": {"return_map": "midpoint"}}),
    "midpoint 20": (20, {"constitutive": {"return_map": "midpoint"}}),
    "midpoint 40": (40, {"constitutive": {"return_map": "midpoint"}}),
}
REFERENCE = (40, 80, 160)


def scene(loading, steps, size, pole, keys):
    data = {
        "material": {"yield_stress": 100.0, "poisson": 0.3},
        "loading": {**LOADINGS[loading], "output_strains": list(CHECK)},
        "mesh": {"size": size, "pole_size": pole, "patch_refinement": False},
        # the numerics these results were measured with, named (the defaults change)
        "newton": {"force_rtol": 0.0, "tangent": "exact"},
        # halving, as the recorded results were measured (cut-backs change the sub-step path)
        "stepping": {
            "max_strain_increment": FINAL / steps,
            "cutback_factor": 0.5,
            "stiffening_limit": 0.0,
        },
        "output": {"field_interval": 0},
    }
    for section, table in keys.items():
        data.setdefault(section, {}).update(table)
    return scene_from_dict(data)


def observed_orders(f1, f2, f4) -> list[str]:
    """log2((F2 - F1) / (F4 - F2)) per strain from three runs whose steps halve, printed;
    "n/a" where it says nothing: the finer difference is at round-off (the runs coincide)
    or the two differences have opposite signs (not yet in the asymptotic range)."""
    out = []
    for a, b, c in zip(f1, f2, f4, strict=True):
        d1, d2 = b - a, c - b
        if abs(d2) <= 1e-12 * abs(c) or d1 * d2 <= 0:
            out.append("n/a")
        else:
            out.append(f"{np.log2(d1 / d2):.2f}")
    return out


def measure(loading, steps, size, pole, keys):
    axis = 0 if loading == "1:1:1" else 2
    t0 = time.perf_counter()
    outcome, problem = simulate(scene(loading, steps, size, pole, keys))
    wall = time.perf_counter() - t0
    recs = outcome.records[1:]
    raw = np.array([r.force[axis] for r in recs])
    est = (
        raw if recs[-1].force_estimate is None else np.array([r.force_estimate[axis] for r in recs])
    )
    runs = [outcome] + ([outcome.companion] if outcome.companion else [])
    its = sum(r.newton_iterations for o in runs for r in o.records)  # both Richardson runs
    return {"F": est, "raw": raw, "its": its, "wall": wall, "done": outcome.completed,
            "cutbacks": sum(r.cutbacks for r in outcome.records),
            "timings": dict(problem.timings)}  # fmt: skip


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("size", type=float, nargs="?", default=0.08)
    ap.add_argument("pole", type=float, nargs="?", default=0.02)
    ap.add_argument("loadings", nargs="*", help=" or ".join(LOADINGS))
    ap.add_argument("--only", nargs="+", choices=list(METHODS), help="these methods only")
    args = ap.parse_args()
    size, pole = args.size, args.pole
    loadings = args.loadings or list(LOADINGS)
    if set(loadings) - set(LOADINGS):
        ap.error(f"loadings are {' and '.join(LOADINGS)}, got {' '.join(loadings)}")
    methods = args.only or list(METHODS)
    date = datetime.date.today().isoformat()
    cmd = "python benchmarks/step_accuracy.py " + " ".join(sys.argv[1:])
    lines = [
        f"\n## mesh {size} mm, pole {pole} mm ({date}, {platform.node()} "
        f"{platform.machine()}, 1 MPI process: `{cmd}`)\n",
    ]
    for warm in ({}, {"constitutive": {"return_map": "midpoint"}}):  # compile
        simulate(scene("uniaxial", 2, size, pole, warm))

    def emit(text):  # the section goes into RESULTS whole, at the end
        lines.append(text)
        print(text, end="", flush=True)

    emit(lines.pop())
    for loading in loadings:
        ref_runs = [measure(loading, n, size, pole, {}) for n in REFERENCE]
        f1, f2, f4 = (r["F"] for r in ref_runs)
        order = observed_orders(f1, f2, f4)
        reference = 2 * f4 - f2
        emit(
            f"\n{loading}: reference (2 F160 - F80) = "
            + " / ".join(f"{v:.3f}" for v in reference)
            + " N at strain "
            + " / ".join(str(c) for c in CHECK)
            + "; observed order from 40/80/160 steps: "
            + " / ".join(order)
            + f"; those three runs: {sum(r['wall'] for r in ref_runs):.0f} s\n\n"
        )
        emit(
            "| method | error at " + " / ".join(str(c) for c in CHECK)
            + " | Newton its | cutbacks | wall s | assembly s (J + F) | solve s |\n"
            "|---|---|---|---|---|---|---|\n"
        )  # fmt: skip
        runs = [(f"plain {n}", r) for n, r in zip(REFERENCE, ref_runs, strict=True)]
        runs += [(name, None) for name in methods]
        midpoint = {}
        for name, r in runs:
            if r is None:
                steps, keys = METHODS[name]
                r = measure(loading, steps, size, pole, keys)
            if name.startswith("midpoint"):
                midpoint[METHODS[name][0]] = r["F"]
            err = 100 * (r["F"] - reference) / reference
            t = r["timings"]
            assembly = t["jacobian"] + t["residual"]
            emit(
                f"| {name} | " + " / ".join(f"{e:+.2f} %" for e in err)
                + f" | {r['its']} | {r['cutbacks']} | {r['wall']:.1f} | {assembly:.1f} |"
                f" {t['snes'] - assembly:.1f} |\n"
            )  # fmt: skip
        if all(n in midpoint for n in (10, 20, 40)):
            m1, m2, m4 = (midpoint[n] for n in (10, 20, 40))
            emit(
                "\nmidpoint: observed order from 10/20/40 steps "
                + " / ".join(observed_orders(m1, m2, m4))
                + "\n"
            )
    atomic_append_text(RESULTS, "".join(lines))


if __name__ == "__main__":
    main()
