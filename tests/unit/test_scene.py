"""Scenes: defaults, round trip, and one clear line with exit status 2 for every bad scene."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import tomllib

import pytest
from mpi4py import MPI

from bad_scenes import BAD_SCENES
from conftest import REPO
from sphere_triax.run_folder import recorded_scene
from sphere_triax.scene import (
    MOVED_KEYS,
    RUN_FORMAT,
    SECTION_TYPES,
    SECTIONS,
    Scene,
    SceneError,
    load_scene,
    renamed_key,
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
            "newton": {"petsc_options": {"mat_mumps_icntl_14": 80, "ksp_view": True}},
        }
    )
    path = tmp_path / "resolved.toml"
    path.write_text(scene_to_toml(scene))
    assert load_scene(path) == scene


def test_bad_scene_messages_are_distinct():
    messages = set()
    for text, _, _ in BAD_SCENES:
        try:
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
    "stepping,limit",
    [
        ({}, 0.0),  # off by default
        ({"richardson": True}, 0.0),  # and for a Richardson pair, whose sub-steps nest
        ({"stiffening_limit": 1.25}, 1.25),
        ({"stiffening_limit": 2.0, "richardson": False}, 2.0),
    ],
)
def test_the_stiffening_control_is_off_unless_named(tmp_path, stepping, limit):
    """The key left out takes 0; the resolved scene.toml reloads to the same value (with
    richardson it names 0, which is allowed)."""
    scene = scene_from_dict({"stepping": stepping} if stepping else {})
    assert scene.stepping.stiffening_limit == limit
    path = tmp_path / "resolved.toml"
    path.write_text(scene_to_toml(scene))
    assert load_scene(path) == scene


def test_every_field_has_a_one_line_doc():
    """The key reference is generated from the fields' metadata: each has a one-line doc,
    and a unit only where it has one (a string)."""
    assert isinstance(SECTIONS, tuple)
    assert SECTIONS == tuple(f.name for f in dataclasses.fields(Scene))
    assert list(SECTION_TYPES) == list(SECTIONS)
    for name in SECTIONS:
        for f in dataclasses.fields(SECTION_TYPES[name]):
            doc = f.metadata.get("doc")
            assert isinstance(doc, str) and doc and "\n" not in doc, f"{name}.{f.name}"
            assert len(doc) <= 90, f"{name}.{f.name}: {len(doc)} characters"
            assert set(f.metadata) <= {"doc", "unit"}, f"{name}.{f.name}"


#: A scene of the former [solver] section, every moved key given (not the defaults), and
#: the removed keys with the behaviour that remains.
OLD_SOLVER = """
[contact]
augmented_lagrangian = false
[solver]
linear_solver = "mumps"
max_newton_iterations = 30
rtol = 1e-9
atol = 1e-7
force_rtol = 1e-4
line_search = "bt"
tangent = "symmetric"
max_strain_increment = 0.005
max_cutbacks = 6
cutback_factor = 0.5
stiffening_limit = 0.0
richardson = true
constitutive_substeps = 1
return_map = "midpoint"
[solver.petsc_options]
snes_monitor = ""
"""

NEW_SECTIONS = """
[newton]
linear_solver = "mumps"
max_iterations = 30
rtol = 1e-9
atol = 1e-7
force_rtol = 1e-4
line_search = "bt"
tangent = "symmetric"
[newton.petsc_options]
snes_monitor = ""
[stepping]
max_strain_increment = 0.005
max_cutbacks = 6
cutback_factor = 0.5
stiffening_limit = 0.0
richardson = true
[constitutive]
return_map = "midpoint"
"""


def test_old_names_give_the_scene_of_the_new_ones_with_a_note_per_key():
    notes: list[str] = []
    old = scene_from_dict(tomllib.loads(OLD_SOLVER), notes)
    assert old == scene_from_dict(tomllib.loads(NEW_SECTIONS))
    assert old.newton.max_iterations == 30 and old.constitutive.return_map == "midpoint"
    assert len(notes) == len(MOVED_KEYS) + 2  # and the two removed keys
    assert "solver.max_strain_increment is now stepping.max_strain_increment" in notes
    assert "solver.max_newton_iterations is now newton.max_iterations" in notes
    assert "solver.petsc_options is now newton.petsc_options" in notes
    assert "contact.augmented_lagrangian was removed (false is the only behaviour)" in notes
    assert "solver.constitutive_substeps was removed (1 is the only behaviour)" in notes
    new_notes: list[str] = []
    scene_from_dict(tomllib.loads(NEW_SECTIONS), new_notes)
    assert new_notes == []


def test_a_removed_key_is_refused_in_one_line_that_says_what_to_write():
    with pytest.raises(SceneError) as e:
        scene_from_dict({"contact": {"augmented_lagrangian": True}})
    assert str(e.value) == (
        "contact.augmented_lagrangian = true: removed (measured, not adopted: "
        "docs/decisions/removed-augmented-lagrangian.md); delete the key (the plain penalty "
        "remains; contact.penalty_factor sets its stiffness)"
    )
    with pytest.raises(SceneError) as e:
        scene_from_dict({"solver": {"constitutive_substeps": 4}})
    assert str(e.value) == (
        "solver.constitutive_substeps = 4: removed (measured, not adopted: "
        "docs/decisions/removed-constitutive-substeps.md); delete the key (for a smaller "
        'load-step error: constitutive.return_map = "midpoint", or a smaller '
        "stepping.max_strain_increment)"
    )
    for page in ("removed-augmented-lagrangian.md", "removed-constitutive-substeps.md"):
        assert (REPO / "docs" / "decisions" / page).is_file()


@pytest.mark.parametrize(
    "key,new",
    [
        ("solver.max_strain_increment", "stepping.max_strain_increment"),
        ("solver.petsc_options.snes_max_it", "newton.petsc_options.snes_max_it"),
        ("stepping.richardson", "stepping.richardson"),
        ("mesh.size", "mesh.size"),
    ],
)
def test_renamed_key_of_a_dotted_override(key, new):
    assert renamed_key(key, 1)[0] == new
    assert (renamed_key(key, 1)[1] is None) == (key == new)


def _recorded(tmp_path, text: str, run_json: dict | None):
    folder = tmp_path / "run"
    folder.mkdir(parents=True)
    (folder / "scene.toml").write_text(text)
    if run_json is not None:
        (folder / "run.json").write_text(json.dumps(run_json))
    return recorded_scene(folder)


def test_a_format_1_recorded_scene_reads_as_its_run_made_it(tmp_path):
    """A run.json without "format" is format 1: its scene.toml has the [solver] section, and
    a key it lacks (written before the key existed) takes the value the run had then
    (FORMAT_1_VALUES), not today's default. The same text under format 2 takes the
    default; the tool's own format-2 record names every key."""
    text = "[material]\nyield_stress = 100.0\n[solver]\nmax_strain_increment = 0.005\n"
    old = _recorded(tmp_path / "a", text, {"status": "completed"})
    assert old.stepping.max_strain_increment == 0.005
    assert (old.stepping.cutback_factor, old.stepping.stiffening_limit) == (0.5, 0.0)
    assert old.mesh.patch_refinement is False
    assert (old.newton.tangent, old.newton.force_rtol) == ("exact", 0.0)
    assert _recorded(tmp_path / "b", text, None) == old  # no run.json: format 1 too
    new = _recorded(tmp_path / "c", text, {"status": "completed", "format": RUN_FORMAT})
    assert (new.stepping.cutback_factor, new.newton.tangent) == (0.25, "symmetric")
    assert new.newton.force_rtol == 1e-4
    resolved = scene_to_toml(old)
    assert "[solver]" not in resolved and "[stepping]" in resolved
    again = _recorded(tmp_path / "d", resolved, {"status": "completed", "format": RUN_FORMAT})
    assert again == old
    with pytest.raises(SceneError, match="format 3"):
        _recorded(tmp_path / "e", resolved, {"status": "completed", "format": 3})


