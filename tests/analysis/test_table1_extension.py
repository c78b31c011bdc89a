"""Table 1 with the law past impingement and the RMS definitions, end to end from run folders
(fits, table1.json/md, DEM files). Units: mm, N, MPa.

The four Table 1 loadings are FEM-like curves made without the package (extended_reference:
ball-in-box reference before impingement, Eqs. a-d after, at H = 182.2 MPa, beta = 0.45,
gamma = 0.3);
a uniaxial run (walls z only, the paper's unconfined loading) joins them."""

import json

import numpy as np
import pytest
from extended_reference import (
    BETA_TRUE,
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

LOADINGS = ((1, 1, 1), (1, 1, 0.5), (1, 0.5, 0.5), (1, 1, 0.25))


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
    np.savetxt(
        folder / "curves.csv",
        np.column_stack(list(cols.values())),
        delimiter=",",
        header=",".join(cols),
        comments="",
        fmt="%.17g",
    )
    return folder


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    root = tmp_path_factory.mktemp("t1ext")
    dirs = []
    for rates in LOADINGS:
        run = synthetic_run(
            rates, H_TRUE, BETA_TRUE, np.concatenate([[0.0], STRAINS]), GAMMA_TRUE, SHEAR, YIELD
        )
        name = "-".join(f"{v:g}" for v in rates)
        dirs.append(write_folder(root / name, rates, "xyz", run.d, run.F))
    d = np.concatenate([[0.0], STRAINS])[:, None] * R0 * np.array([0.0, 0.0, 1.0])
    walls = np.array([False, False, True])
    F = np.nan_to_num(wall_response(d, walls, R0, H_TRUE, KAPPA).forces)
    dirs.append(write_folder(root / "uniaxial", (0, 0, 1), "z", d, F))
    res = table1(dirs, n_bootstrap=0, fit_variants=False)
    return res, root


def test_H_and_beta_recovered_from_run_folders(result):
    res, _ = result
    t = res.material(100.0, 0.3)
    assert t.fit.H == pytest.approx(H_TRUE, rel=1e-7)
    assert t.extension["beta"] == pytest.approx(BETA_TRUE, rel=1e-5)
    assert t.extension["gamma"] == pytest.approx(GAMMA_TRUE, rel=1e-4)
    assert t.extension["target_met"] is True  # the synthetic curve is the law itself
    by_name = {r["name"]: r for r in t.extension["runs"]}
    assert by_name["1:1:1"]["n_past_steps"] >= 5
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
    assert withu["n_points"] - base["n_points"] == len(STRAINS)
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
    assert x["calibrated"] and x["beta"] == pytest.approx(BETA_TRUE, rel=1e-5)
    assert "p(J) = kappa/2 (1/J - J)" in x["law"]
    lims = res.material(100.0, 0.3).limits
    assert x["validity"]["strain_from"] == pytest.approx(
        min(lim["strain"] for lim in lims if lim["strain"] is not None)
    )
    assert x["validity"]["strain_to_calibrated"] == pytest.approx(STRAINS[-1])
