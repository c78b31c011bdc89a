"""Command line of sphere-triax.

    sphere-triax run SCENE.toml --out DIR       simulate one scene
    sphere-triax check SCENE.toml               validate a scene, print it resolved
    sphere-triax fit RUN_DIR... --out DIR       hardness fits, Table 1, Fig. 3, DEM parameters
    sphere-triax study PRESET --out DIR         the Table 1 matrix (resumable), then fit

User errors (bad scene, missing file, unusable output folder) print one line and exit 2.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from sphere_triax.scene import SceneError, load_scene

EXIT_USER_ERROR = 2


def _petsc_option(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.lstrip("-"), value


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sphere-triax", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate a scene and write its result folder")
    run.add_argument("scene", type=Path)
    run.add_argument("--out", type=Path, required=True, help="result folder")
    run.add_argument(
        "--petsc-option",
        "-p",
        action="append",
        default=[],
        type=_petsc_option,
        metavar="KEY=VALUE",
        help="PETSc option for the SNES/KSP (without prefix), e.g. -p snes_max_it=40",
    )
    run.add_argument("--quiet", "-q", action="store_true", help="no per-step log")
    check = sub.add_parser("check", help="validate a scene and print it resolved")
    check.add_argument("scene", type=Path)
    fit = sub.add_parser("fit", help="fit the hardness over run folders: Table 1, Fig. 3")
    fit.add_argument("runs", type=Path, nargs="+", help="run folders (scene.toml + curves)")
    fit.add_argument("--out", type=Path, required=True)
    fit.add_argument("--consistency", choices=("first_order", "exact"), default="first_order")
    study = sub.add_parser("study", help="run the Table 1 matrix at a preset, then fit")
    study.add_argument("preset", choices=("ci", "medium", "paper"))
    study.add_argument("--out", type=Path, required=True)
    study.add_argument("--quiet", "-q", action="store_true")
    return p


def _print_table(records, radius: float) -> None:
    print(f"{'step':>4} {'strain':>8} {'F_x [N]':>11} {'F_y [N]':>11} {'F_z [N]':>11} {'its':>4}")
    for r in records:
        f = r.force
        strain = max(r.displacement) / radius
        print(
            f"{r.step:4d} {strain:8.4f} {f[0]:11.4f} {f[1]:11.4f} {f[2]:11.4f} "
            f"{r.newton_iterations:4d}"
        )


def _fit(run_dirs, out: Path, consistency: str) -> int:
    from sphere_triax.analysis.table1 import (
        plot_fig3,
        table1,
        write_dem_parameters,
        write_table1,
    )

    for d in run_dirs:
        if not (d / "scene.toml").is_file():
            print(f"sphere-triax: error: {d}: no scene.toml (not a run folder)", file=sys.stderr)
            return EXIT_USER_ERROR
        if not ((d / "curves.h5").is_file() or (d / "curves.csv").is_file()):
            print(f"sphere-triax: error: {d}: no curves.h5 or curves.csv", file=sys.stderr)
            return EXIT_USER_ERROR
    try:
        result = table1(run_dirs, consistency=consistency)
    except (SceneError, ValueError, KeyError) as e:
        print(f"sphere-triax: error: {e}", file=sys.stderr)
        return EXIT_USER_ERROR
    out.mkdir(parents=True, exist_ok=True)
    paths = write_table1(result, out)
    write_dem_parameters(result, out)
    keys = [m.key for m in result.materials]
    for sy, nu in keys:
        plot_fig3(result, out / f"fig3_sy{sy:g}_nu{nu:g}.png", material=(sy, nu))
    print(paths["md"].read_text(), end="")
    return 0


def _study(preset: str, out: Path, quiet: bool) -> int:
    from mpi4py import MPI

    from sphere_triax.simulation import simulate
    from sphere_triax.study import is_done, study_scenes

    comm = MPI.COMM_WORLD
    logging.basicConfig(
        level=logging.WARNING if quiet or comm.rank != 0 else logging.INFO, format="%(message)s"
    )
    scenes = study_scenes(preset)
    failed = []
    for name, scene in scenes.items():
        run_dir = out / name
        if comm.bcast(is_done(run_dir, scene) if comm.rank == 0 else None, root=0):
            if comm.rank == 0:
                print(f"{name}: already completed")
            continue
        outcome, _ = simulate(scene, run_dir, comm)
        if comm.rank == 0:
            print(f"{name}: {outcome.message}", flush=True)
        if not outcome.completed:
            failed.append(name)
    status = 0
    if comm.rank == 0:
        status = _fit([out / n for n in scenes], out / "table1", "first_order")
        if failed:
            print(f"sphere-triax: {len(failed)} runs stopped early: {', '.join(failed)}")
    return status or (1 if failed else 0)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "fit":
        return _fit(args.runs, args.out, args.consistency)
    if args.command == "study":
        return _study(args.preset, args.out, args.quiet)
    try:
        scene = load_scene(args.scene)
    except SceneError as e:
        print(f"sphere-triax: error: {e}", file=sys.stderr)
        return EXIT_USER_ERROR
    if args.command == "check":
        from sphere_triax.scene import scene_to_toml

        print(scene_to_toml(scene), end="")
        return 0
    if args.out.exists() and not args.out.is_dir():
        print(f"sphere-triax: error: --out {args.out}: exists and is not a folder", file=sys.stderr)
        return EXIT_USER_ERROR

    from mpi4py import MPI

    from sphere_triax.simulation import simulate

    comm = MPI.COMM_WORLD
    logging.basicConfig(
        level=logging.WARNING if args.quiet or comm.rank != 0 else logging.INFO,
        format="%(message)s",
    )
    outcome, problem = simulate(scene, args.out, comm, dict(args.petsc_option))
    if comm.rank == 0:
        _print_table(outcome.records, scene.particle.radius)
        print(f"{outcome.message}; results in {args.out}")
    return 0 if outcome.completed else 1


if __name__ == "__main__":
    sys.exit(main())
