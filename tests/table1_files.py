"""The checks of write_table1's two JSON files on a Table 1 result: table1.json holds the
per-material results and the summaries, table1_points.json the per-point rows, with the
values the whole result has. Units: mm, N, MPa."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from sphere_triax.analysis.report import (
    HEADER_KEYS,
    POINTS_FILE,
    POINTS_RUN_KEYS,
    SHOWN_KEYS,
    TABLE_FILE,
    jsonable,
    result_dict,
)
from sphere_triax.analysis.rms_definitions import compare_with_paper, shown_definitions

#: table1.json's size bound per material: the paper preset's four materials take 83 kB
#: (21 kB each: the per-loading and per-stage summaries, 12 RMS definitions per material);
#: all of the result in one file takes 84-88 kB a material on the tests' datasets (the
#: 120 RMS definitions alone about 50 kB a material).
MAX_BYTES_PER_MATERIAL = 25_000


def one_file(result) -> dict:
    """All of the result in one JSON document: result_dict without the summaries that stand
    in table1.json for the rows of table1_points.json."""
    data = result_dict(result)
    data["rms_definitions"].pop("shown")
    for m in data["materials"]:
        m.pop("assumptions_summary")
        for run in (m["past_impingement"] or {}).get("runs", []):
            run.pop("volume_last", None)
    return data


def _json_text(data) -> str:
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def check_table1_files(result, out_dir: Path) -> tuple[dict, dict]:
    """Assert the split of the files write_table1 wrote into out_dir; return both files."""
    table_text = (out_dir / TABLE_FILE).read_text()
    table = json.loads(table_text)
    points = json.loads((out_dir / POINTS_FILE).read_text())
    single = one_file(result)
    n = len(result.materials)
    assert len(table_text) < MAX_BYTES_PER_MATERIAL * n < len(_json_text(single))
    for key in HEADER_KEYS:  # each file stands alone
        assert table[key] == points[key] == single[key], key
    assert table["points_file"] == POINTS_FILE and points["table_file"] == TABLE_FILE

    # the rows moved, with the values the result holds in memory
    cmp = compare_with_paper(result.materials)
    assert "rows" not in table["rms_definitions"]
    assert points["rms_definitions"]["rows"] == jsonable(cmp["rows"])
    assert len(points["materials"]) == len(table["materials"]) == n
    for m, p, t in zip(table["materials"], points["materials"], result.materials, strict=True):
        assert (m["yield_stress"], m["poisson"]) == (p["yield_stress"], p["poisson"]) == t.key
        assert "assumptions" not in m
        rows = {name: [dataclasses.asdict(r) for r in rr] for name, rr in t.assumptions.items()}
        assert p["assumptions"] == jsonable(rows)
        assert sorted(m["assumptions_summary"]) == sorted(t.assumptions)
        for name, rr in t.assumptions.items():
            assert m["assumptions_summary"][name]["n_states"] == len(rr)
        runs = (t.extension or {}).get("runs", [])
        moved = [
            {"name": r["name"], **{k: r[k] for k in POINTS_RUN_KEYS if k in r}}
            for r in runs
            if any(k in r for k in POINTS_RUN_KEYS)
        ]
        assert p["past_impingement"]["runs"] == jsonable(moved)
        for r, kept in zip(runs, (m["past_impingement"] or {}).get("runs", []), strict=True):
            assert not set(POINTS_RUN_KEYS) & set(kept)
            if "volume_past" in r:
                last = r["volume_past"][-1] if r["volume_past"] else None
                assert kept["volume_last"] == jsonable(last)

    # the definitions table1.md shows, in its order, with the numbers of their rows
    order = [d.key for d in shown_definitions(cmp["closest"])]
    expected = [
        {k: r[k] for k in SHOWN_KEYS} for key in order for r in cmp["rows"] if r["key"] == key
    ]
    assert table["rms_definitions"]["shown"] == jsonable(expected)

    # together the two files hold all of the result: nothing lost, nothing changed
    merged = json.loads(table_text)
    merged.pop("points_file")
    merged["rms_definitions"].pop("shown")
    merged["rms_definitions"]["rows"] = points["rms_definitions"]["rows"]
    for m, p in zip(merged["materials"], points["materials"], strict=True):
        m.pop("assumptions_summary")
        m["assumptions"] = p["assumptions"]
        by_name = {r["name"]: r for r in p["past_impingement"]["runs"]}
        for run in (m["past_impingement"] or {}).get("runs", []):
            run.pop("volume_last", None)
            run.update({k: v for k, v in by_name.get(run["name"], {}).items() if k != "name"})
    assert json.dumps(merged, sort_keys=True) == json.dumps(single, sort_keys=True)
    return table, points
