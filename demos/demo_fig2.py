# # Fig. 2 of Frenning (2013): uniaxial and proportional triaxial loading
#
# A sphere (R0 = 0.5 mm, E = 10 GPa, nu = 0.3, sy = 100 MPa) is compressed
#
# - (a) between two rigid plates (unconfined uniaxial: only the z walls exist), and
# - (b) by three pairs of walls moving at equal rates (proportional triaxial 1:1:1).
#
# Under confinement the force-strain curve goes through four stages: elastic (Hertz), local
# plastic flow under each contact, coalescence of the plastic zones (reduced stiffness),
# and elastic volume reduction once the displaced material fills the void (sharply
# increased stiffness). The stages are detected on the FE fields (`stages.json`, see
# `sphere_triax.analysis.stages`) and drawn with the paper's estimates: Johnson's cavity
# model at coalescence, F = 2 pi sy c^2 / 3 with c = r (uniaxial) and c = r / sqrt(2)
# (triaxial), and the elastic asymptote F = 4 r^2 kappa (1 - 8 r^3 / V0).
#
# Run: `python demos/demo_fig2.py --out results/fig2` (add `--coarse` for a quick look;
# `mpirun -n 2` works). Writes `fig2.png` and one result folder per loading.

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np
from mpi4py import MPI

from sphere_triax.analysis.model_limit import coalescence_force, elastic_asymptote_force
from sphere_triax.analysis.stages import write_stages
from sphere_triax.analysis.truncated_sphere import bulk_modulus
from sphere_triax.curves import load_curves
from sphere_triax.files import atomic_savefig
from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate

R0, E, NU, SY = 0.5, 1.0e4, 0.3, 100.0


def scenes(coarse: bool) -> dict:
    size = 0.12 if coarse else 0.05
    step = 0.02 if coarse else 0.01
    uni_end, tri_end = (0.16, 0.24) if coarse else (0.15, 0.25)
    common = {
        "material": {"young": E, "poisson": NU, "yield_stress": SY},
        # the numerics the figure was made with, named (the defaults change)
        "mesh": {"size": size, "pole_size": size, "patch_refinement": True},
        "newton": {"force_rtol": 0.0, "tangent": "exact"},
        "stepping": {"max_strain_increment": 0.01, "stiffening_limit": 1.25},
    }
    return {
        "uniaxial": scene_from_dict(
            {
                **common,
                "loading": {
                    "rates": [0.0, 0.0, 1.0],
                    "walls": ["z"],
                    "final_strain": uni_end,
                    "steps": round(uni_end / step),
                },
            }
        ),
        "triaxial": scene_from_dict(
            {
                **common,
                "loading": {
                    "rates": [1.0, 1.0, 1.0],
                    "final_strain": tri_end,
                    "steps": round(tri_end / step),
                },
            }
        ),
    }


def plot(out: Path) -> None:
    import matplotlib.pyplot as plt

    kappa = float(bulk_modulus(E, NU))
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(11, 4.5))
    for name, marker in (("uniaxial", "o"), ("triaxial", "s")):
        c = load_curves(out / name)
        axis = "z" if name == "uniaxial" else "x"
        strain, force = c[f"d_{axis}"] / R0, c[f"F_{axis}"]
        ax_a.plot(strain, force, marker=marker, ms=3, label=f"{name} (FEM)")
        kind = "uniaxial" if name == "uniaxial" else "triaxial"
        paper_strain = 0.10 if kind == "uniaxial" else 0.05
        f_cav = coalescence_force(R0 * (1 - paper_strain), SY, kind)
        ax_a.plot([paper_strain], [f_cav], "k*", ms=10)
        if name == "triaxial":
            stages = json.loads((out / name / "stages.json").read_text())
            ax_b.plot(strain, force, "s-", ms=3, label="1:1:1 (FEM)")
            e = np.linspace(0.15, strain[-1], 50)
            ax_b.plot(e, elastic_asymptote_force(R0 * (1 - e), kappa, R0), "k--",
                      label="elastic asymptote")  # fmt: skip
            ax_b.plot([paper_strain], [f_cav], "k*", ms=10, label="cavity model, c = r/sqrt 2")
            for key, colour in (
                ("first_yield", "tab:green"),
                ("coalescence", "tab:orange"),
                ("elastic_volume_reduction", "tab:red"),
            ):
                ev = stages.get(key)
                if ev:
                    ax_b.axvline(ev["strain"], color=colour, ls=":", label=key.replace("_", " "))
            ax_b.set_ylim(0, 1.2 * force[strain <= 0.2].max() + 1)
    ax_a.plot([], [], "k*", label="cavity model at the paper's coalescence strain")
    for ax, title in ((ax_a, "(a) uniaxial and triaxial"), (ax_b, "(b) stages, 1:1:1")):
        ax.set_xlabel("engineering strain d/R0")
        ax.set_ylabel("contact force F (N)")
        ax.set_title(title)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    ax_a.set_ylim(0, 150)
    fig.tight_layout()
    atomic_savefig(fig, out / "fig2.png", dpi=120)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", type=Path, default=Path("results/fig2"))
    p.add_argument("--coarse", action="store_true", help="coarse mesh, large steps (tests)")
    args = p.parse_args()
    for name, scene in scenes(args.coarse).items():
        outcome, _ = simulate(scene, args.out / name)
        if MPI.COMM_WORLD.rank == 0:
            write_stages(args.out / name)  # stages.json, from the run's curves.h5
            print(f"{name}: {outcome.message}")
    if MPI.COMM_WORLD.rank == 0:
        plot(args.out)
        print(f"wrote {args.out / 'fig2.png'}")


if __name__ == "__main__":
    main()
