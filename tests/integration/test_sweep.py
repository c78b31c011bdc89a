"""`sphere-triax study SWEEP.toml`: a two-point sweep on a tiny mesh, run in two parts and
rerun; its table, JSON and plot checked against the runs' own curves.csv; the reference,
error and Pareto rules against hand-made data; bad sweep files and options.

The numbers the table must hold are recomputed here from the run folders (curves.csv,
sweep.json) with the definitions of the README, not taken from the code under test; the
reference rule is checked on synthetic forces that are exactly first order in the step, so
the extrapolation must return the exact limit."""

from __future__ import annotations

import contextlib
import io
import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from conftest import VENV_BIN, mpirun, ours
from sphere_triax import cli
from sphere_triax.analysis.front import RunResult, build_front, pareto_mask, reference_for
from sphere_triax.analysis.front_report import plot_front
from sphere_triax.analysis.truncated_sphere import bulk_modulus, wall_response
from sphere_triax.runs.ledger import LEDGER, read_ledger, row_scene
from sphere_triax.runs.overrides import point_name
from sphere_triax.sweep import SweepError, load_sweep, select

serial_only = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="runs its own processes")

STRAINS = (0.01, 0.02, 0.03)
TINY = """
[sweep]
strains = [0.01, 0.02, 0.03]

[base]
material = {yield_stress = 100.0, poisson = 0.3}
mesh = {size = 0.15, pole_size = 0.05}

[loadings]
uniaxial = {rates = [0.0, 0.0, 1.0], walls = ["z"]}
"1:1:1" = {rates = [1.0, 1.0, 1.0]}

[[point]]
"stepping.max_strain_increment" = 0.01

[[point]]
name = "fine"
stepping = {max_strain_increment = 0.005}
"""
POINTS = ("de0.01", "fine")
LOADINGS = {"uniaxial": "uniaxial", "1:1:1": "1-1-1"}


