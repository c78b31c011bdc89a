"""The four deformation stages of the paper (Sec. 4, Fig. 2b), detected on a run's curves.

Stage 1, elastic (Hertz), ends at **first yield**: the first reported step in which any
volume flowed plastically (``plastic_volume_fraction > 0``).

Stage 2, local plastic flow under each contact, ends at **coalescence**: the first step at
which one connected plastic zone joins two contact patches, or reaches from a contact the
symmetry plane where it meets the zone of the opposite contact (the solver's
``coalesced_*`` flags, see ``sphere_triax.plastic_zones``). Johnson's cavity model predicts
it at c = r (uniaxial) and c = r / sqrt(2) (proportional triaxial), F = 2 pi sy c^2 / 3; the
paper reads the coalescence strain off Fig. 2 for these two loadings only (0.10 and 0.05).

Stage 3, reduced stiffness, ends at the **onset of elastic volume reduction** (stage 4): the
first step after coalescence at which the tangent stiffness dF/d(strain) exceeds
``STAGE4_STIFFENING`` times the lowest stiffness seen since coalescence (the stage-3 slope)
and keeps exceeding it to the end of the run. The force approaches the bulk asymptote of
the box there, F_i = p(J_box) 4 r_j r_k with the material's p(J) = kappa/2 (1/J - J)
(the paper's Fig. 2b line, 4 r^2 kappa (1 - 8 r^3 / V0), is its linearised cube form).

Pure numpy: works on any code's curves (:func:`stages_report`). :func:`write_stages` writes
a finished run folder's stages.json from its curves.h5 and its resolved scene, after the
run (the command line's ``run``, ``batch`` and ``study``, the sweep's worker). Units: mm, N,
MPa.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sphere_triax.analysis.model_limit import coalescence_force, elastic_asymptote_force
from sphere_triax.analysis.past_impingement import bulk_asymptote_forces
from sphere_triax.analysis.truncated_sphere import bulk_modulus
from sphere_triax.curves import read_h5
from sphere_triax.files import atomic_write_text
from sphere_triax.run_folder import recorded_scene

#: The file of a run folder that holds the stages (docs/run-folder.md).
STAGES_FILE = "stages.json"

#: Stiffening (ratio of slopes) that marks the onset of stage 4. The stage-3 slope of a
#: coarse mesh scatters by a factor ~2 from step to step (contact nodes snapping on), so a
#: factor 2 fires early; at 5 the onset of a 1:1:1 run falls just before the strain at which
#: the particle would fill the cube of half-width r (8 r^3 = V0, strain 0.194).
STAGE4_STIFFENING = 5.0


def _event(mask: np.ndarray, strain: np.ndarray, force: np.ndarray) -> dict | None:
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return None
    k = int(idx[0])
    return {
        "step": k,
        "strain": float(strain[k]),
        "strain_before": float(strain[k - 1]) if k > 0 else 0.0,
        "force": float(force[k]),
    }


def detect_stages(
    strain: np.ndarray,
    force: np.ndarray,
    plastic_volume_fraction: np.ndarray,
    coalesced: np.ndarray,
) -> dict:
    """Events on one curve: ``strain`` of the fastest wall, ``force`` on it (N), per step."""
    strain, force = np.asarray(strain, float), np.asarray(force, float)
    yielded = np.asarray(plastic_volume_fraction) > 0
    coalesced = np.asarray(coalesced, bool)
    out = {
        "first_yield": _event(yielded, strain, force),
        "coalescence": _event(coalesced, strain, force),
        "elastic_volume_reduction": None,
        "definitions": {
            "first_yield": "first step with plastic_volume_fraction > 0",
            "coalescence": "first step with one connected yielding zone joining two contact "
            "patches, or a patch and its own symmetry plane",
            "elastic_volume_reduction": f"first step after coalescence from which dF/dstrain "
            f"stays above {STAGE4_STIFFENING} x the lowest slope since coalescence",
        },
    }
    c = out["coalescence"]
    if c is not None and len(strain) - c["step"] >= 3:
        k0 = c["step"]
        slope = np.diff(force[k0:]) / np.diff(strain[k0:])  # slope[j] on [k0+j, k0+j+1]
        running_min = np.minimum.accumulate(slope)
        stiff = slope > STAGE4_STIFFENING * running_min
        # onset: the first interval from which the stiffening persists to the end
        persistent = np.flip(np.logical_and.accumulate(np.flip(stiff)))
        idx = np.flatnonzero(persistent)
        if idx.size and running_min[idx[0]] > 0:
            k = k0 + int(idx[0])
            out["elastic_volume_reduction"] = {
                "step": k,
                "strain": float(strain[k]),
                "force": float(force[k]),
                "stage3_slope": float(running_min[idx[0]]),
                "stage4_slope": float(slope[idx[0]]),
            }
    return out


def paper_estimates(radius: float, yield_stress: float, strain: float, kind: str):
    """The paper's cavity-model estimate at ``strain`` (d/R0): 'uniaxial' (c = r) or
    'triaxial' (c = r / sqrt 2) coalescence of the plastic zones."""
    r = radius * (1.0 - strain)
    return {
        "r": r,
        "cavity_model_coalescence_force": float(coalescence_force(r, yield_stress, kind)),
    }


def loading_kind(rates, walls) -> str:
    """'uniaxial' (one moving wall pair, no other wall), 'closed_die' (one moving pair between
    fixed lateral walls), 'triaxial' (three equal rates) or 'general'."""
    moving = [i for i, v in enumerate(rates) if v > 0]
    if len(moving) == 1:
        return "uniaxial" if len(walls) == 1 else "closed_die"
    if len(moving) == 3 and max(rates) == min(rates):
        return "triaxial"
    return "general"


#: The paper's coalescence strains, read off Fig. 2 (nu 0.3, sy 100): only these two loadings.
PAPER_COALESCENCE_STRAIN = {"uniaxial": 0.10, "triaxial": 0.05}

#: Which cavity-model case applies: zones of opposite contacts meet at the centre (c = r) when
#: only one wall pair moves (uniaxial, closed die: the fixed walls carry little force while the
#: zones grow); zones of perpendicular loaded contacts meet at c = r / sqrt 2 otherwise
#: (for a general loading evaluated at the fastest wall's r, an approximation).
CAVITY_CASE = {
    "uniaxial": "uniaxial",
    "closed_die": "uniaxial",
    "triaxial": "triaxial",
    "general": "triaxial",
}


def stages_report(curves: dict, radius, rates, walls, yield_stress, kappa) -> dict:
    """stages.json content from a curves table (columns as in curves.h5)."""
    fastest = int(np.argmax(rates))
    axis = "xyz"[fastest]
    strain = np.asarray(curves[f"d_{axis}"]) / radius
    force = np.asarray(curves[f"F_{axis}"])
    flags = [np.asarray(v, bool) for k, v in curves.items() if k.startswith("coalesced_")]
    coalesced = np.any(flags, axis=0) if flags else np.zeros(strain.size, bool)
    report = detect_stages(strain, force, curves["plastic_volume_fraction"], coalesced)
    kind = loading_kind(rates, walls)
    report["loading"] = kind
    report["wall"] = axis
    cavity_kind = CAVITY_CASE[kind]
    if yield_stress is not None:
        paper_strain = PAPER_COALESCENCE_STRAIN.get(kind)
        report["paper"] = {
            "coalescence_strain_from_fig2": paper_strain,
            "cavity_model_case": cavity_kind,
            "at_paper_strain": None
            if paper_strain is None
            else paper_estimates(radius, yield_stress, paper_strain, cavity_kind),
        }
        if len(set(walls)) == 3 and max(rates) > 0:
            # the box of the walls holds V0 at this strain (for 1:1:1: 8 r^3 = V0); beyond,
            # the force approaches the bulk asymptote p(J_box) 4 r_j r_k
            direction = np.asarray(rates, float) / max(rates)
            void_filled = box_fill_strain(direction)
            report["paper"]["void_filled_strain"] = void_filled
            if void_filled is not None and strain[-1] > void_filled:
                r_end = radius - np.array([float(curves[f"d_{a}"][-1]) for a in "xyz"])
                forces = bulk_asymptote_forces(r_end, radius, kappa)
                entry = {
                    "strain": float(strain[-1]),
                    "force": float(forces[fastest]),
                    "forces": [float(f) for f in forces],
                    "measured_force": float(force[-1]),
                    "asymptote": "p(J_box) 4 r_j r_k, p = kappa/2 (1/J - J) (the material's "
                    "volumetric law), J_box = 8 r_x r_y r_z / V0",
                }
                if kind == "triaxial":  # the paper's Fig. 2b line: linear Eq. 6, cube only
                    entry["force_linear_paper"] = float(
                        elastic_asymptote_force(r_end[fastest], kappa, radius)
                    )
                report["paper"]["elastic_asymptote_at_final_strain"] = entry
        if report["coalescence"] is not None:
            report["paper"]["at_detected_coalescence"] = paper_estimates(
                radius, yield_stress, report["coalescence"]["strain"], cavity_kind
            )
    return report


def box_fill_strain(direction) -> float | None:
    """Strain s (fastest wall d / R0) at which the box of half-widths R0 (1 - s c_i) holds the
    initial volume, 8 prod(1 - s c_i) = 4 pi / 3 (c = direction, max 1); None if never."""
    c = np.asarray(direction, float)
    target = np.pi / 6.0

    def box(s):
        return float(np.prod(1.0 - s * c))

    if box(1.0) > target:
        return None
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if box(mid) > target else (lo, mid)
    return 0.5 * (lo + hi)


def run_stages(run_dir) -> dict:
    """stages.json content of the run in ``run_dir``: from its curves.h5 (every column,
    the coalescence flags among them) and its resolved scene.toml (radius, loading,
    material). Raises OSError, SceneError, KeyError for a folder without them."""
    run_dir = Path(run_dir)
    scene = recorded_scene(run_dir)
    m = scene.material
    return stages_report(
        read_h5(run_dir / "curves.h5"),
        scene.particle.radius,
        scene.loading.rates,
        scene.loading.walls,
        m.yield_stress,
        float(bulk_modulus(m.young, m.poisson)),
    )


def write_stages(run_dir) -> Path:
    """Write ``run_dir/stages.json`` (:func:`run_stages`) and return its path: the same bytes
    for the same curves and scene, so it can be written again at any time. Plain file
    I/O: call it on one process."""
    path = Path(run_dir) / STAGES_FILE
    atomic_write_text(path, json.dumps(run_stages(run_dir), indent=2) + "\n")
    return path


def read_stages(run_dir) -> dict | None:
    """A run folder's stages.json, or None if it has none (or an unreadable one)."""
    try:
        return json.loads((Path(run_dir) / STAGES_FILE).read_text())
    except (OSError, ValueError):
        return None


STAGE_NAMES = {1: "elastic", 2: "local plastic", 3: "coalesced", 4: "elastic volume reduction"}


def step_stages(d, stages: dict | None, radius: float) -> np.ndarray | None:
    """The stage (1-4) of every step of a run, from its stages.json content.

    The events' strains are those of the report's fastest wall (``stages["wall"]``): stage 2
    from first yield, 3 from coalescence, 4 from the onset of elastic volume reduction; an
    event that was not detected leaves the later stages unreached. None without a report.
    """
    if not stages or stages.get("wall") not in ("x", "y", "z"):
        return None
    strain = np.asarray(d, float)[:, "xyz".index(stages["wall"])] / radius
    out = np.ones(strain.shape, int)
    for key in ("first_yield", "coalescence", "elastic_volume_reduction"):
        event = stages.get(key)
        if event is None:
            break
        out += strain >= float(event["strain"]) - 1e-12
    return out