def test_a_recorded_scene_of_the_old_tool_equals_the_scene_of_the_new_names(tmp_path):
    """A front run folder as the tool wrote it with the [solver] section (every key, the
    removed ones with the behaviour that remains; tests/data/format1_run is the scene.toml
    and run.json of runs/h0.08_pole0.02_de0.005/1-1-1 of the front at commit 410143f) is the
    scene that the new names give, so a rerun counts it as done."""
    folder = REPO / "tests" / "data" / "format1_run"
    recorded = recorded_scene(folder)
    assert "[solver]" in (folder / "scene.toml").read_text()
    asked = scene_from_dict(
        {
            "material": {"young": 10000.0, "poisson": 0.3, "yield_stress": 100.0},
            "loading": {"rates": [1.0, 1.0, 1.0], "output_strains": [0.05, 0.1, 0.15]},
            "mesh": {"size": 0.08, "pole_size": 0.02, "patch_refinement": False},
            "newton": {"linear_solver": "mumps", "force_rtol": 0.0, "tangent": "exact"},
            "stepping": {"max_strain_increment": 0.005, "cutback_factor": 0.5,
                         "stiffening_limit": 0.0},
            "output": {"field_interval": 0},
        }
    )  # fmt: skip
    assert recorded == asked


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="runs its own process")
def test_check_prints_one_note_per_old_key_and_refuses_a_removed_one(tmp_path):
    """`sphere-triax check` of a scene in the old layout: one stderr line per renamed or
    dropped key, the resolved scene in the new sections; a removed key with another value
    than the behaviour that remains: exit 2 and one line."""
    old = tmp_path / "old.toml"
    old.write_text(OLD_SOLVER)
    cmd = [sys.executable, "-m", "sphere_triax.cli", "check"]
    proc = subprocess.run([*cmd, str(old)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    notes: list[str] = []
    scene_from_dict(tomllib.loads(OLD_SOLVER), notes)
    assert proc.stderr.splitlines() == [f"sphere-triax: note: {n}" for n in notes]
    assert len(notes) == len(MOVED_KEYS) + 2
    assert "[solver]" not in proc.stdout and "[newton]" in proc.stdout
    refused = tmp_path / "refused.toml"
    refused.write_text("[solver]\nconstitutive_substeps = 4\n")
    proc = subprocess.run([*cmd, str(refused)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert len(proc.stderr.splitlines()) == 1, proc.stderr
    assert "solver.constitutive_substeps = 4: removed" in proc.stderr
    assert "delete the key" in proc.stderr