def _main(capsys, *args):
    code = cli.main(["study", *map(str, args)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _mtimes(out: Path) -> dict[str, int]:
    return {str(p.relative_to(out)): p.stat().st_mtime_ns for p in out.glob("runs/*/*/run.json")}


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    """The sweep run as a user would: part 1 of 2, then the whole (only the rest runs),
    then again (nothing runs). Returns the folders and what each call printed."""
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("runs its own processes")
    root = tmp_path_factory.mktemp("sweep")
    (root / "tiny.toml").write_text(TINY)
    out, results = root / "out", root / "results"

    def study(*args):
        with contextlib.redirect_stdout(io.StringIO()) as text:
            code = cli.main(["study", str(root / "tiny.toml"), "--out", str(out), *args, "-q"])
        return code, text.getvalue()

    code, stdout = study("--part", "1/2")
    part1 = {"code": code, "md": (out / "front.md").read_text(), "mtimes": _mtimes(out)}
    part1["stdout"] = stdout
    code, stdout = study("--results", str(results))
    whole = {"code": code, "mtimes": _mtimes(out), "stdout": stdout}
    whole["files"] = {n: (out / n).read_bytes() for n in ("front.md", "front.json", "front.png")}
    return {"root": root, "out": out, "results": results, "part1": part1, "whole": whole}


def _curves(out: Path, point: str, loading: str) -> dict[str, np.ndarray]:
    path = out / "runs" / point / LOADINGS[loading] / "curves.csv"
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: data[name] for name in data.dtype.names}


def _at(cols, names):
    rows = [int(np.flatnonzero(np.isclose(cols["strain"], s, atol=1e-9))[0]) for s in STRAINS]
    return np.array([[cols[n][r] for n in names] for r in rows])


def _md_rows(md: str, loading: str) -> dict[str, list[str]]:
    block = md.split(f"\n## {loading}\n", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in block.splitlines():
        if line.startswith("| ") and not line.startswith("| point") and "---" not in line:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows[cells[0]] = cells[1:]
    return rows


def _pct(cell: str) -> float:
    return 0.0 if cell == "0" else float(cell.removesuffix("%").strip()) / 100


def _expected_errors(out, loading):
    """Reference 2 F(0.005) - F(0.01) from curves.csv (1:1:1: its three walls' mean, the
    exact solution's symmetry), errors of both runs, by hand."""
    walls = [2] if loading == "uniaxial" else [0, 1, 2]
    F = {p: _at(_curves(out, p, loading), ("F_x", "F_y", "F_z")) for p in POINTS}
    ref = 2 * F["fine"] - F["de0.01"]
    if loading != "uniaxial":
        ref = np.repeat(ref.mean(axis=1, keepdims=True), 3, axis=1)
    errors = {}
    for p in POINTS:
        rel = F[p][:, walls] / ref[:, walls] - 1
        errors[p] = rel[np.arange(len(rel)), np.argmax(np.abs(rel), axis=1)]
    return ref, errors


# ----------------------------------------------------------------------- running it
@serial_only
def test_parts_and_rerun_skip_finished_runs(sweep_dir, capsys):
    """Part 1/2 runs every second run (the uniaxial ones) and its table lists the others as
    not run; the whole sweep then runs only those (part 1's run.json untouched); a third
    call runs nothing. One untimed warm-up per kind of run (uniaxial, 1:1:1), none when
    nothing runs, and no warm-up folder left."""
    out, p1, whole = sweep_dir["out"], sweep_dir["part1"], sweep_dir["whole"]
    assert p1["code"] == 0 and whole["code"] == 0
    assert p1["stdout"].count("warm-up for") == 1 and "warm-up for de0.01/uniaxial" in p1["stdout"]
    assert whole["stdout"].count("warm-up for") == 1 and "de0.01/1:1:1: forms" in whole["stdout"]
    assert "2 runs made, 2 done earlier" in whole["stdout"]
    assert not list(out.glob(".warm-up*"))
    assert sorted(p1["mtimes"]) == [f"runs/{p}/uniaxial/run.json" for p in sorted(POINTS)]
    assert "runs completed: 2 of 4" in p1["md"]
    assert "Reference: pending" in p1["md"].split("## 1:1:1")[1]
    assert len(whole["mtimes"]) == 4
    for name, mtime in p1["mtimes"].items():
        assert whole["mtimes"][name] == mtime
    code, stdout, _ = _main(capsys, sweep_dir["root"] / "tiny.toml", "--out", out, "-q")
    assert code == 0
    assert "sweep: 0 runs made, 4 done earlier" in stdout and "warm-up" not in stdout
    assert _mtimes(out) == whole["mtimes"]
    assert json.loads((out / "front.json").read_text())["rows"]  # rewritten, still whole


@serial_only
def test_the_ledger_rebuilds_the_front_without_the_run_folders(sweep_dir, tmp_path, capsys):
    """--results writes one ledger row per finished run into RESULTS/ledger.jsonl: its
    scene (equal to the run folder's), the forces at the checked strains (equal to
    curves.csv's, hand-read here) and the cost (equal to sweep.json's); a sweep into a new,
    empty DIR with (a copy of) that RESULTS runs nothing and writes the same table and rows:
    the committed ledger is enough to go on from. A row of another scene is run again."""
    import shutil

    from sphere_triax.scene import load_scene

    out, results = sweep_dir["out"], sweep_dir["results"]
    rows = read_ledger(results / LEDGER)
    assert sorted(rows) == sorted(f"{p}/{lo}" for p in POINTS for lo in LOADINGS)
    for point in POINTS:
        for loading, folder in LOADINGS.items():
            row, run = rows[f"{point}/{loading}"], out / "runs" / point / folder
            assert row_scene(row) == load_scene(run / "scene.toml")
            forces = _at(_curves(out, point, loading), ("F_x", "F_y", "F_z"))
            assert np.array_equal(np.array(row["forces"], float), forces), (point, loading)
            cost = json.loads((run / "sweep.json").read_text())
            assert all(cost[k] == v for k, v in row["cost"].items()), (point, loading)
            assert "files" not in row  # only the [fit] runs keep their files
    assert (results / LEDGER).stat().st_size < 4 * 2000, "a row is about 1.5 kB"
    kept = tmp_path / "results"
    shutil.copytree(results, kept)
    new = tmp_path / "new_out"
    code, stdout, _ = _main(capsys, sweep_dir["root"] / "tiny.toml", "--out", new,
                            "--results", kept, "-q")  # fmt: skip
    assert code == 0, stdout
    assert "sweep: 0 runs made, 4 done earlier" in stdout and "warm-up" not in stdout
    assert not (new / "runs").exists()  # nothing ran into the new DIR
    assert read_ledger(kept / LEDGER) == rows  # and the ledger is left as it was
    before = json.loads((out / "front.json").read_text())
    after = json.loads((new / "front.json").read_text())
    assert after["references"] == before["references"]

    def same(rows):  # the model's wall time is its own evaluation's, timed anew
        return [{k: v for k, v in r.items() if r["kind"] == "fe" or k != "wall_s"} for r in rows]

    assert same(after["rows"]) == same(before["rows"])
    for loading in LOADINGS:
        md_new = _md_rows((new / "front.md").read_text(), loading)
        md_old = _md_rows((out / "front.md").read_text(), loading)
        assert all(md_new[p] == md_old[p] for p in POINTS), loading
    # a row of another scene is not that run: the sweep would run it again
    text = (kept / LEDGER).read_text()
    row = rows["fine/uniaxial"]
    other = json.loads(json.dumps(row))
    other["scene"]["material"]["yield_stress"] = 150.0
    line = json.dumps(row, separators=(",", ":"))
    assert line in text
    (kept / LEDGER).write_text(text.replace(line, json.dumps(other, separators=(",", ":"))))
    code, stdout, _ = _main(capsys, sweep_dir["root"] / "tiny.toml", "--out", new,
                            "--results", kept, "--dry-run")  # fmt: skip
    assert code == 0
    assert "fine/uniaxial: to run" in stdout and "de0.01/uniaxial: done" in stdout


@serial_only
def test_table_holds_the_runs_numbers(sweep_dir):
    """Every row of front.md: the errors recomputed from curves.csv (the finest run's error
    is its Richardson difference F(0.01) - F(0.005) over F_ref, the coarser one twice it),
    Newton iterations = the curves' sum, wall time and memory from sweep.json, 1:1:1's wall
    spread from the curves, the time split adding up, and the header naming machine,
    command and date."""
    out = sweep_dir["out"]
    md = (out / "front.md").read_text()
    assert "command: `sphere-triax study" in md and "written: 20" in md and "cores" in md
    assert "runs completed: 4 of 4" in md
    for loading, folder in LOADINGS.items():
        ref, expected = _expected_errors(out, loading)
        if loading == "uniaxial":
            np.testing.assert_allclose(expected["de0.01"], 2 * expected["fine"], rtol=1e-9)
        else:  # against the wall-averaged reference the identity holds for the walls' mean
            F = {p: _at(_curves(out, p, loading), ("F_x", "F_y", "F_z")) for p in POINTS}
            e = {p: F[p].mean(axis=1) / ref[:, 0] - 1 for p in POINTS}
            np.testing.assert_allclose(e["de0.01"], 2 * e["fine"], rtol=1e-9)
        rows = _md_rows(md, loading)
        assert set(rows) == {"model H=182.2", *POINTS}
        for p in POINTS:
            cells = rows[p]
            printed = [_pct(c) for c in cells[:3]]
            np.testing.assert_allclose(printed, expected[p], atol=5e-5 + 1e-12)
            assert _pct(cells[3]) == pytest.approx(np.max(np.abs(expected[p])), abs=5e-5)
            cols = _curves(out, p, loading)
            cost = json.loads((out / "runs" / p / folder / "sweep.json").read_text())
            assert int(cells[6]) == int(cols["newton_its"].sum()) == cost["newton_iterations"]
            assert float(cells[4]) == pytest.approx(cost["wall_s"], abs=0.05)
            assert float(cells[11]) == pytest.approx(cost["peak_rss_mb"], abs=0.5)
            assert cost["peak_rss_mb"] > 50  # a Python process with DOLFINx loaded
            # the wall spread: 1:1:1's three walls from the curves, none for one wall
            F = _at(cols, ("F_x", "F_y", "F_z"))
            spread = np.max((F.max(axis=1) - F.min(axis=1)) / F.max(axis=1))
            if loading == "1:1:1":
                assert _pct(cells[13]) == pytest.approx(spread, abs=5e-5)
            else:
                assert cells[13] == ""
            t = cost["timings_s"]
            assert cost["assembly_s"] == pytest.approx(t["jacobian"] + t["residual"])
            assert 0 < cost["assembly_s"] < t["snes"]  # the SNES time holds the assemblies
            assert cost["stepping_s"] >= t["snes"] + t["history"]
            assert cost["wall_s"] >= cost["stepping_s"]
            run = json.loads((out / "runs" / p / folder / "run.json").read_text())
            assert run["status"] == "completed" and cost["wall_s"] >= run["wall_time_s"]
        walls = "F_z" if loading == "uniaxial" else "F_x"
        assert f"{walls} {ref[0, 2 if loading == 'uniaxial' else 0]:.3f}" in md


@serial_only
def test_json_rows_pareto_and_model(sweep_dir):
    """front.json: the FE rows' errors equal the hand computation to round-off; the Pareto
    flags are those of a brute-force check of the rows; the analytic model is the cheapest
    row and its error is the truncated-sphere forces (H = 182.2 MPa, the paper's) at the
    runs' wall displacements against the same reference."""
    out = sweep_dir["out"]
    data = json.loads((out / "front.json").read_text())
    assert data["strains"] == list(STRAINS)
    md = (out / "front.md").read_text()
    for loading in LOADINGS:
        ref, expected = _expected_errors(out, loading)
        rows = [r for r in data["rows"] if r["loading"] == loading]
        by_point = {r["point"]: r for r in rows}
        for p in POINTS:
            np.testing.assert_allclose(by_point[p]["errors"], expected[p], rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(data["references"][loading]["forces"], ref, rtol=1e-12)
        # Pareto, brute force over the rows
        for r in rows:
            dominated = any(
                q["wall_s"] <= r["wall_s"]
                and q["max_error"] <= r["max_error"]
                and (q["wall_s"] < r["wall_s"] or q["max_error"] < r["max_error"])
                for q in rows
            )
            assert r["pareto"] == (not dominated)
            assert (_md_rows(md, loading)[r["point"]][-1] == "*") == r["pareto"]
        model = by_point["model H=182.2"]
        assert model["wall_s"] < min(by_point[p]["wall_s"] for p in POINTS)
        assert model["pareto"]
        cols = _curves(out, "fine", loading)
        d = _at(cols, ("d_x", "d_y", "d_z"))
        walls = [False, False, True] if loading == "uniaxial" else [True] * 3
        F = wall_response(d, walls, 0.5, 182.2, float(bulk_modulus(1e4, 0.3))).forces
        moving = [2] if loading == "uniaxial" else [0, 1, 2]
        rel = F[:, moving] / ref[:, moving] - 1
        expected_model = rel[np.arange(3), np.argmax(np.abs(rel), axis=1)]
        np.testing.assert_allclose(model["errors"], expected_model, rtol=1e-9)
    for name, content in sweep_dir["whole"]["files"].items():  # --results: copies
        assert (sweep_dir["results"] / name).read_bytes() == content


@serial_only
def test_plot_is_the_front(sweep_dir):
    """front.png is a real image; the figure drawn from the same rows is log-log with one
    series per loading, the model as a star at its (time, error), and the Pareto line
    through exactly the Pareto rows in order of time."""
    import matplotlib.image

    out = sweep_dir["out"]
    png = matplotlib.image.imread(out / "front.png")
    assert png.ndim == 3 and png.shape[0] > 300 and png.shape[1] > 300
    assert np.unique(png.reshape(-1, png.shape[2]), axis=0).shape[0] > 10  # not blank
    sweep = load_sweep(sweep_dir["root"] / "tiny.toml")
    front = build_front(sweep, out)
    fig = plot_front(front)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    lines = {line.get_label(): line for line in ax.lines}
    for loading in LOADINGS:
        rows = [r for r in front.rows if r.loading == loading]
        model = next(r for r in rows if r.kind == "model")
        star = lines[f"{loading}: {model.point} (analytic)"]
        assert star.get_marker() == "*"
        assert list(star.get_xdata()) == [model.wall_s]
        assert list(star.get_ydata()) == [model.max_error]
        pareto = sorted((r for r in rows if r.pareto), key=lambda r: r.wall_s)
        line = lines[f"{loading}: Pareto front"]
        assert list(line.get_xdata()) == [r.wall_s for r in pareto]
        assert list(line.get_ydata()) == [r.max_error for r in pareto]
        fe = [r for r in rows if r.kind == "fe"]
        drawn = [
            x for k, v in lines.items() if k.startswith(f"{loading}: FE") for x in v.get_xdata()
        ]
        assert sorted(drawn) == sorted(r.wall_s for r in fe)


@serial_only
def test_richardson_point_counts_both_runs(sweep_dir, tmp_path, capsys):
    """A Richardson point at 0.005 runs 0.01 first: its sweep.json counts both runs' Newton
    iterations, the second equal to the plain 0.01 run of the first sweep (the same scene);
    alone in its sweep it is its own reference (error 0 up to round-off)."""
    text = (
        TINY.split("[[point]]")[0].replace('"1:1:1" = {rates = [1.0, 1.0, 1.0]}\n', "")
        + '[[point]]\n"stepping.max_strain_increment" = 0.005\n"stepping.richardson" = true\n'
    )
    (tmp_path / "rich.toml").write_text(text)
    code, _, err = _main(capsys, tmp_path / "rich.toml", "--out", tmp_path / "out", "-q")
    assert code == 0, err
    folder = tmp_path / "out" / "runs" / "de0.005_rich" / "uniaxial"
    cost = json.loads((folder / "sweep.json").read_text())
    plain = json.loads(
        (sweep_dir["out"] / "runs" / "de0.01" / "uniaxial" / "sweep.json").read_text()
    )
    fine_its = int(
        np.genfromtxt(folder / "curves.csv", delimiter=",", names=True)["newton_its"].sum()
    )
    assert cost["newton_iterations_per_run"] == [fine_its, plain["newton_iterations"]]
    assert cost["newton_iterations"] == fine_its + plain["newton_iterations"]
    data = json.loads((tmp_path / "out" / "front.json").read_text())
    row = next(r for r in data["rows"] if r["point"] == "de0.005_rich")
    assert max(abs(e) for e in row["errors"]) < 1e-12
    # rerun: the folder's scene.toml is the scene as given, so it is skipped
    code, stdout, _ = _main(capsys, tmp_path / "rich.toml", "--out", tmp_path / "out", "-q")
    assert code == 0 and "0 runs made, 1 done earlier" in stdout


@pytest.mark.mpi
def test_sweep_refuses_mpi_and_runs_a_point_on_two_ranks(sweep_dir, tmp_path):
    """Under mpirun the sweep command refuses with one line (each run is its own process);
    with --np 2 a run goes on two ranks and gives the serial forces."""
    sweep = sweep_dir["root"] / "tiny.toml"
    exe = str(VENV_BIN / "sphere-triax")
    cmd = [*mpirun(), "-n", "2", exe, "study", str(sweep), "--out", str(tmp_path / "a")]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2
    lines = [ln for ln in ours(p.stderr) if ln.strip()]
    assert len(lines) == 1 and "start a sweep as one process" in lines[0], p.stderr
    cmd = [exe, "study", str(sweep), "--out", str(tmp_path / "b"), "--np", "2",
           "--only", "fine/uniaxial", "-q"]  # fmt: skip
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    cost = json.loads((tmp_path / "b/runs/fine/uniaxial/sweep.json").read_text())
    assert cost["mpi_size"] == 2
    two = _curves(tmp_path / "b", "fine", "uniaxial")["F_z"]
    one = _curves(sweep_dir["out"], "fine", "uniaxial")["F_z"]
    np.testing.assert_allclose(two, one, rtol=1e-8)


# --------------------------------------------------------- the rules, on hand-made data
SYNTH = """
[sweep]
strains = [0.03, 0.06]
[base]
material = {yield_stress = 100.0, poisson = 0.3}
[loadings]
uniaxial = {rates = [0.0, 0.0, 1.0], walls = ["z"]}
[grid]
"mesh.size" = [0.1, 0.05]
"stepping.max_strain_increment" = [0.01, 0.005, 0.0025]
[[point]]
name = "rich"
"mesh.size" = 0.05
"stepping.max_strain_increment" = 0.0025
"stepping.richardson" = true
[[point]]
name = "coarse-tiny-step"
"mesh.size" = 0.1
"stepping.max_strain_increment" = 0.001
"""
F_LIMIT = np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 25.0]])


