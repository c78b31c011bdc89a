"""Tests of Table 1 (fits per material, files, Fig. 3, DEM parameters). Units: mm, N, MPa.

The run folders are synthetic: scene.toml text plus curves made at a known H by the
independent reference (tests/analysis/independent_model.py: ball inside the box of the walls,
volume and contact areas integrated numerically, R by brentq; no package code), so every fitted
number has a target the package did not make.  Each curve ends where the reference loses its
root (like an FEM run that stops).  Curves are written with 17 significant digits (float64
round trip is exact) and the reference's forces are exact to ~1e-12 N, hence noise-free fits
can only be off by that and the optimiser's termination (xtol = ftol = 1e-12 in hardness_fit):
rel 1e-8 on H leaves four orders of margin (see test_fit_independent.py).
"""

import functools
import json
import math
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

import independent_model as ref
from sphere_triax.analysis.table1 import (
    FIT_RANGE_NOTE,
    PAPER_TABLE1,
    collect_runs,
    plot_fig3,
    table1,
    write_dem_parameters,
    write_table1,
)
from sphere_triax.analysis.truncated_sphere import bulk_modulus
from synthetic_runs import write_curves_csv
from table1_files import check_table1_files

R0 = 0.5
E = 10000.0
# (sy, nu) -> H used to generate the curves: the paper's Table 1 values
H_TRUE = {(100.0, 0.3): 182.2, (200.0, 0.4): 353.4}
RATES = [(1.0, 1.0, 1.0), (1.0, 1.0, 0.5), (1.0, 0.5, 0.5), (1.0, 0.0, 0.0)]
LABELS = ["1:1:1", "1:1:0.5", "1:0.5:0.5", "1:0:0"]
STRAINS = np.linspace(0.0, 0.3, 61)
CURVE_COLUMNS = ("step", "time", "d_x", "d_y", "d_z", "F_x", "F_y", "F_z", "newton_its")
REL_H = 1e-8  # see the module docstring
FILES = ["table1.json", "table1.md", "table1_points.json"]  # write_table1's, sorted
# the paper's numbers as transcribed in the shared folder beside the repository (../shared)
PAPER_VALUES = Path(__file__).resolve().parents[2] / ".." / "shared" / "paper" / "values.toml"


def scene_text(sy, nu, rates, walls=None, radius=None, young=None):
    text = "[material]\n"
    if sy is not None:
        text += f"yield_stress = {sy!r}\n"
    text += f"poisson = {nu!r}\n"
    if young is not None:
        text += f"young = {young!r}\n"
    if radius is not None:
        text = f"[particle]\nradius = {radius!r}\n" + text
    text += f"[loading]\nrates = [{', '.join(repr(float(r)) for r in rates)}]\n"
    if walls is not None:
        text += "walls = [" + ", ".join(f'"{w}"' for w in walls) + "]\n"
    return text


@functools.cache
def _reference_curves(H, nu, rates, walls, radius, n_steps):
    strains = STRAINS[:n_steps]
    d = strains[:, None] * radius * np.asarray(rates, float) / max(rates)
    R, F, impinged = ref.curves(d, walls, radius, H, bulk_modulus(E, nu))
    keep = np.logical_and.accumulate(np.all(np.isfinite(F), axis=1))  # the run "stops"
    return d[keep], F[keep], impinged[keep]


def model_curves(H, nu, rates, walls=(True, True, True), radius=R0, n_steps=STRAINS.size):
    """d (steps, 3) proportional to the rates, F from the independent reference."""
    d, F, _ = _reference_curves(H, nu, tuple(rates), tuple(walls), radius, n_steps)
    return d.copy(), F.copy()


def reference_points(H, nu, rates):
    """Fit points the reference implies: every wall with F > 0 at every step before its
    first impingement (the package adds contacts active in its model: the same set)."""
    _, F, impinged = _reference_curves(H, nu, tuple(rates), (True,) * 3, R0, STRAINS.size)
    before = ~np.logical_or.accumulate(impinged)
    return int(np.sum((F > 0) & before[:, None]))


