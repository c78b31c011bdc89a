"""Stage detection and the paper's estimates per loading (sphere_triax.analysis.stages)."""

import inspect

import numpy as np
import pytest

from sphere_triax.analysis.stages import loading_kind, paper_estimates, stages_report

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


def curves(n=12):
    s = np.linspace(0, 0.11, n)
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