def _synthetic(sweep, missing=()):
    """Forces exactly first order in the sub-step: F(h) = F* (1 - 2 h)."""
    results = {}
    for run in sweep.runs:
        h = run.scene.stepping.max_strain_increment
        cost = {"status": "completed", "cutbacks": 0}
        est = F_LIMIT.copy() if run.scene.stepping.richardson else None
        res = RunResult(run, None if run.point in missing else cost, F_LIMIT * (1 - 2 * h), est)
        results[run.name] = res
    return results


def test_reference_averages_walls_of_equal_rate(tmp_path):
    """1:1:1's reference is the mean of its three walls, 1:1:0.5's of x and y only (z is its
    own); the spread before averaging is named."""
    from sphere_triax.analysis.front_reference import equal_rate_groups, symmetrised

    text = SYNTH.replace(
        'uniaxial = {rates = [0.0, 0.0, 1.0], walls = ["z"]}',
        '"1:1:1" = {rates = [1.0, 1.0, 1.0]}\n"1:1:0.5" = {rates = [1.0, 1.0, 0.5]}',
    )
    (tmp_path / "s.toml").write_text(text)
    sweep = load_sweep(tmp_path / "s.toml")
    skew = np.array([[9.0, 10.0, 11.0], [24.0, 25.0, 26.0]])
    results = {}
    for run in sweep.runs:
        cost = {"status": "completed", "wall_s": 1.0, "cutbacks": 0, "newton_iterations": 1}
        h = run.scene.stepping.max_strain_increment
        est = skew.copy() if run.scene.stepping.richardson else None
        results[run.name] = RunResult(run, cost, skew * (1 - 2 * h), est)
    ref = reference_for(sweep, "1:1:1", results)
    np.testing.assert_allclose(ref.forces, [[10.0] * 3, [25.0] * 3], rtol=1e-13)
    assert "averaged over the walls of equal rate (x, y, z)" in ref.how
    assert "up to 18.18 %" in ref.how  # (11 - 9) / 11
    ref = reference_for(sweep, "1:1:0.5", results)
    np.testing.assert_allclose(ref.forces, [[9.5, 9.5, 11.0], [24.5, 24.5, 26.0]], rtol=1e-13)
    one = next(r for r in sweep.runs if r.loading == "1:1:0.5").scene
    assert equal_rate_groups(one) == [[0, 1]]
    np.testing.assert_array_equal(symmetrised(skew, one)[:, 2], skew[:, 2])


