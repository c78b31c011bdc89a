"""Scenes: defaults, round trip, and one clear line with exit status 2 for every bad scene."""

from __future__ import annotations

import subprocess
import sys

import pytest
from mpi4py import MPI

from sphere_triax.scene import (
    Scene,
    SceneError,
    load_scene,
    scene_from_dict,
    scene_to_toml,
)

ISSUE_EXAMPLE = """
[particle]
radius = 0.5            # mm
[material]
young = 10000.0         # MPa
poisson = 0.3
# yield_stress = 100.0
[loading]
rates = [1.0, 1.0, 1.0]
final_strain = 0.2
[mesh]
size = 0.05
degree = 2
"""


def test_issue_example_is_a_complete_scene(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(ISSUE_EXAMPLE)
    scene = load_scene(path)
    assert scene.loading.walls == ("x", "y", "z")
    assert not scene.plastic
    assert scene.report_times()[-1][0] == pytest.approx(0.2 * 0.5 / 1.0)
    assert scene.wall_displacements(0.05) == pytest.approx((0.05, 0.05, 0.05))


def test_load_path_reverses_the_walls():
    """path 0.1 -> 0.05 -> 0.15, increment 0.15 / 3 = 0.05: reported strains 0.05, 0.1, 0.05,
    0.1, 0.15 at path lengths 0.05 ... 0.25; the walls move by v_i / v_max R0 strain."""
    scene = scene_from_dict(
        {"loading": {"rates": [1.0, 0.5, 0.0], "walls": ["x", "y"], "path": [0.1, 0.05, 0.15],
                     "steps": 3}}
    )  # fmt: skip
    pts = scene.loading.report_points()
    assert [round(e, 12) for _, e, _ in pts] == [0.05, 0.1, 0.05, 0.1, 0.15]
    assert [round(s, 12) for s, _, _ in pts] == [0.05, 0.1, 0.15, 0.2, 0.25]
    assert [seg for _, _, seg in pts] == [0, 0, 1, 2, 2]
    t = 0.15 * scene.time_scale()  # back at strain 0.05
    assert scene.wall_displacements(t) == pytest.approx((0.025, 0.0125, 0.0))


def test_resolved_scene_round_trips(tmp_path):
    scene = scene_from_dict(
        {
            "material": {"yield_stress": 100.0, "poisson": 0.4},
            "loading": {"rates": [0.0, 0.0, 2.0], "walls": ["z"], "output_strains": [0.1, 0.2]},
            "solver": {"petsc_options": {"mat_mumps_icntl_14": 80, "ksp_view": True}},
        }
    )
    path = tmp_path / "resolved.toml"
    path.write_text(scene_to_toml(scene))
    assert load_scene(path) == scene


# (TOML text, the key the message must name, a word the message must contain); the command
# line's handling of each (exit 2, one line, nothing written) is in test_hostile_input.py
BAD_SCENES = [
    ("[particle]\nradius = -0.5", "particle.radius", "> 0"),
    ("[material]\npoisson = 0.5", "material.poisson", "0.5"),
    ("[material]\npoisson = 0.7", "material.poisson", "0.5"),
    ("[material]\nyoung = 'stiff'", "material.young", "number"),
    ("[material]\nyield_stress = -1.0", "material.yield_stress", "> 0"),
    ("[material]\nyoung_modulus = 1.0", "material.young_modulus", "unknown key"),
    ("[partikel]\nradius = 0.5", "partikel", "unknown section"),
    ("[loading]\nrates = [1.0, 1.0]", "loading.rates", "3 entries"),
    ("[loading]\nrates = [1.0, -1.0, 1.0]", "loading.rates", ">= 0"),
    ("[loading]\nrates = [0.0, 0.0, 0.0]", "loading.rates", "nothing loads"),
    ("[loading]\nwalls = ['z']", "loading.rates", "not in loading.walls"),
    ("[loading]\nwalls = ['z', 'w']\nrates = [0.0, 0.0, 1.0]", "loading.walls", "unknown wall"),
    ("[loading]\nfinal_strain = 1.5", "loading.final_strain", "(0, 1)"),
    ("[loading]\nsteps = 2.5", "loading.steps", "integer"),
    ("[loading]\noutput_strains = [0.2, 0.1]", "loading.output_strains", "increasing"),
    ("[loading]\npath = [0.1, 0.1]", "loading.path", "differ"),
    ("[mesh]\nsize = 0.0", "mesh.size", "(0, particle.radius)"),
    ('[material]\nyield_measure = "true"', "material.yield_measure", "'cauchy'"),
    ("[solver]\nconstitutive_substeps = 0", "solver.constitutive_substeps", "[1, 6]"),
    ("[solver]\nconstitutive_substeps = 8", "solver.constitutive_substeps", "[1, 6]"),
    ('[solver]\nrichardson = "yes"', "solver.richardson", "true or false"),
    ("[solver]\nforce_rtol = -1e-4", "solver.force_rtol", "[0, 0.01)"),
    ("[solver]\nforce_rtol = 0.5", "solver.force_rtol", "[0, 0.01)"),
    ('[solver]\ntangent = "lu"', "solver.tangent", "'exact' or 'symmetric'"),
    ('[solver]\nreturn_map = "euler"', "solver.return_map", "'radial' or 'midpoint'"),
    (
        '[solver]\nreturn_map = "midpoint"\nconstitutive_substeps = 2',
        "solver.return_map",
        "constitutive_substeps = 1",
    ),
    ("[mesh]\ndegree = 5", "mesh.degree", "1, 2 or 3"),
    ("[mesh]\npole_size = 0.1\nsize = 0.05", "mesh.pole_size", "mesh.size"),
    ("[mesh]\npatch_size = 0.1\nsize = 0.05", "mesh.patch_size", "mesh.size"),
    ("[mesh]\npatch_size = -0.01", "mesh.patch_size", "(0, mesh.size]"),
    ("[mesh]\npatch_refinement = 1", "mesh.patch_refinement", "true or false"),
    ('[contact]\naugmented_lagrangian = "yes"', "contact.augmented_lagrangian", "true or false"),
    ("[solver]\ncutback_factor = 1.0", "solver.cutback_factor", "[0.05, 0.9]"),
    ("[solver]\ncutback_factor = 0", "solver.cutback_factor", "[0.05, 0.9]"),
    ("[solver]\nstiffening_limit = 0.8", "solver.stiffening_limit", "0 (off) or > 1"),
    ("[solver]\nstiffening_limit = -2", "solver.stiffening_limit", "0 (off) or > 1"),
    ("[solver]\nstiffening_limit = 1.5\nrichardson = true", "solver.stiffening_limit", "nest"),
    ("[solver]\nlinear_solver = 'cholesky'", "solver.linear_solver", "mumps"),
    ("[contact]\npenalty_factor = 0", "contact.penalty_factor", "> 0"),
    ("[material\nyoung = 1", "", "not valid TOML"),
]


def test_bad_scene_messages_are_distinct():
    messages = set()
    for text, _, _ in BAD_SCENES:
        try:
            import tomllib

            scene_from_dict(tomllib.loads(text))
        except (SceneError, tomllib.TOMLDecodeError) as e:
            messages.add(str(e))
    assert len(messages) == len(BAD_SCENES)


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="runs its own process")
def test_missing_scene_file_exit_2_no_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sphere_triax.cli",
            "run",
            str(tmp_path / "nope.toml"),
            "--out",
            "x",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "scene file not found" in proc.stderr


