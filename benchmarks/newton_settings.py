"""Newton settings against iteration counts.

Two plastic scenes (sy 100, nu 0.3), each run once per setting through the command line
with ``-p`` PETSc options on top of the defaults:

- uniaxial, 0.15 mm, two sub-steps of 0.005 per reported step to strain 0.05 (the scene of
  tests/integration/test_restart.py: at its first yield the l2 line search stalls,
  benchmarks/results/newton.md);
- 1:1:1, 0.1 mm with 0.025 mm at the poles, 8 steps to strain 0.04 (first yield, contact
  growth and the first coalescence: where the iterations go).

Appends a dated section to benchmarks/results/newton.md (which holds other sections too):
total and per-step Newton iterations, wall time and the last force against the default
run's (so a setting that converges to a different answer shows).

    .venv/bin/python benchmarks/newton_settings.py
"""

from __future__ import annotations

import csv
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sphere_triax.files import atomic_append_text

HERE = Path(__file__).resolve().parent
SCENES = {
    "uniaxial": """
[material]
yield_stress = 100.0
[loading]
rates = [0.0, 0.0, 1.0]
walls = ["z"]
final_strain = 0.05
steps = 5
[mesh]
size = 0.15
degree = 2
patch_refinement = true
[newton]
force_rtol = 0.0
tangent = "exact"
[stepping]
stiffening_limit = 0.0
max_strain_increment = 0.005
""",
    "1:1:1": """
[material]
yield_stress = 100.0
[loading]
rates = [1.0, 1.0, 1.0]
final_strain = 0.04
steps = 8
[mesh]
size = 0.1
pole_size = 0.025
degree = 2
patch_refinement = true
[newton]
force_rtol = 0.0
tangent = "exact"
[stepping]
max_strain_increment = 0.01
stiffening_limit = 1.25
""",
}
SETTINGS = {
    "defaults (l2, minlambda 1e-3)": [],
    "l2, minlambda 1e-12 (PETSc default)": ["snes_linesearch_minlambda=1e-12"],
    "bt": ["snes_linesearch_type=bt"],
    "cp": ["snes_linesearch_type=cp"],
    "basic (full steps)": ["snes_linesearch_type=basic"],
    "l2, 3 line-search its": ["snes_linesearch_max_it=3"],
    "newtontr": ["snes_type=newtontr"],
    "atol 1e-4 N": ["snes_atol=1e-4"],
    "atol 1e-2 N": ["snes_atol=1e-2"],
}


def run(scene_file: Path, out: Path, options: list[str]) -> dict:
    cli = [sys.executable, "-m", "sphere_triax.cli", "run", str(scene_file), "--out", str(out)]
    cli += ["-q"] + [a for o in options for a in ("-p", o)]
    t0 = time.perf_counter()
    proc = subprocess.run(cli, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    rows = list(csv.DictReader((out / "curves.csv").open())) if proc.returncode == 0 else []
    its = [int(r["newton_its"]) for r in rows[1:]]
    force = max(float(rows[-1][f"F_{a}"]) for a in "xyz") if rows else float("nan")
    return {"ok": proc.returncode == 0, "its": its, "wall": wall, "force": force}


def main() -> None:
    results = HERE / "results" / "newton.md"
    lines = [
        "" if results.exists() else "# Newton settings and iteration counts\n",
        f"\n## Settings compared, {time.strftime('%Y-%m-%d')}\n\n",
        f"Machine: {platform.machine()} {platform.node()}, {os.cpu_count()} cores. Command: "
        "`.venv/bin/python benchmarks/newton_settings.py` (one process per run; wall times "
        "only indicative on a shared machine, iteration counts exact).\n\n",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in SCENES.items():
            scene_file = Path(tmp) / f"{name.replace(':', '-')}.toml"
            scene_file.write_text(text)
            lines += [
                f"### {name}\n\n",
                "| setting | Newton its | per reported step | wall s | last force / default |\n",
                "|---|---|---|---|---|\n",
            ]
            reference = None
            for k, (label, options) in enumerate(SETTINGS.items()):
                r = run(scene_file, Path(tmp) / f"{scene_file.stem}_{k}", options)
                reference = reference or r["force"]
                ratio = f"{r['force'] / reference:.6f}" if r["ok"] else "failed"
                lines.append(
                    f"| {label} | {sum(r['its'])} | {' '.join(map(str, r['its']))} | "
                    f"{r['wall']:.1f} | {ratio} |\n"
                )
                print(lines[-1], end="", flush=True)
            lines.append("\n")
    atomic_append_text(results, "".join(lines))  # the file holds other sections too


if __name__ == "__main__":
    main()
