"""Table 1 with the law past impingement and the RMS definitions, end to end from run folders
(fits, table1.json/md, DEM files). Units: mm, N, MPa.

The four Table 1 loadings are FEM-like curves made without the package (extended_reference:
ball-in-box reference before the onset, Eqs. a-c and 6 after, at H = 182.2 MPa, A = 0.65,
b = 0.33, gamma = 0.25);
a uniaxial run (walls z only, the paper's unconfined loading) joins them."""

import json

import numpy as np
import pytest

from extended_reference import (
    A_TRUE,
    B_TRUE,
    GAMMA_TRUE,
    H_TRUE,
    KAPPA,
    R0,
    SHEAR,
    STRAINS,
    YIELD,
    synthetic_run,
)
from sphere_triax.analysis.dem import write_dem_parameters
from sphere_triax.analysis.fits import table1
from sphere_triax.analysis.report import result_dict, write_table1
from sphere_triax.analysis.truncated_sphere import wall_response
from synthetic_runs import write_curves_csv

LOADINGS = ((1, 1, 1), (1, 1, 0.5), (1, 0.5, 0.5), (1, 1, 0.25))
#: STRAINS without 0.26: there 1:0.5:0.5 is past its onset (0.259) and before its
#: impingement (0.271), on the extended law but inside Table 1's fit range (before the model's
#: impingement), which would bias H (182.27 instead of 182.2) and with it A and b
GRID = STRAINS[~np.isclose(STRAINS, 0.26)]


def write_folder(folder, rates, walls, d, F):
    folder.mkdir(parents=True)
    rl = ", ".join(repr(float(v)) for v in rates)
    wl = ", ".join(f'"{w}"' for w in walls)
    (folder / "scene.toml").write_text(
        "[material]\nyield_stress = 100.0\npoisson = 0.3\n"
        f"[loading]\nrates = [{rl}]\nwalls = [{wl}]\n"
    )
    cols = {f"d_{a}": d[:, i] for i, a in enumerate("xyz")}
    cols |= {f"F_{a}": F[:, i] for i, a in enumerate("xyz")}
    write_curves_csv(folder, cols)
    return folder


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    root = tmp_path_factory.mktemp("t1ext")
    dirs = []
    for rates in LOADINGS:
        run = synthetic_run(
            rates,
            H_TRUE,
            A_TRUE,
            B_TRUE,
            np.concatenate([[0.0], GRID]),
            GAMMA_TRUE,
            SHEAR,
            YIELD,
        )
        name = "-".join(f"{v:g}" for v in rates)
        dirs.append(write_folder(root / name, rates, "xyz", run.d, run.F))
    d = np.concatenate([[0.0], GRID])[:, None] * R0 * np.array([0.0, 0.0, 1.0])
    walls = np.array([False, False, True])
    F = np.nan_to_num(wall_response(d, walls, R0, H_TRUE, KAPPA).forces)
    dirs.append(write_folder(root / "uniaxial", (0, 0, 1), "z", d, F))
    res = table1(dirs, n_bootstrap=0, fit_variants=False)
    return res, root


def test_H_A_b_gamma_recovered_from_run_folders(result):
    res, _ = result
    t = res.material(100.0, 0.3)
    assert t.fit.H == pytest.approx(H_TRUE, rel=1e-7)
    assert t.extension["void_amplitude"] == pytest.approx(A_TRUE, rel=1e-5)
    assert t.extension["void_pressure_scale"] == pytest.approx(B_TRUE, rel=1e-5)
    assert t.extension["gamma"] == pytest.approx(GAMMA_TRUE, rel=1e-4)
    assert t.extension["target_met"] is True  # the synthetic curve is the law itself
    by_name = {r["name"]: r for r in t.extension["runs"]}
    assert by_name["1:1:1"]["n_past_steps"] >= 5
    # the onset per loading: before impingement where the curves cross, at it on 1:1:0.25
    assert by_name["1:1:1"]["onset_rule"] == "crossing"
    assert by_name["1:1:1"]["onset_strain"] < by_name["1:1:1"]["impingement_strain"]
    assert by_name["1:1:0.25"]["onset_rule"] == "impingement"
    assert by_name["1:1:0.25"]["onset_strain"] == by_name["1:1:0.25"]["impingement_strain"]
    # the constant-H law past impingement is far off (or has no root) on these curves
    c = by_name["1:0.5:0.5"]["past"]["constant_H"]
    assert c["n_unsolved"] > 0 or c["max_rel_error"] > 0.05
    # the unconfined run is not a Table 1 run: kept apart, with no extension row
    assert "0:0:1 (walls z)" not in by_name
    assert t.unconfined.loadings == ("0:0:1 (walls z)",)


def test_rms_definitions_with_and_without_the_uniaxial_run(result):
    res, _ = result
    data = result_dict(res)
    rows = {r["key"]: r for r in data["rms_definitions"]["rows"]}
    base = rows["contact/pooled/model_impingement/without"]
    withu = rows["contact/pooled/model_impingement/with"]
    assert (base["n_runs"], withu["n_runs"]) == (4, 5)
    # the uniaxial run's points (z wall, every loaded step) are added
    assert withu["n_points"] - base["n_points"] == len(GRID)
    assert base["paper_rms"] == 5.8 and base["ratio"] == pytest.approx(base["rms"] / 5.8)
    assert "no stages.json" in rows["contact/pooled/fem_stage4/without"]["note"]
    assert len(rows) == 120


def test_files_carry_both(result, tmp_path):
    res, _ = result
    paths = write_table1(res, tmp_path)
    md = paths["md"].read_text()
    assert "## Which RMS did the paper report?" in md
    assert "## Past impingement: the extended law" in md
    json.loads(paths["json"].read_text())
    (dem,) = write_dem_parameters(res, tmp_path)
    x = json.loads(dem.read_text())["past_impingement"]
    assert x["calibrated"] and x["void_amplitude"] == pytest.approx(A_TRUE, rel=1e-5)
    assert x["void_pressure_scale"] == pytest.approx(B_TRUE, rel=1e-5)
    assert "p(J) = kappa/2 (1/J - J)" in x["law"] and "recorded once" in x["law"]
    # the extended law is valid from the earliest onset (1:1:1's crossing, before impingement)
    per = x["validity"]["per_loading"]
    assert x["validity"]["strain_from"] == per["1:1:1"]["onset_strain"]
    assert x["validity"]["strain_from"] == min(v["onset_strain"] for v in per.values())
    lims = res.material(100.0, 0.3).limits
    assert x["validity"]["strain_from"] < min(lim["strain"] for lim in lims if lim["strain"])
    assert "| onset strain (rule) |" in md
    assert x["validity"]["strain_to_calibrated"] == pytest.approx(GRID[-1])
