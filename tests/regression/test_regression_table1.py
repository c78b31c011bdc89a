"""Regression against the paper: Table 1 (H for the four materials) at the CI preset.

Runs ``sphere-triax study ci`` (4 materials x 4 proportional triaxial loadings, 0.12 mm
elements, strain steps 0.02 with Richardson extrapolation from 0.04 and 0.02 sub-steps)
under ``mpirun -n 2`` and fits H per material to the extrapolated forces.
"""

from __future__ import annotations

import json
import subprocess

import pytest
from mpi4py import MPI

from conftest import VENV_BIN, mpirun
from sphere_triax.analysis.table1 import PAPER_TABLE1

pytestmark = pytest.mark.mpi

# Tolerance on H relative to the paper's Table 1, per material (sy, nu). Derivation (numbers
# in benchmarks/results/table1_presets.md, same machine, same code):
#   d_paper  = |H_paper_preset - H_Table1| / H_Table1: our paper-grade preset (0.08 mm, pole
#              0.02 mm, symmetric octant, plain steps of 0.0025, `make paper`) against the
#              paper;
#   d_coarse = |H_ci - H_paper_preset| / H_paper_preset: the CI preset's discretisation error;
#   tolerance = d_paper + d_coarse, rounded up to the next 0.5 %.
#     (100, 0.3): 1.10 % + 0.20 % = 1.30 % -> 1.5 % (ci H 184.56 MPa with the cut-back of a
#                 quarter; with halving 185.12 MPa, 1.10 + 0.50 % -> 2.0 %)
#     (100, 0.4): 0.55 % + 1.75 % = 2.30 % -> 2.5 %
#     (200, 0.3): 1.51 % + 0.05 % = 1.57 % -> 2.0 %
#     (200, 0.4): 0.64 % + 0.74 % = 1.38 % -> 1.5 %
# The ci preset measures +1.30, +2.31, +1.46, +1.38 % against Table 1 with
# stepping.cutback_factor = 0.25 (+1.60 % for (100, 0.3) with halving).
TOLERANCE = {
    (100.0, 0.3): 0.015,
    (100.0, 0.4): 0.025,
    (200.0, 0.3): 0.020,
    (200.0, 0.4): 0.015,
}


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("launches its own mpirun")
    out = tmp_path_factory.mktemp("study_ci")
    cmd = [*mpirun(), "-n", "2", str(VENV_BIN / "sphere-triax"), "study", "ci", "--out",
           str(out), "-q"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=2400)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads((out / "table1" / "table1.json").read_text())


@pytest.mark.parametrize("sy,nu,H_paper,rms_paper", PAPER_TABLE1)
def test_hardness_matches_table1(table, sy, nu, H_paper, rms_paper):
    row = next(m for m in table["materials"] if (m["yield_stress"], m["poisson"]) == (sy, nu))
    assert row["n_loadings"] == 4 and row["points_converged"]
    rel = abs(row["H"] - H_paper) / H_paper
    assert rel <= TOLERANCE[(sy, nu)], (row["H"], H_paper, rel)
    # the constant-H model fits our curves at least as well as the paper's fits its own
    assert row["rms"] < rms_paper, (row["rms"], rms_paper)
