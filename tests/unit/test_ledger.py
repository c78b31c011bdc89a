"""The compact ledger (runs/ledger.py) on plain data: a row's scene gives the run's scene
back, a row recorded before a default changed still reads as its run made it, the file
round-trips and a broken line is named."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sphere_triax.runs.ledger import (
    LedgerError,
    RunRecord,
    make_row,
    read_ledger,
    record_from_row,
    row_scene,
    scene_keys,
    write_ledger,
)
from sphere_triax.scene import scene_from_dict


class _Run:
    name = "h0.1/1:1:1"

    def __init__(self, scene):
        self.scene = scene


SCENE = {
    "material": {"yield_stress": 150.0, "poisson": 0.4},
    "loading": {"rates": [1.0, 1.0, 0.5], "final_strain": 0.1, "steps": 4},
    "mesh": {"size": 0.1, "degree": 1},
    "newton": {"petsc_options": {"snes_max_it": 40}},
    "stepping": {"cutback_factor": 0.5},
}


def test_a_row_holds_only_the_keys_that_differ_and_gives_the_scene_back():
    scene = scene_from_dict(SCENE)
    keys = scene_keys(scene)
    assert keys["material"] == {"yield_stress": 150.0, "poisson": 0.4}
    assert keys["mesh"] == {"size": 0.1, "degree": 1}
    assert "particle" not in keys and "young" not in keys["material"]
    row = {"format": 2, "scene": keys}
    assert row_scene(row) == scene
    assert row_scene(json.loads(json.dumps(row))) == scene
    other = scene_from_dict({**SCENE, "mesh": {"size": 0.12, "degree": 1}})
    assert record_from_row(_Run(other), {**row, "cost": {}, "forces": None}) is None


def test_a_format_1_row_reads_with_the_values_its_run_used():
    """A row written before the default of stepping.stiffening_limit changed (format 1)
    lacks the key and means no stiffening control; read at format 2 it would mean today's
    default."""
    keys = scene_keys(scene_from_dict(SCENE))
    old = row_scene({"format": 1, "scene": keys})
    assert old.stepping.stiffening_limit == 0.0 and old.newton.tangent == "exact"
    new = row_scene({"format": 2, "scene": keys})
    assert new == scene_from_dict(SCENE)


def test_rows_round_trip_sorted_and_a_broken_line_is_named(tmp_path):
    scene = scene_from_dict(SCENE)
    forces = np.array([[1.5, 2.5, np.nan], [3.0, 4.0, 5.0]])
    cost = {"status": "completed", "message": "ok", "wall_s": 2.25, "scene": "not kept"}
    row = make_row(RunRecord(_Run(scene), cost, forces, git_sha="0123456789abcdef"))
    assert row["cost"] == {"status": "completed", "message": "ok", "wall_s": 2.25}
    assert row["git_sha"] == "0123456789ab" and row["forces"][0][2] is None
    rows = {"b": {**row, "run": "b"}, "a": {**row, "run": "a"}}
    path = write_ledger(tmp_path / "ledger.jsonl", rows)
    assert [json.loads(line)["run"] for line in path.read_text().splitlines()] == ["a", "b"]
    assert read_ledger(path) == rows
    back = record_from_row(_Run(scene), read_ledger(path)["a"])
    assert back.completed and back.git_sha == "0123456789ab" and back.folder is None
    np.testing.assert_array_equal(back.forces, forces)
    assert read_ledger(tmp_path / "absent.jsonl") == {}
    path.write_text(path.read_text() + "{not json\n")
    with pytest.raises(LedgerError, match="line 3 is not a ledger row"):
        read_ledger(path)
