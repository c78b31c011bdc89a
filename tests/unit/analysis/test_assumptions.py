"""The assumptions comparison (analysis/assumptions.py) on FEM-like curves made by hand:
the model side comes from the independent implementation (independent_model.py: numerical
volume and clipped-disc areas, no shared formula), the 'FEM' side is set to known
multiples of it, so every ratio the table reports is known beforehand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from independent_model import body_volume, contact_area, solve_state
from sphere_triax.analysis.assumptions import assumption_rows, assumptions_markdown
from sphere_triax.analysis.truncated_sphere import bulk_modulus

R0, E, NU, H = 0.5, 1.0e4, 0.3, 180.0
KAPPA = float(bulk_modulus(E, NU))
AREA_FACTOR, RADIUS_FACTOR, VOLUME_SHIFT = 0.8, 1.01, -0.002


def _write_run(folder, rates, strains):
    """scene.toml + curves.csv: A = 0.8 S, F = H S (the model force), R = 1.01 R_model."""
    folder.mkdir()
    (folder / "scene.toml").write_text(
        f"[material]\nyield_stress = 100.0\npoisson = {NU}\n"
        f"[loading]\nrates = {list(rates)}\nfinal_strain = 0.2\nsteps = 10\n"
    )
    head = "step,d_x,d_y,d_z,F_x,F_y,F_z,A_x,A_y,A_z,free_radius,free_radius_spread,volume_ratio"
    lines, expected = [head], []
    for k, s in enumerate(strains):
        d = np.asarray(rates) / max(rates) * s * R0
        state = solve_state(d, [True] * 3, R0, H, KAPPA)
        r = [R0 - x for x in d]
        touching = [s > 0 and r[i] < state.R for i in range(3)]
        if state.impinged:  # any values: the comparison must leave these states out
            S, V = np.ones(3), 0.9
        else:
            S = np.array([contact_area(state.R, r, i) if touching[i] else 0.0 for i in range(3)])
            V = body_volume(state.R, r) / (4.0 * math.pi * R0**3 / 3.0)
        expected.append((s, S, state.R, V))
        row = [k, *d, *(H * S), *(AREA_FACTOR * S), RADIUS_FACTOR * state.R, 1e-3, V + VOLUME_SHIFT]
        lines.append(",".join(repr(float(x)) for x in row))
    (folder / "curves.csv").write_text("\n".join(lines) + "\n")
    return expected


@pytest.mark.parametrize("rates", [(1.0, 1.0, 1.0), (1.0, 1.0, 0.5)])
def test_ratios_are_the_known_factors(tmp_path, rates):
    strains = [0.0, 0.04, 0.08, 0.12]
    expected = _write_run(tmp_path / "run", rates, strains)
    rows = assumption_rows(tmp_path / "run", [True] * 3, R0, H, KAPPA)
    assert [row.strain for row in rows] == pytest.approx(strains[1:])  # no contact at 0
    for row, (_, S, R, V) in zip(rows, expected[1:], strict=True):
        assert row.area_model == pytest.approx(tuple(S), rel=1e-6)
        assert np.array(row.area_fem) / np.array(row.area_model) == pytest.approx(AREA_FACTOR)
        # F = H S spread over A = 0.8 S: the FEM pressure is H / 0.8
        assert np.array(row.pressure_fem) / H == pytest.approx(1.0 / AREA_FACTOR)
        assert row.radius_model == pytest.approx(R, rel=1e-9)
        assert row.radius_fem / row.radius_model == pytest.approx(RADIUS_FACTOR)
        assert row.volume_model == pytest.approx(V, rel=1e-9)
        assert row.volume_fem == pytest.approx(V + VOLUME_SHIFT)
    text = assumptions_markdown("sy 100", rows)
    assert "| 0.080 | 0.800 | 0.800 | 0.800 | 1.250 | 1.250 | 1.250 | 1.010 |" in text


def test_states_past_impingement_are_left_out(tmp_path):
    """1:1:1 impinges near strain 0.13 at H = 1.8 sy: the rows stop before."""
    _write_run(tmp_path / "run", (1.0, 1.0, 1.0), [0.05, 0.1, 0.2, 0.25])
    rows = assumption_rows(tmp_path / "run", [True] * 3, R0, H, KAPPA)
    assert [row.strain for row in rows] == pytest.approx([0.05, 0.1])


def test_old_runs_without_the_columns_are_named(tmp_path):
    folder = tmp_path / "old"
    folder.mkdir()
    (folder / "scene.toml").write_text("[material]\nyield_stress = 100.0\n")
    (folder / "curves.csv").write_text("step,d_x,d_y,d_z,F_x,F_y,F_z\n0,0,0,0,0,0,0\n")
    with pytest.raises(KeyError, match="A_x"):
        assumption_rows(folder, [True] * 3, R0, H, KAPPA)


def test_table1_reports_the_assumptions_and_what_H_is(tmp_path):
    """Through table1(): the rows of each run with the columns, in table1.md and the JSON."""
    from sphere_triax.analysis.report import markdown, result_dict
    from sphere_triax.analysis.table1 import table1

    folders = []
    for k, rates in enumerate([(1.0, 1.0, 1.0), (1.0, 1.0, 0.5)]):
        _write_run(tmp_path / f"run{k}", rates, [0.0, 0.04, 0.08, 0.12])
        folders.append(tmp_path / f"run{k}")
    result = table1(folders, n_bootstrap=0)
    (t,) = result.materials
    assert t.fit.H == pytest.approx(H, rel=1e-6)  # the curves are the model's at H
    assert sorted(t.assumptions) == ["1:1:0.5", "1:1:1"]
    text = markdown(result)
    assert "**What H is.**" in text and "| 0.080 | 0.800 | 0.800 | 0.800 | 1.250 |" in text
    data = result_dict(result)["materials"][0]
    rows = data["assumptions"]["1:1:1"]
    assert [r["strain"] for r in rows] == pytest.approx([0.04, 0.08, 0.12])
    # the summary table1.json keeps: the ratios are the curves' known factors at every state
    s = data["assumptions_summary"]["1:1:1"]
    assert s["n_states"] == 3
    assert (s["strain_first"], s["strain_last"]) == (rows[0]["strain"], rows[-1]["strain"])
    factors = {"area_ratio": AREA_FACTOR, "pressure_ratio": 1 / AREA_FACTOR}
    for key, factor in {**factors, "radius_ratio": RADIUS_FACTOR}.items():
        assert list(s[key].values()) == pytest.approx([factor] * 3), key  # min, median, max
    smallest_R = min(r["radius_fem"] for r in rows)  # spread 1e-3 mm at every state
    assert s["spread_ratio_max"] == pytest.approx(1e-3 / smallest_R)
    assert s["volume_fem_last"] - s["volume_model_last"] == pytest.approx(VOLUME_SHIFT)
    assert "geometric_hardness" in data