def write_run(folder, sy, nu, rates, H, fmt="csv", minimal=False, **scene_kw):
    folder.mkdir(parents=True)
    (folder / "scene.toml").write_text(scene_text(sy, nu, rates, **scene_kw))
    walls = tuple(a in (scene_kw.get("walls") or "xyz") for a in "xyz")
    d, F = model_curves(H, nu, rates, walls=walls, radius=scene_kw.get("radius") or R0)
    n = d.shape[0]
    cols = {
        "step": np.arange(n, dtype=float),
        "time": STRAINS[:n] * R0,
        "d_x": d[:, 0],
        "d_y": d[:, 1],
        "d_z": d[:, 2],
        "F_x": F[:, 0],
        "F_y": F[:, 1],
        "F_z": F[:, 2],
        "newton_its": np.full(n, 3.0),
    }
    if minimal:  # what another code might write: only the six required columns
        cols = {k: cols[k] for k in ("d_x", "d_y", "d_z", "F_x", "F_y", "F_z")}
    if fmt == "h5":
        with h5py.File(folder / "curves.h5", "w") as f:
            for k, v in cols.items():
                f.create_dataset(k, data=v)
    else:
        write_curves_csv(folder, cols)
    return folder


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """4 loadings x 2 materials; sy=100 as curves.h5 only, sy=200 as curves.csv only."""
    root = tmp_path_factory.mktemp("table1")
    dirs = []
    for (sy, nu), H in H_TRUE.items():
        fmt = "h5" if sy == 100.0 else "csv"
        for rates, label in zip(RATES, LABELS, strict=True):
            name = f"sy{sy:g}_nu{nu:g}_{label.replace(':', '-')}"
            dirs.append(write_run(root / name, sy, nu, rates, H, fmt=fmt))
    result = table1(dirs, loading_sets={"triaxial only": ["1:1:1"]}, n_bootstrap=20, seed=1)
    return root, dirs, result


# ------------------------------------------------------------------------------ collect
def test_collect_runs_groups_by_material(dataset):
    _, dirs, _ = dataset
    groups = collect_runs(dirs)
    assert list(groups) == sorted(H_TRUE)
    for key, g in groups.items():
        assert g.key == key and g.R0 == R0 and g.young == E
        assert g.kappa == pytest.approx(E / (3 * (1 - 2 * g.poisson)), rel=1e-15)
        assert [r.name for r in g.runs] == LABELS  # unique labels: no folder suffix
        assert all(r.walls.tolist() == [True] * 3 for r in g.runs)
        n_steps = [model_curves(H_TRUE[key], key[1], rates)[0].shape[0] for rates in RATES]
        assert [r.d.shape for r in g.runs] == [(n, 3) for n in n_steps]
    # h5 group and csv group both carry the model's forces exactly (17-digit round trip)
    d, F = model_curves(H_TRUE[(200.0, 0.4)], 0.4, RATES[1])
    np.testing.assert_array_equal(groups[(200.0, 0.4)].runs[1].F, F)


def test_run_without_yield_stress_is_rejected_by_name(tmp_path):
    good = write_run(tmp_path / "plastic", 100.0, 0.3, RATES[0], 182.2)
    bad = write_run(tmp_path / "elastic_run_42", None, 0.3, RATES[0], 182.2)
    with pytest.raises(ValueError, match="yield_stress") as exc:
        collect_runs([good, bad])
    assert str(bad) in str(exc.value)
    with pytest.raises(ValueError, match="elastic_run_42"):
        table1([bad], n_bootstrap=0)