def test_reference_extrapolates_the_finest_mesh_exactly(tmp_path):
    """The anchor is the finest mesh (0.05), not the smallest step (0.001 on 0.1 mm); its
    two finest sub-step sequences (12 per interval from 'rich' and h0.05_de0.0025, 6 from
    the 2h run of 'rich'; 24 and 12 in all) extrapolate to F* exactly; three sequences in
    ratio 2 give the observed order 1. Without the Richardson point the pair 0.0025/0.005
    does the same; without 0.005 too, 0.0025 and 0.01 (ratio 4) still give F*."""
    (tmp_path / "s.toml").write_text(SYNTH)
    sweep = load_sweep(tmp_path / "s.toml")
    ref = reference_for(sweep, "uniaxial", _synthetic(sweep))
    np.testing.assert_allclose(ref.forces, F_LIMIT, rtol=1e-13)
    assert "mesh 0.05 mm" in ref.how and "(24 and 12 sub-steps)" in ref.how
    np.testing.assert_allclose(ref.observed_order, [1.0, 1.0], rtol=1e-9)
    text = SYNTH.split('[[point]]\nname = "rich"')[0]
    (tmp_path / "t.toml").write_text(text)
    sweep = load_sweep(tmp_path / "t.toml")
    ref = reference_for(sweep, "uniaxial", _synthetic(sweep))
    np.testing.assert_allclose(ref.forces, F_LIMIT, rtol=1e-13)
    assert set(ref.points) == {"h0.05_de0.0025", "h0.05_de0.005"}
    (tmp_path / "u.toml").write_text(text.replace("0.01, 0.005, 0.0025", "0.01, 0.0025"))
    sweep = load_sweep(tmp_path / "u.toml")
    ref = reference_for(sweep, "uniaxial", _synthetic(sweep))
    np.testing.assert_allclose(ref.forces, F_LIMIT, rtol=1e-13)
    assert "F_ref = (4 F[h0.05_de0.0025] - F[h0.05_de0.01]) / 3" in ref.how


def test_step_series_observed_order(tmp_path):
    """Forces F(h) = F* (1 - c h^p), p = 1 on 0.05 mm and p = 0.5 on 0.1 mm: each mesh's
    three nested steps (0.01, 0.005, 0.0025; 0.001 and 0.02 do not nest, the Richardson point
    is no plain run) give the order p at every strain, and the differences
    F(h) - F(h/2) = -c (h^p - (h/2)^p) F* over F_ref, derived here by hand; a cutback is
    shown per run; front.md gets its own section."""
    from sphere_triax.analysis.front_reference import step_series
    from sphere_triax.analysis.front_report import series_markdown

    # a coarsest step that nests with nothing (0.02: 2 sub-steps per interval, 0.01: 3)
    extra = '[[point]]\n"mesh.size" = 0.05\n"stepping.max_strain_increment" = 0.02\n'
    (tmp_path / "s.toml").write_text(SYNTH + extra)
    sweep = load_sweep(tmp_path / "s.toml")
    order = {0.05: 1.0, 0.1: 0.5}
    results = _synthetic(sweep)
    for res in results.values():
        h, size = res.run.scene.stepping.max_strain_increment, res.run.scene.mesh.size
        res.forces = F_LIMIT * (1 - 3.0 * h ** order[size])
    ref = reference_for(sweep, "uniaxial", results)
    series = step_series(sweep, "uniaxial", results, ref)
    assert sorted(x.label.split()[0] for x in series) == ["0.05", "0.1"]
    for x in series:
        p = order[float(x.label.split()[0])]
        assert x.steps == (0.01, 0.005, 0.0025) and x.cutbacks == (0, 0, 0)
        np.testing.assert_allclose(x.orders, [[p], [p]], rtol=1e-9)
        for i, row in enumerate(x.differences):
            want = [-3.0 * (h**p - (h / 2) ** p) * F_LIMIT[i, 2] / ref.forces[i, 2]
                    for h in (0.01, 0.005)]  # fmt: skip
            np.testing.assert_allclose(row, want, rtol=1e-9)
    results[next(r.name for r in sweep.runs if r.point == "h0.1_de0.005")].cost["cutbacks"] = 2
    (x,) = [x for x in step_series(sweep, "uniaxial", results, ref) if x.label.startswith("0.1")]
    assert x.cutbacks == (0, 2, 0)
    text = "\n".join(series_markdown([x], sweep.strains))
    assert text.startswith("\n## Step convergence") and "| uniaxial | 0.1 mm" in text
    assert "| 0 / 2 / 0 |" in text and "| 0.50 | 0.50 |" in text


