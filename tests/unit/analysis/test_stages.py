"""Stage detection and the paper's estimates per loading (sphere_triax.analysis.stages)."""

import inspect
import json

import h5py
import numpy as np
import pytest

from sphere_triax.analysis.stages import (
    box_fill_strain,
    loading_kind,
    paper_estimates,
    read_stages,
    stages_report,
    step_stages,
    write_stages,
)
from sphere_triax.material import NeoHookean
from sphere_triax.scene import RUN_FORMAT, scene_from_dict, scene_to_toml

R0 = 0.5
SY = 100.0
KAPPA = 10000.0 / (3 * (1 - 2 * 0.3))


def test_loading_kinds():
    assert loading_kind((1, 0, 0), ("x",)) == "uniaxial"
    # one moving wall pair between fixed lateral walls is the closed die, not "general"
    assert loading_kind((1, 0, 0), ("x", "y", "z")) == "closed_die"
    assert loading_kind((0, 0, 2), ("x", "y", "z")) == "closed_die"
    assert loading_kind((1, 1, 1), ("x", "y", "z")) == "triaxial"
    assert loading_kind((1, 1, 0.5), ("x", "y", "z")) == "general"
    assert loading_kind((1, 1, 0), ("x", "y")) == "general"


def curves(n=12, end=0.11):
    s = np.linspace(0, end, n)
    return {
        "d_x": s * R0,
        "d_y": s * R0,
        "d_z": s * R0,
        "F_x": 400 * s,
        "F_y": 400 * s,
        "F_z": 400 * s,
        "plastic_volume_fraction": (s > 0.01).astype(float),
        "coalesced_x-y": s > 0.06,
    }


@pytest.mark.parametrize(
    "rates,walls,strain,cavity",
    [
        ((1, 0, 0), ("x",), 0.10, "uniaxial"),  # Fig. 2a: c = r at strain ~0.1
        ((1, 1, 1), ("x", "y", "z"), 0.05, "triaxial"),  # Fig. 2b: c = r/sqrt 2 at ~0.05
        ((1, 1, 0.5), ("x", "y", "z"), None, "triaxial"),  # no such curve in the paper
        ((1, 0, 0), ("x", "y", "z"), None, "uniaxial"),  # closed die: opposite zones meet
    ],
)
def test_paper_coalescence_strain_only_where_the_paper_gives_one(rates, walls, strain, cavity):
    rep = stages_report(curves(), R0, rates, walls, SY, KAPPA)
    paper = rep["paper"]
    assert paper["coalescence_strain_from_fig2"] == strain
    if strain is None:
        assert paper["at_paper_strain"] is None
    else:
        r = R0 * (1 - strain)
        c = r if cavity == "uniaxial" else r / np.sqrt(2)
        assert paper["at_paper_strain"]["cavity_model_coalescence_force"] == pytest.approx(
            2 * np.pi * SY * c**2 / 3
        )
    # at the detected coalescence (first step with a coalesced flag), the loading's own case
    coal = rep["coalescence"]["strain"]
    r = R0 * (1 - coal)
    c = r if cavity == "uniaxial" else r / np.sqrt(2)
    assert paper["at_detected_coalescence"]["cavity_model_coalescence_force"] == pytest.approx(
        2 * np.pi * SY * c**2 / 3
    )
    assert paper["cavity_model_case"] == cavity


def test_paper_estimates_takes_no_unused_modulus():
    assert list(inspect.signature(paper_estimates).parameters) == [
        "radius",
        "yield_stress",
        "strain",
        "kind",
    ]
    # uniaxial at strain 0.1: r = c = 0.45, F = 2 pi 100 0.45^2 / 3 = 42.41 N (paper: ~42 N)
    est = paper_estimates(R0, SY, 0.1, "uniaxial")
    assert est["cavity_model_coalescence_force"] == pytest.approx(42.4115, abs=1e-4)