def test_mixed_radius_or_young_in_one_material_is_rejected(tmp_path):
    a = write_run(tmp_path / "a", 100.0, 0.3, RATES[0], 182.2)
    b = write_run(tmp_path / "b", 100.0, 0.3, RATES[1], 182.2, radius=0.6)
    c = write_run(tmp_path / "c", 100.0, 0.3, RATES[2], 182.2, young=2e4)
    with pytest.raises(ValueError, match="particle radius"):
        collect_runs([a, b])
    with pytest.raises(ValueError, match="Young"):
        collect_runs([a, c])
    # a different yield stress is a different material: no conflict
    d = write_run(tmp_path / "d", 200.0, 0.3, RATES[1], 349.4, radius=0.6)
    assert len(collect_runs([a, d])) == 2


def test_csv_only_minimal_columns_and_labels(tmp_path):
    run = write_run(tmp_path / "other_code", 100.0, 0.3, (1.0, 1.0, 0.5), 182.2, minimal=True)
    # the uniaxial run is made at another H: it must stay out of the table's fit
    uni = write_run(tmp_path / "uni", 100.0, 0.3, (0.0, 0.0, 1.0), 150.0, walls=["z"])
    again = write_run(tmp_path / "again", 100.0, 0.3, (1.0, 1.0, 0.5), 182.2, minimal=True)
    assert not (run / "curves.h5").exists()
    g = collect_runs([run, uni, again])[(100.0, 0.3)]
    assert g.loadings == ("1:1:0.5", "0:0:1 (walls z)", "1:1:0.5")
    # repeated loading label: the folder name disambiguates the run names
    assert [r.name for r in g.runs] == [
        "1:1:0.5 [other_code]",
        "0:0:1 (walls z)",
        "1:1:0.5 [again]",
    ]
    assert g.runs[1].walls.tolist() == [False, False, True]
    res = table1([run, uni, again], n_bootstrap=0)
    t = res.material(100.0, 0.3)
    assert t.fit.H == pytest.approx(182.2, rel=REL_H)
    # the unconfined run is kept apart: one confined loading (no leave-one-loading-out),
    # two runs of it (leave-one-run-out), and a refit over all three runs in between
    assert t.material.loadings == ("1:1:0.5", "1:1:0.5")
    assert t.unconfined.loadings == ("0:0:1 (walls z)",)
    assert t.sensitivity["leave_one_out"] == []
    assert len(t.sensitivity["leave_one_run_out"]) == 2
    assert 150.0 < t.fit_with_unconfined.H < 182.2 * (1 - 1e-3)
    # the 'with uniaxial' RMS adds the uniaxial residuals at the table's H: not 0, as without
    rows = {d["key"]: d for d in t.rms_definitions}
    assert rows["contact/pooled/model_impingement/without"]["rms"] < 1e-6
    assert rows["contact/pooled/model_impingement/with"]["rms"] > 1.0
    assert rows["contact/pooled/model_impingement/with"]["n_runs"] == 3


# ---------------------------------------------------------------------------- the table
def test_table1_recovers_known_hardness_per_material(dataset):
    _, _, result = dataset
    assert [t.key for t in result.materials] == sorted(H_TRUE)
    for t in result.materials:
        H = H_TRUE[t.key]
        f = t.fit
        assert f.H == pytest.approx(H, rel=REL_H)
        # residuals of a noise-free fit: forces <= ~150 N times rel. error 1e-10 in H
        assert f.rms < 1e-6
        assert f.points_converged
        assert f.n_points == int(f.n_points_per_run.sum()) and f.n_points_per_run.size == 4
        assert np.all(f.rms_per_run < 1e-6)
        # the global RMS is the point-weighted mean of the per-loading mean squares
        assert f.rms**2 == pytest.approx(
            np.sum(f.n_points_per_run * f.rms_per_run**2) / f.n_points, rel=1e-6, abs=1e-24
        )
        assert f.ci_jacobian[0] <= H * (1 + REL_H) and f.ci_jacobian[1] >= H * (1 - REL_H)
        # every bootstrap resample is noise-free as well -> the interval collapses onto H
        assert f.ci_bootstrap == pytest.approx((H, H), rel=REL_H)
        assert t.paper == {"H": H, "rms": dict(((a, b), r) for a, b, _, r in PAPER_TABLE1)[t.key]}
        assert t.rel_diff()["H"] == pytest.approx(0.0, abs=REL_H)
        # leave-one-loading-out on noise-free data: every subset gives the same H
        s = t.sensitivity
        assert [e["left_out"] for e in s["leave_one_out"]] == LABELS
        assert s["H_min"] == pytest.approx(H, rel=REL_H)
        assert s["H_max"] == pytest.approx(H, rel=REL_H)
        assert "leave_one_run_out" not in s  # one run per loading
        (alt,) = s["alternative_sets"]
        assert alt["label"] == "triaxial only" and alt["H"] == pytest.approx(H, rel=REL_H)
        assert alt["n_points"] == f.n_points_per_run[0]


