"""Write the study presets (python/sphere_triax/presets/{ci,reference,paper}.toml): the Table
1 matrix, 4 materials x 4 proportional triaxial loadings plus the unconfined uniaxial loading,
at each preset's numerics, with every run's final strain as a number from the
truncated-sphere model.

    .venv/bin/python benchmarks/preset_specs.py            # rewrite the three files
    .venv/bin/python benchmarks/preset_specs.py --check    # exit 1 if one is stale

Final strain of a triaxial run: one reported step past the strain at which the model (at
H = 2 sy, above every fitted H: 1.69-1.85 sy here, 1.75-1.84 in the paper) reaches contact
impingement, so that the fit has every step before its limit, and no more (deep in stage 4
the FE solve gets slow); at most 0.30, above the latest impingement of the loadings
(1:0.5:0.5 at 0.27-0.28). The uniaxial runs (one wall pair: no impingement in the model) go
to 0.30. Units: mm, N, MPa, s.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from sphere_triax.analysis.truncated_sphere import bulk_modulus, wall_response
from sphere_triax.scene import toml_value

PRESETS_DIR = Path(__file__).resolve().parents[1] / "python" / "sphere_triax" / "presets"
MATERIALS = ((100.0, 0.3), (100.0, 0.4), (200.0, 0.3), (200.0, 0.4))  # (sy MPa, nu)
LOADINGS = ((1.0, 1.0, 1.0), (1.0, 1.0, 0.5), (1.0, 0.5, 0.5), (1.0, 1.0, 0.25))
UNIAXIAL = (0.0, 0.0, 1.0)
MAX_FINAL_STRAIN = 0.30
LIMIT_HARDNESS_RATIO = 2.0

#: Each preset: what it is for, its numerics (the scene sections every run shares) and
#: the mesh of its confined runs. The measured errors and times are in
#: benchmarks/results/front/front.md and table1_presets.md (docs/decisions/presets.md).
PRESETS = {
    "ci": {
        "about": (
            "0.12 mm elements, strain steps of 0.02 with Richardson extrapolation from 0.04:\n"
            "minutes on 2 cores; the regression test's preset."
        ),
        "mesh": {"size": 0.12, "pole_size": 0.12, "symmetric": False},
        "newton": {"force_rtol": 0.0, "tangent": "exact"},
        "stepping": {"max_strain_increment": 0.02, "richardson": True},
        "symmetric_confined": False,
    },
    "reference": {
        "about": (
            "0.08 mm elements, plain strain steps of 0.005: max error 2.54 / 1.98 % (uniaxial /\n"
            "1:1:1, front point study_reference) in 9.6 / 13.0 s per run."
        ),
        "mesh": {"size": 0.08, "pole_size": 0.08, "symmetric": False},
        "newton": {"force_rtol": 0.0, "tangent": "exact"},
        "stepping": {"max_strain_increment": 0.005, "richardson": False},
        "symmetric_confined": False,
    },
    "paper": {
        "about": (
            "0.08 mm elements (pole 0.02 mm), the confined runs on the rotation-symmetric octant,\n"
            "plain strain steps of 0.0025, Newton to 1e-4 of the wall force on the symmetric\n"
            "tangent: max error 0.78 / 0.87 % (uniaxial / 1:1:1, front points study_paper and\n"
            "study_paper_sym) in 22 / 42 s per run; the reported Table 1 (make paper)."
        ),
        "mesh": {"size": 0.08, "pole_size": 0.02, "symmetric": True},
        "newton": {"force_rtol": 1e-4, "tangent": "symmetric"},
        "stepping": {"max_strain_increment": 0.0025, "richardson": False},
        "symmetric_confined": True,
    },
}


def final_strain(rates, yield_stress, poisson, step, radius=0.5, young=1.0e4) -> float:
    """One reported step past the model's impingement strain at H = LIMIT_HARDNESS_RATIO sy
    (found on a 0.001 grid), at most MAX_FINAL_STRAIN."""
    strain = np.arange(1, round(MAX_FINAL_STRAIN / 0.001) + 1) * 0.001
    d = np.outer(strain, np.asarray(rates) / max(rates)) * radius
    kappa = float(bulk_modulus(young, poisson))
    sol = wall_response(d, [True] * 3, radius, LIMIT_HARDNESS_RATIO * yield_stress, kappa)
    invalid = np.flatnonzero(~np.asarray(sol.valid))
    limit = strain[invalid[0]] if invalid.size else MAX_FINAL_STRAIN
    return float(min(MAX_FINAL_STRAIN, step * (np.floor(limit / step + 1e-9) + 1)))


def _label(rates) -> str:
    return "-".join(f"{r:g}" for r in rates)


def _table(values: dict) -> str:
    return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in values.items()) + "}"


def preset_text(name: str) -> str:
    p = PRESETS[name]
    step = p["stepping"]["max_strain_increment"]
    lines = [f"# The {name} preset of `sphere-triax study`: the Table 1 matrix (4 materials x 4"]
    lines += ["# proportional triaxial loadings) and the unconfined uniaxial loading, 20 runs."]
    lines += ["# " + line for line in p["about"].splitlines()]
    lines += [
        "# Written by benchmarks/preset_specs.py (the final strains from the truncated-sphere",
        "# model); copy it as the start of a study of your own: `sphere-triax study FILE`.",
        "",
        "[base]",
        f"mesh = {_table({**p['mesh'], 'patch_refinement': False})}",
        f"newton = {_table(p['newton'])}",
        f"stepping = {_table({**p['stepping'], 'stiffening_limit': 0.0})}",
        "output = {field_interval = 0}",
    ]
    runs = []
    for sy, nu in MATERIALS:
        for rates in LOADINGS:
            end = final_strain(rates, sy, nu, step)
            loading = {"rates": list(rates), "final_strain": end, "steps": round(end / step)}
            runs.append((f"sy{sy:g}_nu{nu:g}_{_label(rates)}", sy, nu, loading, None))
    steps = round(MAX_FINAL_STRAIN / step)
    for sy, nu in MATERIALS:
        loading = {"rates": list(UNIAXIAL), "walls": ["z"], "final_strain": steps * step}
        loading["steps"] = steps
        mesh = {"symmetric": False} if p["symmetric_confined"] else None
        runs.append((f"sy{sy:g}_nu{nu:g}_{_label(UNIAXIAL)}_uniaxial", sy, nu, loading, mesh))
    for run, sy, nu, loading, mesh in runs:
        lines += ["", "[[point]]", f'name = "{run}"']
        lines += [f"material = {_table({'yield_stress': sy, 'poisson': nu})}"]
        lines += [f"loading = {_table(loading)}"]
        if mesh:
            lines += [f"mesh = {_table(mesh)}"]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if a file is stale")
    args = parser.parse_args(argv)
    stale = []
    for name in PRESETS:
        path = PRESETS_DIR / f"{name}.toml"
        text = preset_text(name)
        if args.check:
            if not path.is_file() or path.read_text() != text:
                stale.append(str(path))
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            print(f"wrote {path}")
    if stale:
        print(f"stale: {', '.join(stale)}: run benchmarks/preset_specs.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
