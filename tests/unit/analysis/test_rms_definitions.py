"""Candidate RMS definitions (sphere_triax.analysis.rms_definitions). Units: N.

The FEM curves here are the model's forces minus residuals chosen by hand, so every RMS has a
value derived in a comment: run A (1:1:1) misses by e = (+1, -1, +1) N, run B (1:1:0.5) by
e = 2 N on every wall, the uniaxial run U (walls z) by 3 N; 8 loaded steps each.
"""

import dataclasses
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from sphere_triax.analysis.hardness_fit import Run
from sphere_triax.analysis.rms_definitions import (
    REPRODUCE_TOL,
    compare_with_paper,
    fem_patch_impingement,
    material_rms_definitions,
)
from sphere_triax.analysis.runs import MaterialRuns
from sphere_triax.analysis.truncated_sphere import wall_response

R0 = 0.5
KAPPA = 10000.0 / (3 * (1 - 2 * 0.3))
H = 182.2
STRAINS = np.linspace(0.0, 0.16, 9)  # step 0 and 8 loaded steps, all before impingement


def make_run(rates, walls, residual, areas_meet_at=None):
    c = np.asarray(rates, float) / max(rates)
    d = STRAINS[:, None] * R0 * c
    Fm = wall_response(d, walls, R0, H, KAPPA).forces
    F = Fm - np.where(Fm > 0, residual, 0.0)  # e = F_model - F_FEM = residual where loaded
    cols = {}
    if areas_meet_at is not None:  # A_i / pi = 0.9 min_j r_j^2 before the step, 1.1 x from it
        r = R0 - d
        fac = np.where(np.arange(len(d)) >= areas_meet_at, 1.1, 0.9)
        cols = {
            f"A_{a}": np.pi * fac * np.min(np.delete(r, i, axis=1) ** 2, axis=1)
            for i, a in enumerate("xyz")
        }
    return Run(d, F, np.asarray(walls, bool), ":".join(f"{v:g}" for v in rates), cols), Fm


def stages_json(folder, evr_strain):
    ev = lambda s: {"step": 0, "strain": s, "force": 0.0}  # noqa: E731
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "stages.json").write_text(
        json.dumps(
            {
                "wall": "x" if folder.name != "U" else "z",
                "first_yield": ev(0.02),
                "coalescence": ev(0.06),
                "elastic_volume_reduction": None if evr_strain is None else ev(evr_strain),
            }
        )
    )
    return folder


@pytest.fixture
def material(tmp_path):
    A, FA = make_run((1, 1, 1), [True] * 3, np.array([1.0, -1.0, 1.0]), areas_meet_at=6)
    B, FB = make_run((1, 1, 0.5), [True] * 3, 2.0, areas_meet_at=4)
    U, FU = make_run((0, 0, 1), [False, False, True], 3.0, areas_meet_at=2)
    dirs = (
        stages_json(tmp_path / "A", 0.12),  # stage 4 from strain 0.12: steps 1-5 before it
        stages_json(tmp_path / "B", None),  # no stage 4: the whole run
        stages_json(tmp_path / "U", None),
    )
    mat = MaterialRuns(
        100.0, 0.3, 10000.0, R0, KAPPA, (A, B, U), ("1:1:1", "1:1:0.5", "0:0:1 (walls z)"), dirs
    )
    fit = SimpleNamespace(H=H, consistency="first_order", masks=[F > 0 for F in (FA, FB, FU)])
    return mat, fit


def rows_by_key(mat, fit):
    return {r["key"]: r for r in material_rms_definitions(mat, fit)}


def test_every_counting_and_aggregation_by_hand(material):
    rows = rows_by_key(*material)

    def rms(key):
        return rows[key]["rms"]

    base = "pooled/model_impingement/without"
    # A: 24 points of e^2 = 1; B: 24 points of e^2 = 4 -> sqrt(120 / 48) = sqrt(2.5)
    assert rms(f"contact/{base}") == pytest.approx(math.sqrt(2.5), rel=1e-12)
    assert rows[f"contact/{base}"]["n_points"] == 48
    assert rms(f"pair_squares/{base}") == pytest.approx(math.sqrt(5.0), rel=1e-12)
    assert rms(f"pair_force/{base}") == pytest.approx(math.sqrt(10.0), rel=1e-12)
    # per step: A sum_axes e^2 = 3, B 12, 16 steps -> sqrt(120 / 16); six walls: twice that
    assert rms(f"step_axes/{base}") == pytest.approx(math.sqrt(7.5), rel=1e-12)
    assert rms(f"step_walls/{base}") == pytest.approx(math.sqrt(15.0), rel=1e-12)
    # per loading: RMS 1 and 2 -> mean 1.5, quadratic mean sqrt(2.5)
    assert rms("contact/mean_per_loading/model_impingement/without") == pytest.approx(1.5)
    assert rms("contact/quadratic_mean_per_loading/model_impingement/without") == pytest.approx(
        math.sqrt(2.5)
    )


def test_uniaxial_runs_in_or_out(material):
    rows = rows_by_key(*material)
    # with U: + 8 points of e^2 = 9 -> sqrt(192 / 56); per step: (24 + 96 + 72) / 24 steps
    assert rows["contact/pooled/model_impingement/with"]["rms"] == pytest.approx(
        math.sqrt(192 / 56), rel=1e-12
    )
    assert rows["step_axes/pooled/model_impingement/with"]["rms"] == pytest.approx(
        math.sqrt(8.0), rel=1e-12
    )
    assert rows["contact/mean_per_loading/model_impingement/with"]["rms"] == pytest.approx(2.0)
    assert rows["contact/pooled/model_impingement/with"]["n_runs"] == 3