def test_consistency_and_variant_comparison(dataset):
    _, _, result = dataset
    for t in result.materials:
        H = H_TRUE[t.key]
        h = H / t.material.kappa
        fo, ex = t.fit_first_order, t.fit_exact
        assert fo is t.fit and fo.H == pytest.approx(H, rel=REL_H)
        # Curves from the first-order model; the exact radius is smaller for the same H
        # (g_exact - g_first = eps^2 + ... >= 0), so the exact fit needs a larger H.  The
        # dropped term is O((H/kappa)^2): 0 < dH/H < 3 h^2 (h^2 = 4.8e-4 / 4.5e-4 here).
        rel = (ex.H - fo.H) / fo.H
        assert 0.0 < rel < 3 * h**2
        assert ex.rms > fo.rms  # the exact model cannot follow first-order curves exactly
        # variant, shape free: H_inf (a exp(-b delta/R0) + 1) contains the constant (a=0 or
        # b=0), so it reproduces the curves; the MDR shape (1.75, 4.4) cannot (H would fall
        # by a factor (1 + 1.75) / (1 + 1.75 exp(-4.4 * 0.3)) = 1.7 over the fitted range).
        vf, vx = t.variant_free, t.variant_fixed
        assert vf.free == ("H_inf", "a", "b") and vx.free == ("H_inf",)
        assert (vx.a, vx.b) == (1.75, 4.4)
        assert vf.rms < 1e-6
        assert vf.H_inf * (1 + vf.a * math.exp(-vf.b * 0.1)) == pytest.approx(H, rel=1e-6)
        assert vx.rms > 1e3 * max(vf.rms, 1e-9)
        assert t.variant_errors == {}


def test_sensitivity_to_a_deviating_loading(tmp_path):
    """One loading made with 1.1 H: leaving it out gives H, every other subset more."""
    dirs = []
    for rates, label in zip(RATES, LABELS, strict=True):
        H = 1.1 * 182.2 if label == "1:0:0" else 182.2
        dirs.append(write_run(tmp_path / label.replace(":", "-"), 100.0, 0.3, rates, H))
    t = table1(dirs, n_bootstrap=0, fit_variants=False).materials[0]
    s = t.sensitivity
    # forces are ~ proportional to H, so a fit is a weighted mean of 182.2 and 200.4
    assert s["left_out_at_min"] == "1:0:0"
    assert s["H_min"] == pytest.approx(182.2, rel=REL_H)
    assert 182.2 < t.fit.H < 1.1 * 182.2
    # dropping a correct loading raises the deviating loading's weight: H above the full fit
    assert t.fit.H < s["H_max"] < 1.1 * 182.2
    assert s["left_out_at_max"] != "1:0:0"
    # the deviating loading shows in its per-loading RMS
    assert np.argmax(t.fit.rms_per_run) == LABELS.index("1:0:0")


def test_unknown_loading_set_is_rejected(dataset):
    _, dirs, _ = dataset
    with pytest.raises(ValueError, match="2:1:1"):
        table1(dirs[:4], loading_sets=[["1:1:1", "2:1:1"]], n_bootstrap=0)


