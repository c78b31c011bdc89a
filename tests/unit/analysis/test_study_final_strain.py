"""The study's final strains cover the fitted range of every run (sphere_triax.study),
against the model's impingement strain from the independent implementation
(independent_model.py, no package code)."""

import functools

import pytest

import independent_model as ref
from sphere_triax.study import LOADINGS, MATERIALS, MAX_FINAL_STRAIN, PRESETS, final_strain

R0, YOUNG = 0.5, 1.0e4


@functools.cache
def impingement_strain(rates, H, nu):
    """First impingement on the proportional path, by bisection to 1e-13 (independent)."""
    kappa = YOUNG / (3.0 * (1.0 - 2.0 * nu))
    s = ref.impingement_strain(rates, (1, 1, 1), R0, H, kappa, s_hi=MAX_FINAL_STRAIN)
    assert s is not None, (rates, H, nu)  # every Table 1 loading impinges below 0.3
    return s


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_run_reaches_one_step_past_the_model_limit(preset):
    # The fit uses every step before the model's impingement at the fitted H.  Fitted H lie in
    # 1.69-1.79 sy (benchmarks/results/table1_presets.md; the paper's 1.75-1.84 sy) and the
    # impingement strain grows with H, so a run must end beyond the limit at 2.0 sy -- else its
    # last steps before the limit are missing from the fit (1:0.5:0.5 stopped at 0.24 against a
    # limit of 0.27-0.28) -- and by one reported step, not more (the runs cost time).
    step = PRESETS[preset].strain_step
    for sy, nu in MATERIALS:
        for rates in LOADINGS:
            end = final_strain(rates, sy, nu, step)
            limit = impingement_strain(rates, 2.0 * sy, nu)
            assert limit < end <= MAX_FINAL_STRAIN + 1e-12, (preset, sy, nu, rates, end, limit)
            # the study finds the limit on a 0.001 grid, then goes to the next step past it
            assert end <= limit + step + 0.001 + 1e-12, (preset, sy, nu, rates, end, limit)


def test_uniaxial_scenes_hook():
    from sphere_triax.study import study_scenes, uniaxial_scenes

    uni = uniaxial_scenes("ci")
    assert len(uni) == len(MATERIALS)
    assert not set(uni) & set(study_scenes("ci"))  # merging never replaces a triaxial run
    for scene in uni.values():
        assert scene.loading.walls == ("z",) and scene.loading.rates == (0.0, 0.0, 1.0)
        assert scene.loading.final_strain == pytest.approx(MAX_FINAL_STRAIN)
        assert scene.loading.steps * PRESETS["ci"].strain_step == pytest.approx(MAX_FINAL_STRAIN)
        assert scene.mesh.size == PRESETS["ci"].mesh_size


def test_presets_add_the_uniaxial_runs():
    from sphere_triax.study import PRESETS, preset_scenes, study_scenes

    for name in PRESETS:
        scenes = preset_scenes(name)
        uni = {k: s for k, s in scenes.items() if s.loading.walls == ("z",)}
        assert len(scenes) == 20 and len(uni) == 4, name
        assert set(scenes) - set(uni) == set(study_scenes(name))
        assert {s.loading.final_strain for s in uni.values()} == {0.3}


def test_symmetric_preset_meshes_only_the_confined_runs_symmetrically():
    """The paper preset puts its three-wall runs on the rotation-symmetric octant (equal
    walls of equal rate) and keeps the free mesh for the one-wall uniaxial runs; a preset
    without the flag meshes nothing symmetrically."""
    from sphere_triax.study import preset_scenes

    for name, expected in (("paper", True), ("ci", False)):
        for key, scene in preset_scenes(name).items():
            confined = scene.loading.walls == ("x", "y", "z")
            assert scene.mesh.symmetric == (expected and confined), (name, key)
