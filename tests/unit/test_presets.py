"""The shipped presets (python/sphere_triax/presets/*.toml): 20 runs each, the paper's
loadings, and final strains that cover the fitted range of every run, checked against the
model's impingement strain from the independent implementation (independent_model.py, no
package code); the files are what benchmarks/preset_specs.py writes."""

import functools
import subprocess
import sys
from pathlib import Path

import pytest

import independent_model as ref
from sphere_triax.study import PRESETS, load_preset
from sphere_triax.sweep import load_sweep

R0, YOUNG, MAX_FINAL_STRAIN = 0.5, 1.0e4, 0.30
ROOT = Path(__file__).resolve().parents[2]
TRIAXIAL = {(1.0, 1.0, 1.0), (1.0, 1.0, 0.5), (1.0, 0.5, 0.5), (1.0, 1.0, 0.25)}


@functools.cache
def impingement_strain(rates, H, nu):
    """First impingement on the proportional path, by bisection to 1e-13 (independent)."""
    kappa = YOUNG / (3.0 * (1.0 - 2.0 * nu))
    s = ref.impingement_strain(rates, (1, 1, 1), R0, H, kappa, s_hi=MAX_FINAL_STRAIN)
    assert s is not None, (rates, H, nu)  # every Table 1 loading impinges below 0.3
    return s


def _covers_the_fitted_range(scene, step):
    # The fit uses every step before the model's impingement at the fitted H. Fitted H lie in
    # 1.69-1.79 sy (benchmarks/results/table1_presets.md; the paper's 1.75-1.84 sy) and the
    # impingement strain grows with H, so a run must end beyond the limit at 2.0 sy -- else
    # its last steps before the limit are missing from the fit -- and by one reported step,
    # not more (the runs cost time; the limit is found on a 0.001 grid).
    m, end = scene.material, scene.loading.final_strain
    limit = impingement_strain(scene.loading.rates, 2.0 * m.yield_stress, m.poisson)
    return limit < end <= MAX_FINAL_STRAIN + 1e-12 and end <= limit + step + 0.001 + 1e-12


@pytest.mark.parametrize("preset", PRESETS)
def test_every_preset_run_reaches_one_step_past_the_model_limit(preset):
    spec = load_preset(preset)
    assert len(spec.runs) == 20 and spec.notes == ()
    triaxial = [r for r in spec.runs if r.scene.loading.walls == ("x", "y", "z")]
    uniaxial = [r for r in spec.runs if r.scene.loading.walls == ("z",)]
    assert len(triaxial) == 16 and len(uniaxial) == 4
    materials = {(r.scene.material.yield_stress, r.scene.material.poisson) for r in spec.runs}
    assert materials == {(100.0, 0.3), (100.0, 0.4), (200.0, 0.3), (200.0, 0.4)}
    assert {r.scene.loading.rates for r in triaxial} == TRIAXIAL
    for run in triaxial:
        step = run.scene.stepping.max_strain_increment
        loading = run.scene.loading
        assert loading.steps * step == pytest.approx(loading.final_strain, rel=1e-12)
        assert _covers_the_fitted_range(run.scene, step), (preset, run.name)
    for run in uniaxial:
        assert run.scene.loading.rates == (0.0, 0.0, 1.0)
        assert run.scene.loading.final_strain == pytest.approx(MAX_FINAL_STRAIN)


def test_symmetric_preset_meshes_only_the_confined_runs_symmetrically():
    """The paper preset puts its three-wall runs on the rotation-symmetric octant (equal
    walls of equal rate) and keeps the free mesh for the one-wall uniaxial runs; the other
    presets mesh nothing symmetrically."""
    for name in PRESETS:
        for run in load_preset(name).runs:
            confined = run.scene.loading.walls == ("x", "y", "z")
            assert run.scene.mesh.symmetric == (name == "paper" and confined), (name, run.name)


def test_the_front_fit_runs_reach_one_step_past_the_model_limit():
    sweep = load_sweep(ROOT / "benchmarks" / "front.toml")
    assert {r.scene.loading.rates for r in sweep.fit_runs} == TRIAXIAL
    for run in sweep.fit_runs:
        assert _covers_the_fitted_range(run.scene, 0.01), run.name


def test_the_preset_files_are_what_the_script_writes():
    script = ROOT / "benchmarks" / "preset_specs.py"
    proc = subprocess.run([sys.executable, str(script), "--check"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