def test_paper_table_constant_matches_values_toml():
    if not PAPER_VALUES.exists():  # a clone without the shared folder beside it
        pytest.skip(f"paper values not available at {PAPER_VALUES}")
    rows = tomllib.loads(PAPER_VALUES.read_text())["table1"]["rows"]
    assert [list(r) for r in PAPER_TABLE1] == rows


# ------------------------------------------------------------------------------- files
def test_write_table1_json_and_markdown(dataset, tmp_path):
    _, dirs, result = dataset
    paths = write_table1(result, tmp_path / "out")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == FILES
    assert paths["json"].name == "table1.json" and paths["md"].name == "table1.md"
    assert paths["points"].name == "table1_points.json"

    def no_nan(x):
        raise AssertionError(f"non-JSON constant {x}")

    data = json.loads(paths["json"].read_text(), parse_constant=no_nan)
    assert data["run_dirs"] == [str(d) for d in dirs]
    assert data["notes"][0] == FIT_RANGE_NOTE
    for m, t in zip(data["materials"], result.materials, strict=True):
        assert (m["yield_stress"], m["poisson"]) == t.key
        assert m["H"] == t.fit.H and m["rms"] == t.fit.rms and m["n_points"] == t.fit.n_points
        assert m["paper"]["H"] == H_TRUE[t.key] and m["n_loadings"] == 4
        assert [r["name"] for r in m["runs"]] == LABELS
        # against what the file's readers need, from sources the fit did not make: the H the
        # curves were made with, and the point count the reference implies
        assert m["H"] == pytest.approx(H_TRUE[t.key], rel=REL_H) and m["rms"] < 1e-6
        ref_points = [reference_points(H_TRUE[t.key], t.key[1], rates) for rates in RATES]
        assert [r["n_points"] for r in m["runs"]] == ref_points
        assert m["n_points"] == sum(ref_points)
        assert [r["n_points"] for r in m["runs"]] == t.fit.n_points_per_run.tolist()
        assert m["ci_bootstrap"] == list(t.fit.ci_bootstrap)
        assert m["variant"]["shape_fixed_mdr"]["rms"] == t.variant_fixed.rms
        assert m["variant"]["shape_free"]["rms"] == t.variant_free.rms
        cc = m["consistency_comparison"]
        assert cc["exact"]["H"] == t.fit_exact.H and cc["first_order"]["H"] == t.fit.H
        assert len(m["sensitivity"]["leave_one_out"]) == 4

    md = paths["md"].read_text()
    header = (
        "| sy (MPa) | nu | H ours (MPa) | H paper (MPa) | rel diff H | RMS ours (N) "
        "| RMS paper (N) | variant RMS fixed/free (N) | n loadings | n points |"
    )
    assert header in md
    for t in result.materials:
        sy, nu = t.key
        paper_rms = {(a, b): r for a, b, _, r in PAPER_TABLE1}[t.key]
        row = (
            f"| {sy:g} | {nu:g} | {H_TRUE[t.key]:.1f} | {H_TRUE[t.key]:.1f} | +0.00 % "
            f"| 0.00 | {paper_rms:.1f} | {t.variant_fixed.rms:.2f}/0.00 | 4 | {t.fit.n_points} |"
        )
        assert row in md, row
        assert f"## sy = {sy:g} MPa, nu = {nu:g}" in md
    assert md.count("- sensitivity (leave one loading out): H in [") == 2
    assert md.count("- sensitivity (set triaxial only): H = ") == 2
    assert (
        "all active contacts, all loadings, all steps before the model's contact impingement" in md
    )
    # rewriting replaces the files in place and leaves no temporary files behind
    write_table1(result, tmp_path / "out")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == FILES


def test_table1_json_is_per_material_and_the_rows_are_in_table1_points_json(dataset, tmp_path):
    """table1.json under its size bound (the one-file layout above it), the moved rows in
    table1_points.json with the values of the result in memory (tests/table1_files.py)."""
    _, _, result = dataset
    write_table1(result, tmp_path / "out")
    table, points = check_table1_files(result, tmp_path / "out")
    assert len(points["rms_definitions"]["rows"]) == 120 * len(result.materials)


