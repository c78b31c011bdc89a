"""The Table 1 matrix: 4 materials x a set of proportional triaxial loadings, at a preset.

The paper does not list the loadings it fitted over; we use proportional triaxial
loadings with the fastest wall along x (documented in the README and in table1.md):

    1:1:1, 1:1:0.5, 1:0.5:0.5, 1:1:0.25

each run to a strain beyond the model's contact impingement (the fit stops there). A study
folder holds one run folder per (material, loading); a run whose ``run.json`` says
``completed`` for the same scene is not run again, so a crashed or interrupted study is
resumed by running the same command.

Presets trade accuracy for time (see benchmarks/results/):

- ``ci``: 0.12 mm elements, strain steps of 0.02 (minutes on 2 cores; the regression test)
- ``paper``: 0.05 mm elements, strain steps of 0.01 (the reported Table 1)
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from sphere_triax.scene import Scene, load_scene, scene_from_dict

MATERIALS = ((100.0, 0.3), (100.0, 0.4), (200.0, 0.3), (200.0, 0.4))  # (sy MPa, nu)
LOADINGS = ((1.0, 1.0, 1.0), (1.0, 1.0, 0.5), (1.0, 0.5, 0.5), (1.0, 1.0, 0.25))
FINAL_STRAIN = 0.22


@dataclass(frozen=True)
class Preset:
    mesh_size: float
    strain_step: float  # reported increment, also the largest sub-step
    field_interval: int = 0


PRESETS = {
    "ci": Preset(mesh_size=0.12, strain_step=0.02),
    "medium": Preset(mesh_size=0.08, strain_step=0.01),
    "paper": Preset(mesh_size=0.05, strain_step=0.01),
}


def loading_name(rates) -> str:
    return ":".join(f"{r:g}" for r in rates)


def run_name(yield_stress: float, poisson: float, rates) -> str:
    return f"sy{yield_stress:g}_nu{poisson:g}_{loading_name(rates).replace(':', '-')}"


def study_scenes(preset: str, materials=MATERIALS, loadings=LOADINGS) -> dict[str, Scene]:
    """Scenes of the matrix, keyed by run folder name."""
    p = PRESETS[preset]
    steps = round(FINAL_STRAIN / p.strain_step)
    out = {}
    for sy, nu in materials:
        for rates in loadings:
            out[run_name(sy, nu, rates)] = scene_from_dict(
                {
                    "material": {"yield_stress": sy, "poisson": nu},
                    "loading": {"rates": list(rates), "final_strain": FINAL_STRAIN, "steps": steps},
                    "mesh": {"size": p.mesh_size},
                    "solver": {"max_strain_increment": p.strain_step},
                    "output": {"field_interval": p.field_interval},
                }
            )
    return out


def is_done(run_dir: Path, scene: Scene) -> bool:
    """A completed run of the same scene (resume after a crash runs only what is missing)."""
    try:
        status = json.loads((run_dir / "run.json").read_text())["status"]
        return status == "completed" and load_scene(run_dir / "scene.toml") == scene
    except (OSError, ValueError, KeyError):
        return False
