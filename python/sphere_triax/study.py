"""The Table 1 matrix: 4 materials x a set of proportional triaxial loadings, at a preset.

The paper does not list the loadings it fitted over; we use proportional triaxial
loadings with the fastest wall along x (documented in the README and in table1.md):

    1:1:1, 1:1:0.5, 1:0.5:0.5, 1:1:0.25

and, not fitted, the paper's unconfined uniaxial loading (the z wall pair alone, to strain
0.3) for the RMS comparison (rms_definitions: "with uniaxial"; analysis.fits keeps the
one-wall-pair runs out of the fit). The triaxial runs go to one reported step past the
strain at which the truncated-sphere model (at
H = 1.8 sy, close to every fitted H) reaches contact impingement: the fit uses no point
beyond it, and deep in stage 4 the FE solve gets slow (sy = 200, nu = 0.4, 1:1:1 at 0.08 mm
crawled for > 20 min past strain 0.2). ``MAX_FINAL_STRAIN`` only bounds the search: every
Table 1 loading impinges below it (1:0.5:0.5, the latest, at 0.27-0.28), so every run covers
its whole fitted range. The runs are the jobs of a batch (batch.py, from
``sphere-triax study PRESET``): a study folder holds one run folder per (material, loading)
and ``manifest.json``; under ``mpirun -n N`` the runs go N / ranks_per_job at a time; a run
whose ``run.json`` says ``completed`` for the same scene is not run again, and one that was
killed or interrupted continues from its checkpoint, so a crashed or interrupted study is
resumed by running the same command.

Presets trade accuracy for time (see benchmarks/results/):

- ``ci``: 0.12 mm elements, strain steps of 0.02 with Richardson from 0.04 (minutes on 2
  cores; the regression test)
- ``reference``: 0.08 mm elements, strain steps of 0.005
- ``paper``: 0.08 mm elements (pole 0.02 mm, the symmetric octant for the confined runs),
  plain strain steps of 0.0025, Newton to force_rtol 1e-4 on the symmetric tangent (the
  reported Table 1; 14 min on 2 idle cores, benchmarks/results/table1_presets.md)
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphere_triax.analysis.truncated_sphere import bulk_modulus, wall_response
from sphere_triax.run_folder import recorded_scene
from sphere_triax.scene import Scene, scene_from_dict

MATERIALS = ((100.0, 0.3), (100.0, 0.4), (200.0, 0.3), (200.0, 0.4))  # (sy MPa, nu)
LOADINGS = ((1.0, 1.0, 1.0), (1.0, 1.0, 0.5), (1.0, 0.5, 0.5), (1.0, 1.0, 0.25))
#: Upper bound of the final strain; above the latest impingement of the loadings (1:0.5:0.5:
#: 0.2676-0.2777 for H = 1.6-2.0 sy), so that no run stops inside its fitted range.
MAX_FINAL_STRAIN = 0.30


#: H / sy at which final_strain places the model's impingement: the top of the fitted range
#: (1.69-1.85 sy here, 1.75-1.84 in the paper), since the impingement strain grows with H.
LIMIT_HARDNESS_RATIO = 2.0


def final_strain(rates, yield_stress, poisson, step, radius=0.5, young=1.0e4) -> float:
    """One reported step past the model's impingement strain at H = LIMIT_HARDNESS_RATIO sy
    (at most MAX_FINAL_STRAIN), so that no fitted H has steps before its limit missing."""
    strain = np.arange(1, round(MAX_FINAL_STRAIN / 0.001) + 1) * 0.001
    d = np.outer(strain, np.asarray(rates) / max(rates)) * radius
    sol = wall_response(
        d,
        [True] * 3,
        radius,
        LIMIT_HARDNESS_RATIO * yield_stress,
        float(bulk_modulus(young, poisson)),
    )
    invalid = np.flatnonzero(~np.asarray(sol.valid))
    limit = strain[invalid[0]] if invalid.size else MAX_FINAL_STRAIN
    return min(MAX_FINAL_STRAIN, step * (np.floor(limit / step + 1e-9) + 1))


@dataclass(frozen=True)
class Preset:
    mesh_size: float
    strain_step: float  # reported increment, also the largest sub-step
    richardson: bool = False  # stepping.richardson: the fit uses the extrapolated forces
    field_interval: int = 0
    uniaxial: bool = False  # also the unconfined uniaxial runs (not fitted; RMS comparison)
    pole_size: float | None = None  # mesh.pole_size; None: mesh_size (no pole refinement)
    # mesh.symmetric for the confined runs: the octant that the rotation x -> y -> z maps
    # onto itself, so equal-rate walls carry equal forces (the uniaxial runs, one wall pair,
    # keep the free mesh: there the symmetric mesh only adds two refined poles)
    symmetric: bool = False
    force_rtol: float = 0.0  # newton.force_rtol
    tangent: str = "exact"  # newton.tangent

    def mesh(self, confined: bool = True) -> dict:
        return {
            "size": self.mesh_size,
            "pole_size": self.pole_size or self.mesh_size,
            "symmetric": self.symmetric and confined,
            # the meshes the presets were measured on (the front): without the patch zone
            "patch_refinement": False,
        }

    def newton(self) -> dict:
        return {"force_rtol": self.force_rtol, "tangent": self.tangent}

    def stepping(self) -> dict:
        return {
            "max_strain_increment": self.strain_step,
            "richardson": self.richardson,
            # the step sequences the presets were measured with (table1_presets.md): the
            # paper preset's runs stay within 4.1-4.7 x their median cost per 0.01 without
            # the control, and with it take 3 % more Newton iterations for H 0.1 % higher
            "stiffening_limit": 0.0,
        }

    def sections(self, confined: bool = True) -> dict:
        """The scene sections a preset sets (besides the material and the loading)."""
        return {
            "mesh": self.mesh(confined),
            "newton": self.newton(),
            "stepping": self.stepping(),
            "output": {"field_interval": self.field_interval},
        }


PRESETS = {
    "ci": Preset(mesh_size=0.12, strain_step=0.02, richardson=True, uniaxial=True),
    # 0.08 mm, steps of 0.005: max error 2.54 / 1.98 % (uniaxial / 1:1:1; 1:1:1 against the
    # wall-averaged reference) in 9.6 / 13.0 s, against 4.44 / 3.55 % in 7.9 / 11.7 s at
    # steps of 0.01 (benchmarks/results/front, timed on an idle machine: points
    # study_reference, this preset's own settings, and old_preset_reference; the front
    # checks every 0.05, so it measures the sub-step). The step is also the preset's
    # reported increment: the runs report every 0.005 and end one such step past the
    # model's impingement.
    "reference": Preset(mesh_size=0.08, strain_step=0.005, uniaxial=True),
    # 0.08 mm (pole 0.02 mm), plain steps of 0.0025, the confined runs on the symmetric mesh:
    # max error 0.78 / 0.87 % (uniaxial on the free mesh / 1:1:1, against
    # the wall-averaged reference) in 22 / 42 s on the front (points study_paper and
    # study_paper_sym, with this preset's Newton settings; 31 / 56 s without them:
    # h0.08_pole0.02_de0.0025 and h0.08_pole0.02_sym_de0.0025), the cheapest 1:1:1 point
    # within 1 %; within it by cancellation: the symmetric mesh's own error is about +2 % at
    # strain 0.1 (its midpoint points), the plain steps' first-order error takes it back.
    # Other points measured: 0.1 mm (pole 0.025 mm) at the same steps, free mesh: 1.26 /
    # 1.71 % in 18.5 / 57.6 s (h0.1_pole0.025_de0.0025); 0.05 mm at steps of 0.01 with
    # Richardson: 0.76 / 1.37 % in 89 / 119 s (preset_paper).
    "paper": Preset(
        mesh_size=0.08,
        pole_size=0.02,
        strain_step=0.0025,
        uniaxial=True,
        symmetric=True,
        # Newton to 1e-4 of the wall force: -11 % of the study's run time, H moved by
        # < 0.005 % (benchmarks/results/table1_presets.md)
        force_rtol=1e-4,
        # Newton on the tangent's symmetric part, factorised as LDL^T: 373 against 372
        # iterations, the same forces to the 0.01 % printed, -11 % wall time (1:1:1 to 0.2,
        # benchmarks/results/newton_budget.md)
        tangent="symmetric",
    ),
}


def loading_name(rates) -> str:
    return ":".join(f"{r:g}" for r in rates)


def run_name(yield_stress: float, poisson: float, rates) -> str:
    return f"sy{yield_stress:g}_nu{poisson:g}_{loading_name(rates).replace(':', '-')}"


def study_scenes(preset: str, materials=None, loadings=None) -> dict[str, Scene]:
    """Scenes of the matrix, keyed by run folder name (default: MATERIALS x LOADINGS)."""
    p = PRESETS[preset]
    out = {}
    for sy, nu in MATERIALS if materials is None else materials:
        for rates in LOADINGS if loadings is None else loadings:
            end = final_strain(rates, sy, nu, p.strain_step)
            steps = round(end / p.strain_step)
            out[run_name(sy, nu, rates)] = scene_from_dict(
                {
                    "material": {"yield_stress": sy, "poisson": nu},
                    "loading": {"rates": list(rates), "final_strain": end, "steps": steps},
                    **p.sections(),
                }
            )
    return out


#: The paper's unconfined uniaxial loading (Fig. 2a): the z wall pair alone, at rate 1. Not in
#: LOADINGS (not fitted: Table 1 fits the confined loadings); :func:`preset_scenes` adds it to
#: the presets' studies for the RMS comparison (Table 1's RMS with or without it).
UNIAXIAL_RATES = (0.0, 0.0, 1.0)
UNIAXIAL_WALLS = ("z",)


def uniaxial_scenes(
    preset: str, materials=MATERIALS, final_strain: float = MAX_FINAL_STRAIN
) -> dict[str, Scene]:
    """Uniaxial scenes at a preset, keyed by run folder name (``..._0-0-1_uniaxial``).

    One wall pair has no impingement in the model, so the whole run is in the fitted range;
    it ends at ``final_strain`` (default the triaxial runs' bound). Merge with
    :func:`study_scenes` to include them: ``{**study_scenes(p), **uniaxial_scenes(p)}``.
    """
    p = PRESETS[preset]
    steps = round(final_strain / p.strain_step)
    return {
        run_name(sy, nu, UNIAXIAL_RATES) + "_uniaxial": scene_from_dict(
            {
                "material": {"yield_stress": sy, "poisson": nu},
                "loading": {
                    "rates": list(UNIAXIAL_RATES),
                    "walls": list(UNIAXIAL_WALLS),
                    "final_strain": steps * p.strain_step,
                    "steps": steps,
                },
                **p.sections(confined=False),
            }
        )
        for sy, nu in materials
    }


def preset_scenes(preset: str) -> dict[str, Scene]:
    """Every run of ``sphere-triax study PRESET``: the matrix, and the uniaxial runs when the
    preset has them (4 + 16 runs for ci, reference and paper)."""
    scenes = study_scenes(preset)
    if PRESETS[preset].uniaxial:
        scenes.update(uniaxial_scenes(preset))
    return scenes


def is_done(run_dir: Path, scene: Scene) -> bool:
    """A completed run of the same scene (resume after a crash runs only what is missing)."""
    try:
        status = json.loads((run_dir / "run.json").read_text())["status"]
        return status == "completed" and recorded_scene(run_dir) == scene
    except (OSError, ValueError, KeyError):
        return False