def test_fig3_png(dataset, tmp_path):
    _, dirs, result = dataset
    info = plot_fig3(result, tmp_path / "fig" / "fig3.png")
    png = tmp_path / "fig" / "fig3.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert sorted(p.name for p in png.parent.iterdir()) == ["fig3.png"]  # no temp file left
    assert info["material"] == [100.0, 0.3] and info["H"] == result.materials[0].fit.H
    assert [e["name"] for e in info["loadings"]] == LABELS
    assert all(e["main_axis"] == "x" for e in info["loadings"])  # x is the fastest wall
    # impingement within the data for the three triaxial loadings, not for the closed die 1:0:0
    lims = [e["impingement_strain"] for e in info["loadings"]]
    assert lims[3] is None
    # where the reference's contact patches first touch (bisection to 1e-13; the package
    # bisects its own model to 1e-12 of a step, at an H within 1e-8 of the true one)
    kappa = bulk_modulus(E, 0.3)
    for s, rates in zip(lims[:3], RATES[:3], strict=True):
        s_ref = ref.impingement_strain(rates, (1, 1, 1), R0, 182.2, kappa, s_hi=STRAINS[-1])
        assert s == pytest.approx(s_ref, abs=1e-9)
    # another group, from run folders (H fitted inside), and an unknown group
    other = plot_fig3(dirs, tmp_path / "fig3b.png", material=(200.0, 0.4))
    assert other["H"] == pytest.approx(353.4, rel=REL_H)
    assert (tmp_path / "fig3b.png").stat().st_size > 10_000
    with pytest.raises(KeyError, match="sy=300"):
        plot_fig3(result, tmp_path / "x.png", material=(300.0, 0.3))


# --------------------------------------------------------------------- DEM parameters
def dem_radius(r, R0_, h):
    """Independent implementation of the file's 'law' text (first order, Eqs. 8-12)."""
    r = np.asarray(r, float)
    act = r < R0_
    for _ in range(r.size + 2):
        n = int(act.sum())
        S1, S3 = r[act].sum(), (r[act] ** 3).sum()
        if n == 0:
            R = R0_
        elif n == 2:
            R = math.sqrt((4 * R0_**3 + (1 + h) * S3) / ((3 + h) * S1))
        elif n > 2:
            A = (3 + h) * S1 / (6 * (n - 2))
            B = (4 * R0_**3 + (1 + h) * S3) / (4 * (n - 2))
            if not 0.0 <= B / A**3 <= 2.0:
                return math.nan
            R = A * (2 * math.cos((math.acos(B / A**3 - 1) + math.pi) / 3) + 1)
        else:
            raise AssertionError("n = 1 does not occur between pairs of walls")
        new = r < R
        if np.array_equal(new, act):
            return R
        act = new
    return math.nan


def dem_wall_forces(p, d):
    """Per-wall forces of a particle between 3 wall pairs from the DEM file alone."""
    r_axis = p["R0"] - np.asarray(d, float)
    r = np.repeat(r_axis, 2)  # every contact listed separately: +x, -x, +y, -y, +z, -z
    R = dem_radius(r, p["R0"], p["H"] / p["kappa"])
    return np.where(r_axis < R, p["H"] * math.pi * (R**2 - r_axis**2), 0.0), R, r_axis


def impinged(R, r_axis):
    # perpendicular contacts touch once r_i^2 + r_j^2 <= R^2 (law text, item 5)
    return any(r_axis[i] ** 2 + r_axis[j] ** 2 <= R**2 for i, j in ((0, 1), (0, 2), (1, 2)))


