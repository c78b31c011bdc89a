"""Reproducibility: the same scene gives the same curve serially and under mpirun -n 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from mpi4py import MPI

from conftest import VENV_BIN, mpirun, small_scene_toml

pytestmark = pytest.mark.mpi

SCENES = {
    "elastic": small_scene_toml(
        0.02, 2, {"size": 0.1, "pole_size": 0.04}, rates=(1.0, 1.0, 1.0), walls=(),
        yield_stress=None,
    ),
    "richardson": small_scene_toml(
        0.04, 2, {"size": 0.15, "pole_size": 0.05},
        stepping={"max_strain_increment": 0.01, "richardson": True},
        output={"field_interval": 1},
    ),
    "plastic": small_scene_toml(
        0.06, 3, {"size": 0.12, "pole_size": 0.12}, rates=(1.0, 0.5, 1.0), walls=(),
        output={"field_interval": 1},
    ),
}  # fmt: skip


def _run(cmd, cwd):
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]


def _curves(path):
    return np.genfromtxt(path, delimiter=",", names=True)


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="launches its own mpirun")
@pytest.mark.parametrize("name", sorted(SCENES))
def test_np1_equals_np2(tmp_path, name):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENES[name])
    cli = [str(VENV_BIN / "sphere-triax")] if (VENV_BIN / "sphere-triax").exists() else [
        sys.executable, "-m", "sphere_triax.cli"
    ]  # fmt: skip
    _run([*cli, "run", str(scene), "--out", "np1", "-q"], tmp_path)
    _run([*mpirun(), "-n", "2", *cli, "run", str(scene), "--out", "np2", "-q"], tmp_path)
    a, b = _curves(tmp_path / "np1" / "curves.csv"), _curves(tmp_path / "np2" / "curves.csv")
    assert a.shape == b.shape and a.size > 1
    estimates = ("F_z_est", "F_z_err") if name == "richardson" else ()
    assert set(estimates) <= set(a.dtype.names) and a.dtype.names == b.dtype.names
    for col in ("F_x", "F_y", "F_z", "volume_ratio", "plastic_volume_fraction", *estimates):
        scale = max(np.abs(a[col]).max(), 1e-300)
        # Newton stops at a residual of 1e-6 N (forces ~1e-9 relative), far below 1e-8
        assert np.abs(a[col] - b[col]).max() <= 1e-8 * scale, col
    # a Newton solve may end one iteration apart when its last residual lands within
    # round-off of the tolerance (tests/test_restart.py: COUNTERS)
    assert np.abs(a["newton_its"] - b["newton_its"]).max() <= 1
