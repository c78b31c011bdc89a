"""The demos run (coarse) and what they show holds: both loadings pass coalescence without
a failed step, the stages are found in order, 1:1:1 forces are equal across walls."""

from __future__ import annotations

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from conftest import REPO


@pytest.fixture(scope="module")
def fig2(tmp_path_factory):
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("the demo is launched as its own process")
    out = tmp_path_factory.mktemp("fig2")
    proc = subprocess.run(
        [sys.executable, str(REPO / "demos" / "demo_fig2.py"), "--out", str(out), "--coarse"],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def _curves(folder):
    with h5py.File(folder / "curves.h5") as f:
        return {k: f[k][:] for k in f}


def test_figure_written(fig2):
    assert (fig2 / "fig2.png").stat().st_size > 10_000


@pytest.mark.parametrize("name", ["uniaxial", "triaxial"])
def test_past_coalescence_without_a_failed_step(fig2, name):
    stages = json.loads((fig2 / name / "stages.json").read_text())
    c = _curves(fig2 / name)
    coal = stages["coalescence"]
    assert stages["first_yield"] is not None and coal is not None
    assert stages["first_yield"]["strain"] <= coal["strain"]
    strain = np.max([c["d_x"], c["d_y"], c["d_z"]], axis=0) / 0.5
    assert strain[-1] > coal["strain"] + 0.04  # the run went well past coalescence
    # no failed step up to two steps beyond coalescence (later cutbacks recover)
    assert np.all(c["cutbacks"][strain <= coal["strain"] + 0.04] == 0), c["cutbacks"]
    assert np.all(np.diff(c[f"F_{stages['wall']}"]) > 0)


def test_triaxial_reaches_stage_four_and_forces_agree(fig2):
    """Equal rates: F_x = F_y = F_z up to the mesh. On this coarse mesh (0.12 mm) the walls
    see different elements; the spread is of the order of the mesh-to-mesh change of the
    force (benchmarks/results/plastic_convergence.md: a few %): 5 % before stage 4, once
    the contact patch (radius ~ sqrt(2 R0 d) = 0.14 mm at strain 0.04) spans an element."""
    stages = json.loads((fig2 / "triaxial" / "stages.json").read_text())
    assert stages["elastic_volume_reduction"] is not None
    assert stages["elastic_volume_reduction"]["strain"] > stages["coalescence"]["strain"]
    c = _curves(fig2 / "triaxial")
    F = np.stack([c["F_x"], c["F_y"], c["F_z"]])[:, 1:]
    spread = (F.max(axis=0) - F.min(axis=0)) / F.mean(axis=0)
    strain = c["d_x"][1:] / 0.5
    assert np.all(spread[(strain >= 0.04) & (strain <= 0.16)] < 0.05), spread
    assert c["volume_ratio"][-1] < c["volume_ratio"][1] < 1.0
