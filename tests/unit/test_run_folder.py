"""A run folder is never overwritten by accident: `run` refuses a folder with results unless
given --overwrite, which replaces the tool's files and keeps the user's (also under fields/);
files follow the umask; `check` prints the resolved scene and the estimate as loadable TOML."""

from __future__ import annotations

import json
import os
import stat
import tomllib

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from conftest import make_shared_tmp, on_every_rank
from sphere_triax.cli import main
from sphere_triax.run_folder import existing_results, publish_fields, remove_results

SCENE = """
[loading]
final_strain = {strain}
steps = 1
[mesh]
size = 0.25
pole_size = 0.25
degree = 1
[output]
field_interval = 1
"""


def _write_scene(root, strain):
    if MPI.COMM_WORLD.rank == 0:
        (root / "s.toml").write_text(SCENE.format(strain=strain))
    MPI.COMM_WORLD.barrier()
    return str(root / "s.toml")


def test_remove_results_keeps_the_users_files(tmp_path):
    for name in (
        "run.json",
        "curves.csv",
        "curves.h5",
        "stages.json",
        "scene.toml",
        ".curves.csv.abc123.tmp",
        "fields/fields.xdmf",
        "fields/fields.h5",
        "fields.partial/fields.h5",
        "fields/mine.vtu",
        "notes.txt",
        "curves.png",
    ):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_text("x")  # fmt: skip
    assert "fields/fields.h5" in existing_results(tmp_path)
    remove_results(tmp_path)
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    assert left == ["curves.png", "fields", "fields/mine.vtu", "notes.txt"]
    assert existing_results(tmp_path) == []


def test_publish_fields_into_a_folder_the_user_kept(tmp_path):
    (tmp_path / "fields").mkdir()
    (tmp_path / "fields" / "mine.vtu").write_text("user")
    (tmp_path / "fields.partial").mkdir()
    (tmp_path / "fields.partial" / "fields.xdmf").write_text("new")
    publish_fields(tmp_path)
    assert sorted(p.name for p in (tmp_path / "fields").iterdir()) == ["fields.xdmf", "mine.vtu"]
    assert not (tmp_path / "fields.partial").exists()


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_overwrite_replaces_results_and_keeps_user_files(capsys, umask_022):
    root = make_shared_tmp()
    out = root / "out"
    scene = _write_scene(root, 0.01)
    assert main(["run", scene, "--out", str(out), "-q", "--resume"]) == 0  # empty: runs
    if MPI.COMM_WORLD.rank == 0:
        (out / "notes.txt").write_text("mine\n")
        (out / "fields" / "mine.vtu").write_text("mine\n")
    MPI.COMM_WORLD.barrier()
    capsys.readouterr()
    # again without --overwrite: refused, nothing touched
    before = (out / "curves.csv").read_bytes()
    assert main(["run", scene, "--out", str(out), "-q"]) == 2
    assert (out / "curves.csv").read_bytes() == before
    # with --overwrite, another final strain: new results, the user's files kept
    scene = _write_scene(root, 0.02)
    assert main(["run", scene, "--out", str(out), "-q", "--overwrite"]) == 0
    d_z = np.genfromtxt(out / "curves.csv", delimiter=",", names=True)["d_z"]
    assert np.allclose(d_z, [0.0, 0.01])  # 0.02 x R0: the second run's
    assert (out / "notes.txt").read_text() == "mine\n"
    assert (out / "fields" / "mine.vtu").read_text() == "mine\n"
    assert (out / "fields" / "fields.xdmf").is_file() and not (out / "fields.partial").exists()
    assert json.loads((out / "run.json").read_text())["status"] == "completed"
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in out.iterdir() if p.is_file()}
    assert set(modes) >= {"curves.csv", "curves.h5", "run.json", "scene.toml", "stages.json"}
    assert all(m == 0o644 for n, m in modes.items() if n != "notes.txt"), modes
    with h5py.File(out / "curves.h5") as f:
        assert f.attrs["status"] == "completed"


def test_check_prints_the_estimate_as_toml_comments(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(SCENE.format(strain=0.02))
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    if MPI.COMM_WORLD.rank == 0:
        assert tomllib.loads(out)["mesh"]["size"] == 0.25  # still a loadable scene
        lines = [ln for ln in out.splitlines() if ln.startswith("# estimate:")]
        ok = len(lines) == 2 and all(w in out for w in ("cells", "dofs", "MB", "sub-steps"))
    else:
        ok = out == ""
    assert on_every_rank(ok), out