def test_defaults_are_the_paper_particle():
    s = Scene()
    assert (s.particle.radius, s.material.young) == (0.5, 10000.0)


@pytest.mark.parametrize(
    "loading,final_strain,steps",
    [
        ({"output_strains": [0.1, 0.3]}, 0.3, 2),  # beyond the default final_strain 0.2
        ({"output_strains": [0.05], "final_strain": 0.05, "steps": 1}, 0.05, 1),
        ({"path": [0.1, 0.05], "steps": 4}, 0.05, 4),
        ({"path": [0.1, 0.05, 0.15], "final_strain": 0.15}, 0.15, 20),
    ],
)
def test_keys_that_follow_from_others_are_resolved_and_reload(tmp_path, loading, final_strain,
                                                              steps):  # fmt: skip
    """Keys the user left out take the value in force (the run ends at the last output
    strain or waypoint); the resolved scene.toml, which writes every key, loads again to the
    same scene although it then 'gives' final_strain and steps beside them."""
    scene = scene_from_dict({"loading": loading})
    assert (scene.loading.final_strain, scene.loading.steps) == (final_strain, steps)
    path = tmp_path / "resolved.toml"
    path.write_text(scene_to_toml(scene))
    assert "final_strain = " in path.read_text() and "steps = " in path.read_text()
    assert load_scene(path) == scene


@pytest.mark.parametrize(
    "loading,key",
    [
        ({"output_strains": [0.1, 0.3], "final_strain": 0.2}, "loading.output_strains"),
        ({"output_strains": [0.1], "final_strain": 0.2}, "loading.output_strains"),
        ({"output_strains": [0.1, 0.2], "steps": 20}, "loading.steps"),
        ({"path": [0.1, 0.05], "final_strain": 0.2}, "loading.final_strain"),
    ],
)
def test_contradictory_keys_are_rejected(loading, key):
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        scene_from_dict({"loading": loading})


@pytest.mark.parametrize(
    "solver,limit",
    [
        ({}, 1.25),  # on by default (since 2026-12-22)
        ({"richardson": True}, 0.0),  # off for a Richardson pair, whose sub-steps nest
        ({"stiffening_limit": 0.0}, 0.0),
        ({"stiffening_limit": 2.0, "richardson": False}, 2.0),
    ],
)
def test_the_stiffening_control_is_on_unless_richardson(tmp_path, solver, limit):
    """The key left out takes 1.25, or 0 with richardson = true; the resolved scene.toml
    reloads to the same value (with richardson it names 0, which is allowed)."""
    scene = scene_from_dict({"solver": solver} if solver else {})
    assert scene.solver.stiffening_limit == limit
    path = tmp_path / "resolved.toml"
    path.write_text(scene_to_toml(scene))
    assert load_scene(path) == scene


def test_a_recorded_scene_without_the_stiffening_key_ran_without_it(tmp_path):
    """A run recorded before 2026-12-19 (its resolved scene.toml has no stiffening_limit)
    ran without the control: what a resume compares against is 0, not today's default."""
    from sphere_triax.scene import load_recorded_scene  # noqa: PLC0415

    text = scene_to_toml(scene_from_dict({}))
    lines = [line for line in text.splitlines() if not line.startswith("stiffening_limit")]
    assert len(lines) == len(text.splitlines()) - 1
    path = tmp_path / "old.toml"
    path.write_text("\n".join(lines) + "\n")
    assert load_recorded_scene(path).solver.stiffening_limit == 0.0
    assert load_scene(path).solver.stiffening_limit == 1.25