def test_box_fill_strain_and_stage_of_each_step():
    # 1:1:1: 8 (R0 (1 - s))^3 = 4 pi R0^3 / 3  ->  s = 1 - (pi/6)^(1/3) = 0.1940040
    assert box_fill_strain((1, 1, 1)) == pytest.approx(0.1940040, abs=1e-7)
    # 1:0.5:0.5: (1 - s)(1 - s/2)^2 = pi/6 = 0.5235988 between s = 0.28 (0.5356) and 0.29
    s = box_fill_strain((1, 0.5, 0.5))
    assert 0.28 < s < 0.29
    assert (1 - s) * (1 - s / 2) ** 2 == pytest.approx(np.pi / 6, abs=1e-12)
    ev = lambda s: {"strain": s}  # noqa: E731
    stages = {
        "wall": "y",
        "first_yield": ev(0.02),
        "coalescence": ev(0.06),
        "elastic_volume_reduction": ev(0.18),
    }
    d = np.outer([0.0, 0.02, 0.04, 0.06, 0.17, 0.18, 0.2], [0.0, R0, 0.0])  # strain on y
    assert step_stages(d, stages, R0).tolist() == [1, 2, 2, 3, 3, 4, 4]
    stages["elastic_volume_reduction"] = None
    assert step_stages(d, stages, R0).tolist() == [1, 2, 2, 3, 3, 3, 3]
    assert step_stages(d, None, R0) is None


def test_stages_report_uses_the_bulk_asymptote_of_the_box():
    # 1:1:1 to strain 0.2: r = 0.4, J_box = 0.512 / 0.5235988 = 0.9778480,
    # p = 4166.667 (1.0226539 - 0.9778480) = 186.6912 MPa, F = p 0.64 = 119.4824 N; the
    # paper's linear cube form gives 0.64 * 8333.33 (1 - 0.9778480) = 118.1442 N
    s = np.linspace(0, 0.2, 21)
    c = {
        "d_x": s * R0,
        "d_y": s * R0,
        "d_z": s * R0,
        "F_x": 400 * s,
        "F_y": 400 * s,
        "F_z": 400 * s,
        "plastic_volume_fraction": (s > 0.01).astype(float),
        "coalesced_x-y": s > 0.06,
    }
    asym = stages_report(c, R0, (1, 1, 1), ("x", "y", "z"), SY, KAPPA)["paper"][
        "elastic_asymptote_at_final_strain"
    ]
    assert asym["force"] == pytest.approx(119.4824, abs=1e-4)
    assert asym["force_linear_paper"] == pytest.approx(118.1442, abs=1e-4)
    # 1:1:0.5 has its own box: fill at 8 (1 - s)^2 (1 - s/2) = pi/6 beyond strain 0.2
    rep = stages_report(c | {"d_z": s * R0 / 2}, R0, (1, 1, 0.5), ("x", "y", "z"), SY, KAPPA)
    assert rep["paper"]["void_filled_strain"] > 0.2
    assert "elastic_asymptote_at_final_strain" not in rep["paper"]


def test_write_stages_reads_the_run_folder(tmp_path):
    """stages.json from a run folder's curves.h5 and scene.toml: the report of those curves
    with the scene's radius, loading and yield stress and the solver's bulk modulus
    (material.NeoHookean, bit for bit), written as the run's writer wrote it."""
    young, poisson = 12000.0, 0.35
    scene = scene_from_dict(
        {
            "particle": {"radius": R0},
            "material": {"young": young, "poisson": poisson, "yield_stress": SY},
            "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": 0.2, "steps": 20},
        }
    )
    cols = {"step": np.arange(21), **curves(21, 0.2)}
    cols["coalesced_x-y"] = cols["coalesced_x-y"].astype(int)
    cols["coalesced_x-z"] = np.zeros(21, int)
    (tmp_path / "scene.toml").write_text(scene_to_toml(scene))
    (tmp_path / "run.json").write_text(json.dumps({"format": RUN_FORMAT, "status": "completed"}))
    with h5py.File(tmp_path / "curves.h5", "w") as f:
        for name, values in cols.items():
            f.create_dataset(name, data=values)
    kappa = NeoHookean(young, poisson).bulk_modulus
    want = stages_report(cols, R0, (1.0, 1.0, 1.0), ("x", "y", "z"), SY, kappa)
    assert "elastic_asymptote_at_final_strain" in want["paper"]  # kappa is used
    path = write_stages(tmp_path)
    assert path.read_text() == json.dumps(want, indent=2) + "\n"
    assert read_stages(tmp_path) == want