def test_reference_pending_single_and_unnested(tmp_path):
    """The finest sub-steps not yet run (a sweep run in parts): the reference comes from the
    finest that have (12 and 6 sub-steps: still exactly F*) and says what it waits for, and
    that the plain points stepped with the control by stiffening where they did; no
    run of the anchor's scene at all makes it pending (no errors); one step size is the
    finest run itself; sequences whose ratio differs between intervals are not extrapolated."""
    (tmp_path / "s.toml").write_text(SYNTH)
    sweep = load_sweep(tmp_path / "s.toml")
    ref = reference_for(sweep, "uniaxial", _synthetic(sweep, missing=("rich", "h0.05_de0.0025")))
    np.testing.assert_allclose(ref.forces, F_LIMIT, rtol=1e-13)
    assert set(ref.points) == {"h0.05_de0.005", "h0.05_de0.01"}
    assert "not completed yet: h0.05_de0.0025 or rich; the reference changes" in ref.how
    assert ref.observed_order is None  # two levels left
    assert "stiffening was on" not in ref.how  # off by default
    # plain points that step with the control by stiffening are named ("rich" has it off)
    controlled = SYNTH.replace("[loadings]", "stepping = {stiffening_limit = 1.25}\n[loadings]")
    controlled = controlled.replace(
        'name = "rich"\n', 'name = "rich"\n"stepping.stiffening_limit" = 0.0\n'
    )
    (tmp_path / "c.toml").write_text(controlled)
    sweep_c = load_sweep(tmp_path / "c.toml")
    ref_c = reference_for(
        sweep_c, "uniaxial", _synthetic(sweep_c, missing=("rich", "h0.05_de0.0025"))
    )
    assert "stiffening was on in h0.05_de0.005, h0.05_de0.01: where it shortened" in ref_c.how
    ref = reference_for(sweep, "uniaxial", _synthetic(sweep, missing=("rich", "h0.05_de0.005")))
    np.testing.assert_allclose(ref.forces, F_LIMIT, rtol=1e-13)  # 24 and 6 sub-steps, r = 4
    assert "F_ref = (4 F[h0.05_de0.0025] - F[h0.05_de0.01]) / 3" in ref.how
    assert "not completed yet: h0.05_de0.005 or rich" in ref.how  # the middle one
    every = ("rich", "h0.05_de0.0025", "h0.05_de0.005", "h0.05_de0.01")
    ref = reference_for(sweep, "uniaxial", _synthetic(sweep, missing=every))
    assert ref.forces is None and ref.how.startswith("pending")
    single = SYNTH.split("[grid]")[0] + (
        '[[point]]\n"mesh.size" = 0.05\n"stepping.max_strain_increment" = 0.01\n'
    )
    (tmp_path / "one.toml").write_text(single)
    sweep = load_sweep(tmp_path / "one.toml")
    ref = reference_for(sweep, "uniaxial", _synthetic(sweep))
    np.testing.assert_allclose(ref.forces, F_LIMIT * (1 - 2 * 0.01))  # the point's own step
    unnested = single.replace("[0.03, 0.06]", "[0.03, 0.05]") + (
        '[[point]]\n"mesh.size" = 0.05\n"stepping.max_strain_increment" = 0.007\n'
    )  # 3 + 2 and 5 + 3 sub-steps: ratios 5/3 and 3/2
    (tmp_path / "un.toml").write_text(unnested)
    sweep = load_sweep(tmp_path / "un.toml")
    ref = reference_for(sweep, "uniaxial", _synthetic(sweep))
    np.testing.assert_allclose(ref.forces, F_LIMIT * (1 - 2 * 0.007))
    assert "not extrapolated" in ref.how


def test_pareto_mask_by_hand():
    """(time, error): (1, 3) and (2, 2) and (3, 1) are optimal; (3, 2) is beaten by (2, 2)
    (faster, as accurate); of two equal points neither beats the other."""
    mask = pareto_mask([1, 2, 3, 3, 5, 5], [3, 2, 2, 1, 0.5, 0.5])
    assert mask.tolist() == [True, True, False, True, True, True]


#: TINY in the old key names: a [solver] table in the base, dotted and nested keys of it in
#: the points, the removed keys with the behaviour that remains.
OLD_TINY = (
    TINY.replace("mesh = {size = 0.15", 'solver = {linear_solver = "mumps"}\n'
                 "contact = {augmented_lagrangian = false}\nmesh = {size = 0.15")
    .replace('"stepping.max_strain_increment"', '"solver.max_strain_increment"')
    .replace("stepping = {max_strain_increment", "solver = {constitutive_substeps = 1, "
             "max_strain_increment")
)  # fmt: skip


@serial_only
def test_old_key_names_in_a_sweep_give_its_points_and_a_note_each(tmp_path, capsys):
    """A sweep file of the old key names gives the points, names and scenes of today's
    names, and `study --dry-run` prints one note per key on stderr, once each."""
    (tmp_path / "old.toml").write_text(OLD_TINY)
    (tmp_path / "new.toml").write_text(
        TINY.replace(
            "mesh = {size = 0.15", 'newton = {linear_solver = "mumps"}\nmesh = {size = 0.15'
        )
    )
    old, new = load_sweep(tmp_path / "old.toml"), load_sweep(tmp_path / "new.toml")
    assert list(old.points) == list(new.points) == list(POINTS)
    assert [r.scene for r in old.runs] == [r.scene for r in new.runs]
    assert old.points["fine"] == {"stepping.max_strain_increment": 0.005}
    notes = (
        "contact.augmented_lagrangian was removed (false is the only behaviour)",
        "solver.linear_solver is now newton.linear_solver",
        "solver.max_strain_increment is now stepping.max_strain_increment",
        "solver.constitutive_substeps was removed (1 is the only behaviour)",
    )
    assert old.notes == notes and new.notes == ()
    # a derived name is made of the keys as given: an old name has its new name's short one
    assert point_name({"solver.richardson": True, "solver.return_map": "midpoint"}) == (
        point_name({"stepping.richardson": True, "constitutive.return_map": "midpoint"})
    )
    assert point_name({"contact.augmented_lagrangian": False}) == "noal"
    code, out, err = _main(capsys, tmp_path / "old.toml", "--out", tmp_path / "o", "--dry-run")
    assert code == 0, err
    assert err.splitlines() == [f"sphere-triax: note: {n}" for n in notes]


