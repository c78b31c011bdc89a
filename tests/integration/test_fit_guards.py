"""`fit` guards: an incomplete run is fitted only with --allow-incomplete, and table1.md and
table1.json then name it; the same run given twice is refused (also when rerun at another
process count: round-off apart), a different run of the same scene is not. The curves come
from the model at H = 182.2 MPa, so the fit must return exactly that H."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest
from mpi4py import MPI

from conftest import make_shared_tmp, on_every_rank
from sphere_triax.cli import main
from synthetic_runs import write_run

H = 182.2


@pytest.fixture(scope="module")
def runs():
    root = make_shared_tmp()
    if MPI.COMM_WORLD.rank == 0:
        old = os.umask(0o022)
        write_run(root / "a", rates=(1.0, 1.0, 1.0), H=H)
        write_run(root / "b", rates=(1.0, 1.0, 0.5), H=H, status="stopped",
                  strains=np.linspace(0.0, 0.1, 11))  # fmt: skip
        write_run(root / "c", rates=(1.0, 0.5, 0.5), H=H, status=None, fmt="h5")  # killed
        write_run(root / "rerun", rates=(1.0, 1.0, 1.0), H=H * (1 + 1e-10))
        write_run(root / "other_code", rates=(1.0, 1.0, 1.0), H=H * (1 + 1e-3), fields=False,
                  status=None)  # fmt: skip
        os.umask(old)
    MPI.COMM_WORLD.barrier()
    return root


def _fit(root, *args):
    return main(["fit", *(str(root / a) if not a.startswith("-") else a for a in args)])


def test_incomplete_runs_fitted_only_when_allowed_and_named(runs, capsys):
    assert _fit(runs, "a", "b", "c", "--out", "t0") == 2
    assert not (runs / "t0").exists()
    old = os.umask(0o022)
    try:
        assert _fit(runs, "a", "b", "c", "--out", "t1", "--allow-incomplete") == 0
    finally:
        os.umask(old)
    capsys.readouterr()
    md = (runs / "t1" / "table1.md").read_text()
    assert "Incomplete runs" in md
    assert f"{runs / 'b'} (stopped)" in md and f"{runs / 'c'} (unfinished)" in md
    assert f"{runs / 'a'} (" not in md
    data = json.loads((runs / "t1" / "table1.json").read_text())
    assert data["options"]["incomplete_runs"] == [f"{runs / 'b'} (stopped)",
                                                  f"{runs / 'c'} (unfinished)"]  # fmt: skip
    (row,) = data["materials"]
    assert row["H"] == pytest.approx(H, rel=1e-6)  # model curves: the fit is exact
    png = runs / "t1" / "fig3_sy100_nu0.3.png"
    assert stat.S_IMODE(png.stat().st_mode) == 0o644  # not mkstemp's 0600


def test_a_rerun_is_the_same_run_another_run_is_not(runs, capsys):
    assert _fit(runs, "a", "rerun", "--out", "t2") == 2
    err = capsys.readouterr().err
    assert on_every_rank(MPI.COMM_WORLD.rank > 0 or "the same run as" in err), err
    # same scene, curves 1e-3 apart: another code's curves, fitted beside ours
    assert _fit(runs, "a", "other_code", "--out", "t3") == 0
    assert (
        json.loads((runs / "t3" / "table1.json").read_text())["options"].get("incomplete_runs")
        is None
    )
