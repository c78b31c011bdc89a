"""Command line: ``sphere-triax run SCENE.toml --out DIR`` and ``sphere-triax check SCENE``.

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


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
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