@pytest.mark.parametrize(
    "point,words",
    [
        ('"solver.constitutive_substeps" = 4', "solver.constitutive_substeps = 4: removed"),
        ("contact = {augmented_lagrangian = true}", "contact.augmented_lagrangian = true: removed"),
        (
            '"solver.richardson" = true\n"stepping.richardson" = false',
            "stepping.richardson: the same scene key as solver.richardson",
        ),
        ('"solver.max_iterations" = 3', "solver.max_iterations: unknown key ([solver] was split"),
    ],
)
def test_a_removed_or_doubled_key_in_a_sweep_is_refused(tmp_path, point, words):
    (tmp_path / "s.toml").write_text(TINY + f"[[point]]\nname = 'x'\n{point}\n")
    with pytest.raises(SweepError, match=re.escape(words)):
        load_sweep(tmp_path / "s.toml")


def test_sweep_file_forms(tmp_path):
    """Points from [[point]] (flat or nested keys) and [[grid]] axes, zipped keys included,
    in the file's order; names derived from the overrides; --part and --only select."""
    (tmp_path / "base.toml").write_text("[material]\nyield_stress = 100.0\n")
    (tmp_path / "s.toml").write_text(
        'base = "base.toml"\n[loadings]\nu = {rates = [0, 0, 1.0], walls = ["z"]}\n'
        '"1:1:1" = {rates = [1.0, 1, 1]}\n'
        "[[point]]\nmesh = {degree = 1}\n"
        '[[grid]]\n"mesh.size,mesh.pole_size" = [[0.1, 0.025], [0.08, 0.02]]\n'
        '"newton.linear_solver" = ["mumps", "gamg"]\n'
        '[[grid]]\n"stepping.richardson" = [true]\n'
    )
    sweep = load_sweep(tmp_path / "s.toml")
    assert list(sweep.points) == [
        "P1", "h0.1_pole0.025_mumps", "h0.1_pole0.025_gamg", "h0.08_pole0.02_mumps",
        "h0.08_pole0.02_gamg", "rich",
    ]  # fmt: skip
    assert len(sweep.runs) == 12
    run = next(r for r in sweep.runs if r.name == "h0.08_pole0.02_gamg/1:1:1")
    assert run.scene.mesh.pole_size == 0.02 and run.scene.newton.linear_solver == "gamg"
    assert run.scene.loading.output_strains == (0.05, 0.1, 0.15)
    assert run.scene.material.yield_stress == 100.0 and run.scene.output.field_interval == 0
    assert str(run.folder) == "runs/h0.08_pole0.02_gamg/1-1-1"
    assert [r.name for r in select(sweep, part="2/5")] == [sweep.runs[i].name for i in (1, 6, 11)]
    assert [r.name for r in select(sweep, only=["P1", "rich/u"])] == ["P1/u", "P1/1:1:1", "rich/u"]
    assert point_name({}) == "base"


# ------------------------------------------------------------------------- bad input
GOOD = '[loadings]\nu = {rates = [0, 0, 1.0], walls = ["z"]}\n[[point]]\n"mesh.size" = 0.1\n'


@serial_only
@pytest.mark.parametrize(
    ("text", "args", "needle"),
    [
        ("[swep]\n" + GOOD, (), "swep: unknown key"),
        ("[sweep]\nstrains = [0.1, 0.05]\n" + GOOD, (), "sweep.strains: must increase"),
        ("[base]\nloading = {steps = 3}\n" + GOOD, (), "base: has a [loading]"),
        ("[base]\nmesh = {size = -1.0}\n" + GOOD, (), "base: mesh.size"),
        (
            GOOD + '[[point]]\n"mesh.sizee" = 0.1\n',
            (),
            "point[1]: mesh.sizee: 'sizee' is not a key of [mesh]",
        ),
        (GOOD + '[[point]]\n"mesh.size" = 0.1\n', (), "two points named 'h0.1'"),
        (GOOD + '[[point]]\nname = "same"\n"mesh.size" = 0.1\n', (), "give the same scene"),
        (GOOD + '[grid]\n"mesh.size,mesh.degree" = [[0.1]]\n', (), "each value must list 2"),
        (GOOD + '[[point]]\n"loading.rates" = [1, 1, 1]\n', (), "declared in [loadings]"),
        (GOOD.replace("walls", "wals"), (), "loadings.u.wals: unknown key"),
        (GOOD, ("--part", "3/2"), "--part 3/2"),
        (GOOD, ("--only", "nope"), "--only nope: no such point"),
        (GOOD, ("--np", "0"), "--np 0: must be >= 1"),
        (GOOD.replace("0.1", "1e-5"), (), "too big to run"),
    ],
)
def test_bad_sweep_is_one_line_exit_2(tmp_path, capsys, text, args, needle):
    (tmp_path / "s.toml").write_text(text)
    code, _, err = _main(capsys, tmp_path / "s.toml", "--out", tmp_path / "out", *args)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("sphere-triax: error: ")
    assert needle in err
    assert not (tmp_path / "out" / "runs").exists()


@serial_only
def test_presets_and_sweep_options(tmp_path, capsys):
    """'medium' is gone ('reference' replaces it); sweep options are refused for a preset;
    a missing sweep file is one line."""
    code, _, err = _main(capsys, "medium", "--out", tmp_path)
    assert code == 2 and "neither a preset (ci, reference, paper)" in err
    code, _, err = _main(capsys, "reference", "--out", tmp_path, "--part", "1/2")
    assert code == 2 and "--part: only for a sweep file" in err
    code, _, err = _main(capsys, tmp_path / "none.toml", "--out", tmp_path)
    assert code == 2 and "study file not found" in err and err.count("\n") == 1


