"""A run's folder: curves with the promised columns, reloadable scene, metadata, fields;
a stopped run keeps its converged steps and says why."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from conftest import REPO, make_shared_tmp, small_scene_toml
from sphere_triax import compat
from sphere_triax.cli import main
from sphere_triax.output import CSV_COLUMNS, ESTIMATE_COLUMNS, SCHEMA, column_units
from sphere_triax.scene import load_scene

SCENE = small_scene_toml(0.04, 2, {"size": 0.15, "pole_size": 0.15}, output={"field_interval": 1})


@pytest.fixture(scope="module")
def run_dir():
    root = make_shared_tmp()
    if MPI.COMM_WORLD.rank == 0:
        (root / "scene.toml").write_text(SCENE)
    MPI.COMM_WORLD.barrier()
    assert main(["run", str(root / "scene.toml"), "--out", str(root / "out"), "-q"]) == 0
    return root


def test_curves_csv_columns_and_rows(run_dir):
    lines = (run_dir / "out" / "curves.csv").read_text().splitlines()
    assert lines[0] == ",".join(c for c in CSV_COLUMNS if c not in ESTIMATE_COLUMNS)
    assert lines[0].startswith("step,time,d_x,d_y,d_z,F_x,F_y,F_z,newton_its")
    data = np.genfromtxt(run_dir / "out" / "curves.csv", delimiter=",", names=True)
    assert data["step"].tolist() == [0, 1, 2]
    assert np.allclose(data["d_z"], [0.0, 0.01, 0.02])
    assert data["F_z"][2] > data["F_z"][1] > 0 and np.all(data["F_x"] == 0)


def test_strain_column_is_the_fastest_walls_d_over_r0(run_dir):
    """Uniaxial z at final strain 0.04 in 2 steps: strain 0, 0.02, 0.04 = d_z / 0.5."""
    data = np.genfromtxt(run_dir / "out" / "curves.csv", delimiter=",", names=True)
    assert np.allclose(data["strain"], [0.0, 0.02, 0.04], rtol=0, atol=1e-15)
    assert np.array_equal(data["strain"], data["d_z"] / 0.5)


def test_h5_datasets_carry_units(run_dir):
    with h5py.File(run_dir / "out" / "curves.h5") as f:
        units = {name: f[name].attrs["units"] for name in f}
    assert (units["d_z"], units["F_z"], units["time"], units["strain"]) == ("mm", "N", "s", "-")
    assert units["max_penetration"] == "mm" and units["wall_time"] == "s"
    assert all(units[name] == column_units(name) for name in units)
    assert set(CSV_COLUMNS) - set(ESTIMATE_COLUMNS) <= set(units)
    assert not set(ESTIMATE_COLUMNS) & set(units)  # a plain run has no Richardson columns
    assert any(name.startswith("coalesced_") for name in units)


def test_readme_schema_table_is_the_code_schema():
    """One documented schema: docs/run-folder.md's table lists exactly output.SCHEMA (name, units,
    files, in order), so a column added in one place and not the other fails here."""
    text = (REPO / "docs" / "run-folder.md").read_text()
    table = text.split("<!-- curves-schema -->")[1]
    rows = [ln.split("|")[1:-1] for ln in table.strip().splitlines() if ln.startswith("| `")]
    readme = [(c.strip().strip("`"), u.strip(), f.strip()) for c, u, f, _ in rows]
    code = [(c.name, c.units, "csv, h5" if c.csv else "h5") for c in SCHEMA]
    assert readme == code


def test_h5_has_the_same_arrays_and_metadata(run_dir):
    out = run_dir / "out"
    csv = np.genfromtxt(out / "curves.csv", delimiter=",", names=True)
    with h5py.File(out / "curves.h5") as f:
        for name in csv.dtype.names:
            assert np.array_equal(f[name][:], csv[name]), name
        assert csv.dtype.names == tuple(c for c in CSV_COLUMNS if c not in ESTIMATE_COLUMNS)
        attrs = dict(f.attrs)
    assert attrs["status"] == "completed"
    assert attrs["dolfinx_version"] == compat.DOLFINX_VERSION
    assert attrs["num_cells"] > 0 and attrs["num_dofs"] > 0 and attrs["wall_time"] > 0
    assert len(attrs["git_sha"]) > 0
    assert "yield_stress = 100.0" in attrs["scene"]


def test_resolved_scene_reloads_equal(run_dir):
    assert load_scene(run_dir / "out" / "scene.toml") == load_scene(run_dir / "scene.toml")


def test_fields_and_status(run_dir):
    out = run_dir / "out"
    assert (out / "fields" / "fields.xdmf").is_file()
    assert not (out / "fields.partial").exists()
    xdmf = (out / "fields" / "fields.xdmf").read_text()
    for name in ("displacement", "pressure", "von_mises", "equivalent_plastic_strain"):
        assert f'Name="{name}"' in xdmf, name
    assert json.loads((out / "run.json").read_text())["status"] == "completed"


def test_stopped_run_keeps_converged_steps(shared_tmp):
    """One Newton iteration and no cutbacks cannot reach strain 0.02: the run must stop at
    once with status 'stopped', the undeformed row kept and the reason named."""
    tmp_path = shared_tmp
    scene = tmp_path / "scene.toml"
    if MPI.COMM_WORLD.rank == 0:
        scene.write_text(SCENE + "\n[newton]\nmax_iterations = 1\n[stepping]\nmax_cutbacks = 0\n")
    MPI.COMM_WORLD.barrier()
    assert main(["run", str(scene), "--out", str(tmp_path / "out"), "-q"]) == 1
    summary = json.loads((tmp_path / "out" / "run.json").read_text())
    assert summary["status"] == "stopped"
    assert "Newton did not converge" in summary["message"]
    data = np.genfromtxt(tmp_path / "out" / "curves.csv", delimiter=",", names=True)
    assert np.atleast_1d(data["step"]).tolist() == [0]