def test_dem_parameters_round_trip_and_reproduce_forces(dataset, tmp_path):
    _, _, result = dataset
    paths = write_dem_parameters(result, tmp_path)
    assert [p.name for p in paths] == ["dem_sy100_nu0.3.json", "dem_sy200_nu0.4.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [p.name for p in paths]
    for path, t in zip(paths, result.materials, strict=True):
        p = json.loads(path.read_text())
        sy, nu = t.key
        assert (p["R0"], p["E"], p["nu"], p["yield_stress"]) == (R0, E, nu, sy)
        assert p["kappa"] == t.material.kappa and p["H"] == t.fit.H
        assert p["H_ci"]["jacobian"] == list(t.fit.ci_jacobian)
        assert p["H_ci"]["bootstrap"] == list(t.fit.ci_bootstrap)
        assert p["consistency"] == "first_order"
        v = p["hardness_variant"]["shape_free"]
        assert (v["H_inf"], v["a"], v["b"]) == (
            t.variant_free.H_inf,
            t.variant_free.a,
            t.variant_free.b,
        )
        assert p["hardness_variant"]["shape_fixed_mdr"]["a"] == 1.75
        assert "Eq. 12" in p["law"] and "F_i = H pi (R^2 - r_i^2)" in p["law"]
        assert p["provenance"]["run_dirs"] == [str(d) for d in t.material.run_dirs]
        assert p["provenance"]["package_version"] == result.version
        val = p["validity"]
        assert val["strain_max_fitted"] == pytest.approx(t.fitted_strain_max, rel=1e-15)
        per = val["model_limit_per_loading"]
        assert list(per) == LABELS and val["strain_min_model_limit"] == min(per.values())

        # the file alone reproduces the curves at every step before impingement (same
        # equations, only round-off apart: rel 1e-9 of forces up to ~500 N)
        H = H_TRUE[t.key]
        for rates in RATES:
            d, F = model_curves(H, nu, rates)
            for dk, Fk in zip(d, F, strict=True):
                Fd, R, r_axis = dem_wall_forces(p, dk)
                if not np.isfinite(R) or impinged(R, r_axis):
                    break
                np.testing.assert_allclose(Fd, Fk, rtol=1e-9, atol=1e-9)

        # 1:1:1 limit by bisection on the file's law (strain s: r = R0 (1 - s) on all axes);
        # both bisections stop at 1e-12 of an interval ~0.01 wide -> agreement to 1e-9
        lo, hi = 0.0, 0.3
        while hi - lo > 1e-13:
            mid = 0.5 * (lo + hi)
            _, R, r_axis = dem_wall_forces(p, [mid * R0] * 3)
            lo, hi = (mid, hi) if np.isfinite(R) and not impinged(R, r_axis) else (lo, mid)
        assert per["1:1:1"] == pytest.approx(lo, abs=1e-9)


def test_rms_note_states_the_formula(dataset):
    _, _, result = dataset
    notes = " ".join(result.notes)
    assert "RMS = sqrt(mean((F_model - F_FEM)^2))" in notes, notes


def test_fig3_fills_every_tied_most_deformed_contact(dataset, tmp_path, monkeypatch):
    # 1:1:1 has three walls with the largest final d, 1:1:0.5 two, 1:0.5:0.5 and 1:0:0 one:
    # every one of them is drawn with filled symbols (and a solid model line).
    from matplotlib.axes import Axes

    _, _, result = dataset
    calls = []
    plot = Axes.plot

    def recording_plot(self, *args, **kw):
        calls.append(kw)
        return plot(self, *args, **kw)

    monkeypatch.setattr(Axes, "plot", recording_plot)
    info = plot_fig3(result, tmp_path / "fig3.png")
    fem = [c for c in calls if c.get("linestyle") == "none" and c.get("marker") != "*"]
    fem = [c for c in fem if "markerfacecolor" in c]
    filled = [sum(c["markerfacecolor"] == f"C{k}" for c in fem) for k in range(len(LABELS))]
    assert filled == [3, 2, 1, 1]
    solid = [
        sum(c.get("linestyle") == "-" and c["color"] == f"C{k}" for c in calls) for k in range(4)
    ]
    assert solid == [3, 2, 1, 1]
    assert [e["main_axes"] for e in info["loadings"]] == ["xyz", "xy", "x", "x"]


# ------------------------------------------------------------------ order and ranks
def test_fit_does_not_depend_on_the_order_of_the_folders(tmp_path):
    """The bootstrap resamples whole runs: with one loading made at 1.1 H the resamples
    differ, and the folders given in reverse order must give the same interval (runs are
    resampled in name order), while the report keeps the order given."""
    dirs = []
    for rates, label in zip(RATES, LABELS, strict=True):
        H = 1.1 * 182.2 if label == "1:0.5:0.5" else 182.2
        dirs.append(write_run(tmp_path / label.replace(":", "-"), 100.0, 0.3, rates, H))
    forward = table1(dirs, n_bootstrap=30, seed=3, fit_variants=False).materials[0]
    backward = table1(dirs[::-1], n_bootstrap=30, seed=3, fit_variants=False).materials[0]
    lo, hi = forward.fit.ci_bootstrap
    assert hi > lo * 1.01  # the resamples differ
    # equal to the optimiser's termination (REL_H: the summation order moves the fits by
    # 5e-10 in H and 1.5e-9 in the bootstrap, measured); resampled in the order given, the
    # interval's upper end moved by 1.07 MPa (5e-3)
    assert backward.fit.ci_bootstrap == pytest.approx((lo, hi), rel=REL_H)
    assert np.sort(backward.fit.bootstrap_H) == pytest.approx(
        np.sort(forward.fit.bootstrap_H), rel=REL_H
    )
    assert backward.fit.H == pytest.approx(forward.fit.H, rel=REL_H)
    assert [r.name for r in backward.material.runs] == LABELS[::-1]


def test_materials_shared_between_ranks_give_the_serial_result(dataset, monkeypatch):
    """table1(comm=...) fits each material on one rank (round robin) and every rank gets
    the whole result, equal to the serial fit's (under mpirun -n 2 in CI; on one process
    the single rank fits everything). Two loadings per material keep it cheap."""
    from mpi4py import MPI

    from sphere_triax.analysis import fits

    _, all_dirs, _ = dataset
    dirs = [d for d in all_dirs if d.name.endswith(("_1-1-1", "_1-1-0.5"))]
    options = {"n_bootstrap": 10, "seed": 1, "fit_variants": False}
    serial = table1(dirs, **options)
    comm = MPI.COMM_WORLD
    calls = []
    original = fits._material_table
    monkeypatch.setattr(
        fits, "_material_table", lambda key, *a, **k: calls.append(key) or original(key, *a, **k)
    )
    shared = table1(dirs, comm=comm, **options)
    n = len(serial.materials)
    assert n == 2
    assert comm.allreduce(len(calls)) == n  # each material fitted once, on one rank
    assert len(calls) == len(range(comm.rank, n, comm.size))
    assert [t.key for t in shared.materials] == [t.key for t in serial.materials]
    for a, b in zip(shared.materials, serial.materials, strict=True):
        assert (a.fit.H, a.fit.rms, a.fit.ci_bootstrap) == (b.fit.H, b.fit.rms, b.fit.ci_bootstrap)
        assert a.sensitivity == b.sensitivity


def test_a_failing_material_fails_the_fit_on_every_rank(dataset, monkeypatch):
    """The second material fails (on rank 1 under mpirun -n 2): every rank raises the same
    error, none is left waiting for the others."""
    from mpi4py import MPI

    from sphere_triax.analysis import fits

    _, all_dirs, serial = dataset
    dirs = [d for d in all_dirs if d.name.endswith(("_1-1-1", "_1-1-0.5"))]
    bad = serial.materials[1].key
    original = fits._material_table

    def fail_one(key, *a, **k):
        if key == bad:
            raise ValueError(f"material {key}: no usable points")
        return original(key, *a, **k)

    monkeypatch.setattr(fits, "_material_table", fail_one)
    with pytest.raises(ValueError, match=r"no usable points"):
        table1(dirs, n_bootstrap=0, fit_variants=False, comm=MPI.COMM_WORLD)
