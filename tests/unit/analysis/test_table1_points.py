"""table1.json and table1_points.json (analysis.report): the per-point rows in the points
file under the keys they have in the whole result, the per-material results and the rows'
summaries in table1.json, and the two files' keys as docs/run-folder.md lists them.

The run folders carry every kind of row: the four Table 1 loadings into stage 4
(extended_reference: the reference before the onset, the extended law after, without the
deviator), with the assumption columns (FEM contact area 0.7 pi (R0^2 - r_i^2), free-surface
radius R0, V/V0 = 1 - 0.05 strain) and a stages.json. Units: mm, N, MPa."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from extended_reference import A_TRUE, B_TRUE, H_TRUE, R0, STRAINS, synthetic_run
from sphere_triax.analysis.fits import table1
from sphere_triax.analysis.report import MARKDOWN_FILE, POINTS_FILE, TABLE_FILE, write_table1
from sphere_triax.analysis.table1_markdown import markdown
from synthetic_runs import write_curves_csv
from table1_files import check_table1_files

REPO = Path(__file__).resolve().parents[3]
LOADINGS = ((1, 1, 1), (1, 1, 0.5), (1, 0.5, 0.5), (1, 1, 0.25))
NAMES = ["1:1:1", "1:1:0.5", "1:0.5:0.5", "1:1:0.25"]
STAGES = {"wall": "x", "first_yield": {"strain": 0.01}, "coalescence": {"strain": 0.1},
          "elastic_volume_reduction": {"strain": 0.2}}  # fmt: skip


def write_folder(folder, rates):
    run = synthetic_run(rates, H_TRUE, A_TRUE, B_TRUE, np.concatenate([[0.0], STRAINS]))
    folder.mkdir(parents=True)
    rl = ", ".join(repr(float(v)) for v in rates)
    (folder / "scene.toml").write_text(
        f"[material]\nyield_stress = 100.0\npoisson = 0.3\n[loading]\nrates = [{rl}]\n"
    )
    (folder / "stages.json").write_text(json.dumps(STAGES))
    d = run.d
    strain = d.max(axis=1) / R0
    cols = {f"d_{a}": d[:, i] for i, a in enumerate("xyz")}
    cols |= {f"F_{a}": run.F[:, i] for i, a in enumerate("xyz")}
    area = 0.7 * np.pi * (2 * R0 * d - d**2)  # 0.7 pi (R0^2 - r^2), r = R0 - d
    cols |= {f"A_{a}": area[:, i] for i, a in enumerate("xyz")}
    cols |= {
        "free_radius": np.full(len(d), R0),
        "free_radius_spread": np.full(len(d), 1e-3),
        "volume_ratio": 1.0 - 0.05 * strain,
    }
    write_curves_csv(folder, cols)
    return folder


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("t1points")
    dirs = [write_folder(root / "-".join(f"{v:g}" for v in r), r) for r in LOADINGS]
    result = table1(dirs, n_bootstrap=0, fit_variants=False)
    out = root / "fit"
    paths = write_table1(result, out)
    return result, out, paths


def test_three_files(written):
    _, out, paths = written
    assert sorted(p.name for p in out.iterdir()) == sorted([TABLE_FILE, POINTS_FILE, MARKDOWN_FILE])
    assert {k: p.name for k, p in paths.items()} == {
        "json": TABLE_FILE, "points": POINTS_FILE, "md": MARKDOWN_FILE}  # fmt: skip


def test_the_rows_are_in_the_points_file_and_their_summaries_in_table1_json(written):
    result, out, _ = written
    table, points = check_table1_files(result, out)
    # every kind of row is there to move: assumptions, volume past impingement, stages
    (m,), (p,) = table["materials"], points["materials"]
    assert sorted(p["assumptions"]) == sorted(NAMES)
    moved = p["past_impingement"]["runs"]
    assert len(moved) == 4 and all(r["volume_past"] and r["stages"] for r in moved)
    assert all(r["volume_last"]["strain"] == STRAINS[-1] for r in m["past_impingement"]["runs"])
    assert len(points["rms_definitions"]["rows"]) == 120
    assert len(table["rms_definitions"]["shown"]) in (11, 12)  # the closest may be shown already


def test_markdown_names_the_points_file(written):
    result, out, _ = written
    md = (out / MARKDOWN_FILE).read_text()
    assert md == markdown(result)
    assert "are in table1_points.json, rms_definitions.rows." in md
    assert "table1.json" not in md


def _documented_keys(text, level):
    table = text.split(f"<!-- table1-keys: {level} -->")[1].strip().split("\n\n")[0]
    rows = [ln.split("|")[1] for ln in table.splitlines() if ln.startswith("| `")]
    return {k for cell in rows for k in re.findall(r"`([^`]+)`", cell)}


def test_docs_list_the_keys_of_both_files(written):
    """docs/run-folder.md's key tables list exactly the keys of the files, level by level."""
    _, out, _ = written
    text = (REPO / "docs" / "run-folder.md").read_text()
    table = json.loads((out / TABLE_FILE).read_text())
    points = json.loads((out / POINTS_FILE).read_text())
    assert _documented_keys(text, "table1.json") == set(table)
    assert _documented_keys(text, "table1.json materials[]") == set(table["materials"][0])
    assert _documented_keys(text, "table1.json rms_definitions") == set(table["rms_definitions"])
    assert _documented_keys(text, "table1_points.json") == set(points)
    assert _documented_keys(text, "table1_points.json materials[]") == set(points["materials"][0])
