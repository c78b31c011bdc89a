"""Do the default meshes resolve the contact?

1:1:1, sy 100 MPa, nu 0.3, to strain 0.15 reported every 0.01, load step 0.005, at mesh sizes
0.1, 0.08, 0.06, 0.05 mm with the default refinement (size_field.size_zones: the pole zone,
pole_size = size / 4 within 0.75 size of each pole, back to size at 3 size; and the patch
zone, max(size / 2, R0 / 10) out to the contact radius at strain 0.15, 0.26 mm, back to
size 1.5 size further), and a finer reference at 0.04 mm. Reports:

- the spread of the three walls, max_i |F_i - mean F| / mean F, at every strain >= 0.01
  (target: <= 1 % for every size <= 0.1);
- the forces at strains 0.01 and 0.02 against the 0.04 mm run (target: within 2 %);
- the penalty's share of the force: the same scene at 0.08 mm with penalty_factor 100
  (default), 1000 and 10000, each force against the default's (target: the default's
  penalty error below 0.3 %). A stiffer penalty lowers the penetration error but locks the
  P2 facets (x100: +2.9 % on hard case 07's 0.12 mm mesh, tests/regression/test_hard_cases.py;
  +1.7 to +3.4 % at 0.08 mm, benchmarks/results/contact_defaults.md), so the change from 100
  to 1000 bounds the default's penalty error and the 10000 column shows the locking.

    .venv/bin/python benchmarks/contact_defaults.py [--out benchmarks/results/contact_defaults.md]

One process per run; forces are exact and repeatable, the wall times indicative.
Units: mm, N, MPa, s.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from sphere_triax import compat  # noqa: F401  (dolfinx_solver before petsc4py)
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate

SIZES = (0.1, 0.08, 0.06, 0.05)
REFERENCE = 0.04
PENALTIES = (100.0, 1000.0, 10000.0)


def scene(size: float, penalty: float = 100.0):
    return scene_from_dict(
        {
            "material": {"young": 1.0e4, "poisson": 0.3, "yield_stress": 100.0},
            "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": 0.15, "steps": 15},
            # the numerics these results were measured with, named (the defaults change)
            "mesh": {"size": size, "degree": 2, "patch_refinement": True},
            "contact": {"penalty_factor": penalty},
            "newton": {"force_rtol": 0.0, "tangent": "exact"},
            # halving, as the recorded results (the penalty x10 / x100 runs cut back)
            "stepping": {
                "max_strain_increment": 0.005,
                "cutback_factor": 0.5,
                "stiffening_limit": 0.0,
            },
            "output": {"field_interval": 0},
        }
    )


def run(size: float, penalty: float = 100.0) -> dict:
    sc = scene(size, penalty)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        outcome, problem = simulate(sc, Path(tmp) / "run")
        wall = time.perf_counter() - t0
    recs = outcome.records
    return {
        "size": size,
        "pole": sc.mesh.resolved_pole_size(),
        "penalty": penalty,
        "strain": np.array([max(r.displacement) / sc.particle.radius for r in recs]),
        "F": np.array([r.force for r in recs]),
        "its": sum(r.newton_iterations for r in recs),
        "wall": wall,
        "dofs": problem.num_dofs(),
        "completed": outcome.completed,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    rows = {s: run(s) for s in (*SIZES, REFERENCE)}
    ref = rows[REFERENCE]
    lines = [
        f"\n## {datetime.date.today()}, {platform.node()} ({os.cpu_count()} cores), one process, "
        f"load average {os.getloadavg()[0]:.2f} at the end",
        "",
        "Command: `.venv/bin/python benchmarks/contact_defaults.py`",
        "",
        "| mesh mm | pole mm | dofs | largest wall spread, strain >= 0.01 (at strain) "
        "| F(0.01) / ref | F(0.02) / ref | Newton its | wall s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s, r in rows.items():
        keep = r["strain"] >= 0.01 - 1e-9
        F = r["F"][keep]
        mean = F.mean(axis=1)
        spread = np.max(np.abs(F - mean[:, None]), axis=1) / mean
        k = int(np.argmax(spread))
        cells = []
        for e in (0.01, 0.02):
            i = int(np.argmin(np.abs(r["strain"] - e)))
            j = int(np.argmin(np.abs(ref["strain"] - e)))
            cells.append(f"{r['F'][i].mean() / ref['F'][j].mean():.4f}")
        lines.append(
            f"| {s:g} | {r['pole']:g} | {r['dofs']} | {100 * spread[k]:.2f} % "
            f"({r['strain'][keep][k]:.2f}) | {cells[0]} | {cells[1]} | {r['its']} "
            f"| {r['wall']:.0f} |"
        )
    pen = {k: run(0.08, k) for k in PENALTIES}
    lines += [
        "",
        "Penalty at 0.08 mm: the same run with penalty_factor 1000 and 10000 (x E / pole):",
        "",
        "| strain | F(100) N | F(1000) N | F(10000) N | F(1000) / F(100) - 1 "
        "| F(10000) / F(100) - 1 |",
        "|---|---|---|---|---|---|",
    ]
    for e in (0.02, 0.05, 0.1, 0.15):
        i = int(np.argmin(np.abs(pen[100.0]["strain"] - e)))
        f = {k: pen[k]["F"][i].mean() for k in PENALTIES}
        lines.append(
            f"| {e:g} | {f[100.0]:.4f} | {f[1000.0]:.4f} | {f[10000.0]:.4f} "
            f"| {100 * (f[1000.0] / f[100.0] - 1):+.3f} % "
            f"| {100 * (f[10000.0] / f[100.0] - 1):+.3f} % |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out is not None:
        with open(args.out, "a") as fh:
            fh.write(text)


if __name__ == "__main__":
    main()