def test_hardness_fit_over_the_table1_loadings(tmp_path):
    """[fit] makes the four Table 1 loadings at the point's settings, each to its final
    strain (here one step of 0.02 past the model's impingement at 2 sy); with their folders
    holding curves of the truncated-sphere model at H = 150 MPa (made here,
    tests/synthetic_runs.py), the front's fit finds 150 MPa and adds the model at that H as
    a second analytic row."""
    from sphere_triax.scene import scene_to_toml
    from synthetic_runs import model_curves

    LOADINGS = ((1.0, 1.0, 1.0), (1.0, 1.0, 0.5), (1.0, 0.5, 0.5), (1.0, 1.0, 0.25))
    ends = dict(
        zip(("1:1:1", "1:1:0.5", "1:0.5:0.5", "1:1:0.25"), (0.2, 0.22, 0.28, 0.24), strict=True)
    )
    (tmp_path / "s.toml").write_text(
        GOOD.replace("[loadings]", "[base]\nmaterial = {yield_stress = 100.0}\n[loadings]")
        + '[fit]\npoint = "h0.1"\nstrain_step = 0.02\nfinal_strains = {'
        + ", ".join(f'"{k}" = {v!r}' for k, v in ends.items())
        + "}\n"
    )
    sweep = load_sweep(tmp_path / "s.toml")
    assert [r.loading for r in sweep.fit_runs] == ["1:1:1", "1:1:0.5", "1:0.5:0.5", "1:1:0.25"]
    out = tmp_path / "out"
    for run, rates in zip(sweep.fit_runs, LOADINGS, strict=True):
        assert run.scene.mesh.size == 0.1 and run.scene.loading.rates == rates
        assert run.scene.loading.final_strain == ends[run.loading]
        assert [r.name for r in select(sweep, only=["fit"])] == [r.name for r in sweep.fit_runs]
        folder = out / run.folder
        folder.mkdir(parents=True)
        strains = np.linspace(0, run.scene.loading.final_strain, run.scene.loading.steps + 1)
        d, F = model_curves(150.0, 0.3, rates, strains)
        header = "d_x,d_y,d_z,F_x,F_y,F_z,strain"
        np.savetxt(folder / "curves.csv", np.column_stack([d, F, strains]), delimiter=",",
                   header=header, comments="", fmt="%.17g")  # fmt: skip
        (folder / "scene.toml").write_text(scene_to_toml(run.scene))
        (folder / "run.json").write_text('{"status": "completed"}')
        cost = {"scene": scene_to_toml(run.scene), "status": "completed"}
        (folder / "sweep.json").write_text(json.dumps(cost))
    front = build_front(sweep, out)
    assert front.fit.H == pytest.approx(150.0, rel=1e-6)
    assert (out / "fit" / "table1" / "table1.md").exists()
    models = sorted(r.point for r in front.rows if r.kind == "model")
    assert models == ["model H=150", "model H=182.2"]


def test_a_finished_run_survives_a_new_defaulted_key(tmp_path):
    """run_state compares the recorded scene as a parsed scene: a sweep.json written before
    a key existed (its scene text lacks the key, whose default keeps the old behaviour)
    still counts as done; a recorded scene that differs in a value does not."""
    from sphere_triax.runs.ledger import is_done
    from sphere_triax.scene import scene_to_toml

    (tmp_path / "s.toml").write_text(GOOD)
    (run,) = load_sweep(tmp_path / "s.toml").runs
    folder = tmp_path / "out" / run.folder
    folder.mkdir(parents=True)
    text = scene_to_toml(run.scene)
    (folder / "scene.toml").write_text(text)
    (folder / "run.json").write_text('{"status": "completed"}')
    older = "\n".join(ln for ln in text.splitlines() if not ln.startswith("penalty_factor"))
    assert older != text
    (folder / "sweep.json").write_text(json.dumps({"scene": older, "status": "completed"}))
    assert is_done(tmp_path / "out", run)
    changed = text.replace("penalty_factor = 100.0", "penalty_factor = 30.0")
    assert changed != text
    (folder / "sweep.json").write_text(json.dumps({"scene": changed, "status": "completed"}))
    assert not is_done(tmp_path / "out", run)


@pytest.mark.parametrize(
    ("key", "recorded", "asked"),
    [("cutback_factor", "0.5", "0.25"), ("tangent", '"exact"', '"symmetric"'),
     ("force_rtol", "0.0", "0.0001")],
)  # fmt: skip
def test_a_recorded_scene_without_a_behaviour_key_is_read_as_run(tmp_path, key, recorded, asked):
    """A key whose default changed what a run does (scene.FORMAT_1_VALUES): a recorded scene
    of run-folder format 1 (run.json without "format") without it was run with the value
    then, so it is a finished run of a scene naming that value and not of one asking for
    today's default (which a plain parse would say). In a folder of format 2 the same text
    reads with today's default."""
    from sphere_triax.runs.ledger import is_done
    from sphere_triax.scene import RUN_FORMAT, scene_to_toml

    section = "stepping" if key == "cutback_factor" else "newton"
    for value, done in ((recorded, True), (asked, False)):
        (tmp_path / "s.toml").write_text(
            GOOD.replace('"mesh.size" = 0.1', f'"mesh.size" = 0.1\n"{section}.{key}" = {value}')
        )
        (run,) = load_sweep(tmp_path / "s.toml").runs
        out = tmp_path / value.strip('"')
        folder = out / run.folder
        folder.mkdir(parents=True)
        text = "\n".join(
            ln for ln in scene_to_toml(run.scene).splitlines() if not ln.startswith(key)
        )
        (folder / "scene.toml").write_text(text)
        (folder / "run.json").write_text('{"status": "completed"}')
        (folder / "sweep.json").write_text(json.dumps({"scene": text, "status": "completed"}))
        assert is_done(out, run) is done, (key, value)
        (folder / "run.json").write_text(json.dumps({"status": "completed", "format": RUN_FORMAT}))
        assert is_done(out, run) is not done, (key, value, RUN_FORMAT)


def test_a_stopped_run_does_not_replace_a_completed_row(tmp_path):
    """keep_runs: a run that stopped in DIR leaves the completed row in the ledger as it
    was (and the run counts as done); a completed one replaces it; the same run again
    leaves the file untouched. A [fit] run's row keeps its files, which restore writes back
    byte for byte."""
    from sphere_triax.runs.ledger import is_done, keep_runs, restore
    from sphere_triax.scene import scene_to_toml

    (tmp_path / "s.toml").write_text(GOOD)
    sweep = load_sweep(tmp_path / "s.toml")
    (run,) = sweep.runs
    text = scene_to_toml(run.scene)

    def write(status, force):
        folder = tmp_path / "out" / run.folder
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "scene.toml").write_text(text)
        (folder / "run.json").write_text(json.dumps({"status": status, "git_sha": "abc"}))
        cost = {"scene": text, "status": status, "message": status, "wall_s": 1.5}
        (folder / "sweep.json").write_text(json.dumps(cost))
        lines = ["strain,F_x,F_y,F_z"] + [f"{e},0,0,{force * e}" for e in sweep.strains]
        (folder / "curves.csv").write_text("\n".join(lines) + "\n")

    out, kept = tmp_path / "out", tmp_path / "kept"
    ledger = kept / LEDGER
    write("completed", 100.0)
    assert keep_runs(sweep, out, kept) == 1
    (row,) = read_ledger(ledger).values()
    assert row["cost"] == {"status": "completed", "message": "completed", "wall_s": 1.5}
    assert [f[2] for f in row["forces"]] == [100.0 * e for e in sweep.strains]
    write("stopped", 50.0)
    assert keep_runs(sweep, out, kept) == 0
    assert read_ledger(ledger) == {run.name: row}
    rows = read_ledger(ledger)
    assert is_done(out, run, rows) and not is_done(out, run)
    write("completed", 200.0)
    assert keep_runs(sweep, out, kept) == 1
    (row,) = read_ledger(ledger).values()
    assert [f[2] for f in row["forces"]] == [200.0 * e for e in sweep.strains]
    before = ledger.stat().st_mtime_ns, ledger.stat().st_ino
    assert keep_runs(sweep, out, kept) == 0  # the same run again: the file is not rewritten
    assert (ledger.stat().st_mtime_ns, ledger.stat().st_ino) == before
    assert not [p.name for p in kept.iterdir() if p.name != LEDGER], "a temporary file was left"
    from sphere_triax.runs.ledger import RunRecord, make_row

    folder = out / run.folder
    fit_row = make_row(RunRecord(run, {"status": "completed"}, folder=folder), keep_files=True)
    assert restore(fit_row, tmp_path / "restored")
    for name in ("scene.toml", "run.json", "curves.csv"):
        assert (tmp_path / "restored" / name).read_bytes() == (folder / name).read_bytes()
    assert not restore(row, tmp_path / "nothing") and not (tmp_path / "nothing").exists()


