"""The study presets: spec files shipped in the package (presets/ci.toml, reference.toml,
paper.toml), each the Table 1 matrix of 4 materials x 4 proportional triaxial loadings

    1:1:1, 1:1:0.5, 1:0.5:0.5, 1:1:0.25

(the paper does not list the loadings it fitted over; the fastest wall is along x) and the
paper's unconfined uniaxial loading (the z wall pair alone, to strain 0.3; not fitted: the
RMS comparison of rms_definitions), at one setting of the numerics. Each triaxial run goes
to one reported step past the strain at which the truncated-sphere model (at H = 2 sy)
reaches contact impingement: the fit uses no point beyond it. The numbers are written into
the files by benchmarks/preset_specs.py, which says how they are chosen.

``sphere-triax study PRESET`` (or a copy of a preset file, or any spec without [loadings])
runs them as batch jobs (batch.py: one folder per run and DIR/manifest.json; under
``mpirun -n N`` the runs go N / ranks_per_job at a time; a completed run of the same scene is
not run again and an interrupted one continues from its checkpoint), then fits Table 1.
"""

from __future__ import annotations

from pathlib import Path

from sphere_triax.runs.spec import Spec, load_spec

PRESETS_DIR = Path(__file__).resolve().parent / "presets"
PRESETS = ("ci", "reference", "paper")


def preset_path(name: str) -> Path:
    """The spec file of a preset (a KeyError for another name)."""
    if name not in PRESETS:
        raise KeyError(name)
    return PRESETS_DIR / f"{name}.toml"


def load_preset(name: str) -> Spec:
    """The runs of ``sphere-triax study NAME``: 20 for each preset (16 triaxial, 4 uniaxial)."""
    return load_spec(preset_path(name), what="preset")