def test_fem_ranges(material):
    rows = rows_by_key(*material)
    # stage 4: A keeps steps 1-5 (15 points, e^2 = 1), B all 24 (e^2 = 4): sqrt(111 / 39)
    r = rows["contact/pooled/fem_stage4/without"]
    assert r["rms"] == pytest.approx(math.sqrt(111 / 39), rel=1e-12)
    assert "no stage 4 detected" in r["note"] and "1:1:0.5" in r["note"]
    # patches: A meets at step 6 (steps 1-5: 15 points), B at step 4 (steps 1-3: 9 points)
    assert rows["contact/pooled/fem_patches/without"]["rms"] == pytest.approx(
        math.sqrt((15 + 36) / 24), rel=1e-12
    )
    # one wall pair: no two walls whose patches could meet, so U keeps all 8 points
    assert rows["contact/pooled/fem_patches/with"]["n_points"] == 15 + 9 + 8
    assert rows["contact/pooled/whole_curve/without"]["rms"] == pytest.approx(math.sqrt(2.5))


def test_missing_fem_data_is_named(material):
    mat, fit = material
    bare = [Run(r.d, r.F, r.walls, r.name) for r in mat.runs]  # no A_* columns
    (mat.run_dirs[1] / "stages.json").unlink()
    mat2 = dataclasses.replace(mat, runs=tuple(bare))
    rows = rows_by_key(mat2, fit)
    p = rows["contact/pooled/fem_patches/without"]
    assert p["rms"] is None and "A_x, A_y, A_z" in p["note"]
    s = rows["contact/pooled/fem_stage4/without"]
    assert s["rms"] is None and "stages.json" in s["note"] and "1:1:0.5" in s["note"]


def test_no_uniaxial_run_is_said(material):
    mat, fit = material
    mat2 = dataclasses.replace(
        mat, runs=mat.runs[:2], loadings=mat.loadings[:2], run_dirs=mat.run_dirs[:2]
    )
    fit2 = SimpleNamespace(H=H, consistency="first_order", masks=fit.masks[:2])
    r = rows_by_key(mat2, fit2)["contact/pooled/model_impingement/with"]
    assert r["rms"] is None and r["note"] == "n/a: no uniaxial run"


def test_patch_impingement_criterion():
    # a disc of area A around the pole of wall x reaches the plane y = r_y when A/pi >= r_y^2
    d = np.zeros((3, 3))
    r = R0
    run = Run(
        d,
        np.zeros((3, 3)),
        np.ones(3, bool),
        "",
        {
            "A_x": np.pi * r**2 * np.array([0.5, 1.0, 0.2]),  # meets at step 1; never re-entered
            "A_y": np.zeros(3),
            "A_z": np.zeros(3),
        },
    )
    assert fem_patch_impingement(run, R0).tolist() == [False, False, False]  # A_y = 0: no pair
    run.columns["A_y"][:] = 0.1
    assert fem_patch_impingement(run, R0).tolist() == [False, True, True]


def test_the_definition_that_matches_the_paper_is_found(tmp_path):
    # one 1:1:1 run missing by e = 5.8 / sqrt(3) N on every wall: step_axes = 5.8 N, the
    # paper's value for sy 100, nu 0.3; contact = 3.349 N, pair_force = 6.70 N (1.155 x)
    e = 5.8 / math.sqrt(3)
    run, Fm = make_run((1, 1, 1), [True] * 3, e)
    mat = MaterialRuns(100.0, 0.3, 1e4, R0, KAPPA, (run,), ("1:1:1",), (tmp_path,))
    fit = SimpleNamespace(H=H, consistency="first_order", masks=[Fm > 0])
    table = SimpleNamespace(
        key=(100.0, 0.3), fit=fit, rms_definitions=material_rms_definitions(mat, fit)
    )
    out = compare_with_paper([table])
    assert "step_axes/pooled/model_impingement/without" in out["reproducing"]
    assert not any(k.startswith(("contact/", "pair_force/")) for k in out["reproducing"])
    row = next(r for r in out["rows"] if r["key"] == "contact/pooled/model_impingement/without")
    assert row["ratio"] == pytest.approx(1 / math.sqrt(3), rel=1e-12)
    assert row["paper_rms"] == 5.8
    # 2/sqrt(3) = 1.155 lies outside the window, so the neighbours are told apart
    assert 2 / math.sqrt(3) > 1 + 2 * REPRODUCE_TOL - 1e-3


def test_a_zero_rms_is_no_match(tmp_path):
    # curves equal to the model (e = 0): ours / paper = 0, never a match, and no math error
    run, Fm = make_run((1, 1, 1), [True] * 3, 0.0)
    mat = MaterialRuns(100.0, 0.3, 1e4, R0, KAPPA, (run,), ("1:1:1",), (tmp_path,))
    fit = SimpleNamespace(H=H, consistency="first_order", masks=[Fm > 0])
    rows = material_rms_definitions(mat, fit)
    out = compare_with_paper([SimpleNamespace(key=(100.0, 0.3), fit=fit, rms_definitions=rows)])
    assert out["reproducing"] == [] and out["closest"] is None