def test_the_real_front_file_loads():
    """benchmarks/front.toml: both loadings to 0.15, at least four mesh levels, the axes it
    measures, no note on an old key name, and a reference pair whose sub-steps nest exactly
    (ratio 2 in each interval)."""
    from conftest import REPO
    from sphere_triax.analysis.front_reference import substep_counts

    sweep = load_sweep(REPO / "benchmarks" / "front.toml")
    assert sweep.notes == ()
    assert sweep.strains == (0.05, 0.10, 0.15) and set(sweep.loadings) == {"uniaxial", "1:1:1"}
    scenes = [r.scene for r in sweep.runs]
    assert len({s.mesh.size for s in scenes if s.mesh.degree == 2}) >= 4
    assert {s.mesh.degree for s in scenes} == {1, 2, 3}
    assert len({s.mesh.resolved_pole_size() for s in scenes if s.mesh.size == 0.08}) >= 3
    assert len({s.mesh.resolved_quadrature_degree() for s in scenes if s.mesh.degree == 2}) == 3
    assert {s.newton.linear_solver for s in scenes} == {"mumps", "gamg"}
    assert any(s.stepping.richardson for s in scenes)
    assert any(s.constitutive.return_map == "midpoint" for s in scenes)
    assert len({s.contact.penalty_factor for s in scenes}) >= 3
    assert all(s.material.yield_stress == 100.0 and s.material.poisson == 0.3 for s in scenes)
    ref = next(r.scene for r in sweep.runs if r.point == sweep.reference)
    ((fine, _),) = substep_counts(ref, sweep.strains)
    partner = next(
        r.scene
        for r in sweep.runs
        if r.point != sweep.reference
        and r.scene.mesh == ref.mesh
        and r.scene.stepping.max_strain_increment == 2 * ref.stepping.max_strain_increment
    )
    ((coarse, _),) = substep_counts(partner, sweep.strains)
    assert fine == tuple(2 * c for c in coarse)
    assert len(sweep.fit_runs) == 4


def test_a_stopped_run_shows_no_per_iteration_cost():
    """A run that stopped: its counters and stepping time end at the last converged record,
    its timings do not, so the row carries no setup or ms/it (they would mix the two); the
    errors at the strains it reached are shown, the others are n/a."""
    from types import SimpleNamespace

    from sphere_triax.analysis.front import _fe_row
    from sphere_triax.analysis.front_reference import Reference
    from sphere_triax.scene import scene_from_dict

    scene = scene_from_dict({"loading": {"rates": [1.0, 1.0, 1.0]}})
    run = SimpleNamespace(point="p", loading="1:1:1", scene=scene)
    cost = {
        "status": "stopped", "message": "stopped at strain 0.07", "wall_s": 42.0,
        "setup_s": 34.8, "stepping_s": 7.2, "newton_iterations": 62, "peak_rss_mb": 200.0,
        "num_dofs": 100, "mpi_size": 1, "cutbacks": 11, "assembly_s": 20.0,
        "linear_solve_s": 22.0, "history_s": 0.1,
    }  # fmt: skip
    forces = np.array([[10.0, 10.0, 10.0], [np.nan] * 3, [np.nan] * 3])
    ref = Reference("1:1:1", np.array([[10.5] * 3, [20.0] * 3, [30.0] * 3]), "hand")
    row = _fe_row(RunResult(run, cost, forces), ref)
    assert row.setup_s is None and row.ms_per_iteration == {}
    assert row.wall_s == 42.0 and row.newton_iterations == 62
    assert row.errors[0] == pytest.approx(10.0 / 10.5 - 1.0)
    assert np.isnan(row.errors[1]) and row.max_error is None
    assert row.note == "stopped at strain 0.07"


def _alive_with(text: str) -> list[int]:
    """Process ids whose command line mentions ``text``."""
    found = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            with contextlib.suppress(OSError):
                if text in (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode():
                    found.append(int(proc.name))
    return found


@serial_only
def test_sigterm_to_a_sweep_stops_its_run_too(tmp_path):
    """SIGTERM to `sphere-triax study` while a run is in progress: the run's process ends
    with it (before this, a killed sweep left its run going, and the run finished beside
    the next sweep, timed on shared cores), the sweep exits 143 with one line saying so,
    and the same command then completes the sweep."""
    import signal
    import time

    (tmp_path / "tiny.toml").write_text(TINY.split("[[point]]\nname")[0])
    out = tmp_path / "out"
    cmd = [
        str(VENV_BIN / "sphere-triax"),
        "study",
        str(tmp_path / "tiny.toml"),
        "--out",
        str(out),
        "-q",
    ]
    study = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = []
    for line in study.stdout:
        lines.append(line)
        if line.rstrip().endswith(": running ..."):
            break
    time.sleep(1.0)  # the worker is inside its run
    assert _alive_with(str(out / "runs")), "no worker process found"
    study.send_signal(signal.SIGTERM)
    rest, err = study.communicate(timeout=120)
    assert study.returncode == 143, err
    assert "stopped by SIGTERM (the same command continues)" in rest.splitlines()[-1]
    assert not _alive_with(str(out / "runs"))
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "2 of 2 runs of the sweep completed" in again.stdout.splitlines()[-1]


def test_the_fit_table_front_md_names_is_copied_with_the_front(tmp_path):
    """front.md points at fit/table1/table1.md: with --results, it goes there beside the
    front (table1.json and table1_points.json do not), and only once the fit has written
    it."""
    from sphere_triax.analysis.front import FIT_TABLE
    from sphere_triax.analysis.front_report import OUTPUTS, copy_outputs

    out, results = tmp_path / "out", tmp_path / "results"
    out.mkdir()
    for name in OUTPUTS:
        (out / name).write_text(name)
    copy_outputs(out, results)
    assert sorted(p.name for p in results.rglob("*") if p.is_file()) == sorted(OUTPUTS)
    (out / FIT_TABLE).parent.mkdir(parents=True)
    (out / FIT_TABLE).write_text("H = 185 MPa")
    (out / FIT_TABLE).with_suffix(".json").write_text("{}")
    copy_outputs(out, results)
    assert (results / FIT_TABLE).read_text() == "H = 185 MPa"
    assert not (results / FIT_TABLE).with_suffix(".json").exists()
    assert not [p for p in results.rglob(".*")], "a temporary file was left"
