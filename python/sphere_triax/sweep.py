"""A sweep: points (scene overrides) x loadings, one standard run folder each, resumable.

    sphere-triax study SWEEP.toml --out DIR [--only NAME...] [--part K/N] [--np N]

The sweep file (benchmarks/front.toml is the real one)::

    base = "scene.toml"            # a scene relative to this file, or a [base] table;
                                   # no [loading]: the loadings and strains below set it
    [sweep]                        # optional
    strains = [0.05, 0.1, 0.15]    # the checked strains: every run reports exactly these
    model_hardness = 182.2         # MPa, H of the analytic point (default: the paper's
                                   # Table 1 H of the material, else 1.8 sy)
    reference = "NAME"             # the point the reference is built on (default: finest)
    [loadings]                     # rates and walls
    uniaxial = {rates = [0.0, 0.0, 1.0], walls = ["z"]}
    "1:1:1" = {rates = [1.0, 1.0, 1.0]}
    [[point]]                      # scene overrides "section.key"; name optional
    name = "fine"
    "mesh.size" = 0.05
    [[grid]]                       # every combination of its axes; "a,b" zips two keys
    "mesh.size,mesh.pole_size" = [[0.1, 0.025], [0.08, 0.02]]
    "stepping.max_strain_increment" = [0.01, 0.005]
    [fit]                          # optional: H over the four Table 1 loadings
    point = "NAME"                 # at this point's settings, into DIR/fit/ (--only fit)
    strain_step = 0.01             # reported strain increment of those runs
    final_strains = {"1:1:1" = 0.2, "1:1:0.5" = 0.22, "1:0.5:0.5" = 0.28, "1:1:0.25" = 0.23}

The format is the one spec format of runs/spec.py (a spec with [loadings]).

Each (point, loading) runs in a process of its own (``python -m sphere_triax.after_run
FOLDER``: the run, its sweep.json, then its stages; under ``mpirun -n N`` with ``--np N``)
into DIR/runs/POINT/LOADING/, a standard result folder, plus ``sweep.json`` (what the run
cost: wall time, Newton iterations of every run it made, the time split, peak memory) and
``sweep.log``. One process per run gives each
run its own peak memory and keeps a crash from ending the sweep. A run whose folder holds a
completed run.json of the same resolved scene and its sweep.json is skipped, so a sweep is
resumed by running the same command, and can be run in parts (``--part k/n``, ``--only``).

With ``--results RESULTS`` each finished run gets a row in RESULTS/ledger.jsonl (runs/
ledger.py: its scene, status, forces at the checked strains and cost, about 1 kB; the [fit]
runs keep their files), the file that is committed, and a run completed there counts as
done: the sweep goes on from its committed ledger on another machine, or after DIR is
lost.

A scene key under its old name (scene.MOVED_KEYS) names the same point as its new name (its
derived name too) and gets a note; so does a removed key given with the behaviour that
remains (scene.REMOVED_KEYS), which is left out.
This module never imports DOLFINx outside the worker.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import logging
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sphere_triax import interrupt
from sphere_triax.estimate import cpu_model
from sphere_triax.files import atomic_write_text
from sphere_triax.runs.ledger import COST, LEDGER, is_done, ledger_rows, run_state
from sphere_triax.runs.overrides import SpecError
from sphere_triax.runs.spec import (
    Run,
    Spec,
    load_spec,
)
from sphere_triax.scene import (
    Scene,
    load_scene,
    scene_from_dict,
    scene_to_toml,
)

#: A sweep is a spec with [loadings]; its runs are the spec's runs.
Sweep, SweepRun, SweepError = Spec, Run, SpecError
INPUT, LOG = "sweep_input.toml", "sweep.log"


def load_sweep(path: str | Path) -> Sweep:
    """A spec file with [loadings] (runs/spec.py): every scene resolved and checked."""
    return load_spec(path, need_loadings=True, what="sweep file")


def select(spec: Spec, only=(), part: str | None = None) -> list[Run]:
    """The runs of ``--part k/n`` (every n-th run of the file's order, from the k-th) that
    ``--only`` names (point, loading or point/loading names)."""
    runs = list(spec.jobs)
    if part is not None:
        m = re.fullmatch(r"(\d+)/(\d+)", part.strip())
        if not m or not 1 <= int(m[1]) <= int(m[2]):
            raise SpecError(f"--part {part}: expected K/N with 1 <= K <= N, e.g. 1/3")
        k, n = int(m[1]), int(m[2])
        runs = runs[k - 1 :: n]
    if only:
        names = set()
        for name in only:
            known = (
                name in spec.points
                or name in spec.loadings
                or any(name in (r.name, r.point) for r in spec.jobs)
            )
            if not known:
                some = ", ".join(list(spec.points)[:6]) + (", ..." if len(spec.points) > 6 else "")
                raise SpecError(f"--only {name}: no such point, loading or point/loading ({some})")
            names.add(name)
        runs = [r for r in runs if {r.point, r.loading, r.name} & names]
    return runs


# ------------------------------------------------------------------------------ running
def mpirun_command() -> str | None:
    here = Path(sys.executable).parent
    for name in ("mpirun", "mpiexec"):
        if (here / name).exists():
            return str(here / name)
    return shutil.which("mpirun")


def worker_command(folder: Path, np: int = 1) -> list[str]:
    cmd = [sys.executable, "-m", "sphere_triax.after_run", str(folder)]
    if np > 1:
        cmd = [mpirun_command() or "mpirun", "-n", str(np), *cmd]
    return cmd


@dataclass
class SweepProgress:
    ran: list[str] = dataclasses.field(default_factory=list)
    skipped: list[str] = dataclasses.field(default_factory=list)
    failed: list[str] = dataclasses.field(default_factory=list)
    #: the SIGINT/SIGTERM/SIGUSR1 that stopped the sweep (0 = none); its run was stopped too
    interrupted: int = 0


def run_child(cmd: list[str], log) -> int:
    """Run one worker (or its mpirun) and return its exit status. Under
    interrupt.handling(), a signal to the sweep is passed on to it as SIGTERM, and the
    sweep waits for it: a run never outlives the sweep that started it. The child runs
    detached from the terminal (setsid), so a terminal's Ctrl-C reaches it only through
    here, once."""
    proc = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True
    )
    try:
        while True:
            try:
                return proc.wait(timeout=0.2)
            except subprocess.TimeoutExpired:
                if interrupt.requested():
                    proc.send_signal(signal.SIGTERM)
                    return proc.wait()
    finally:
        if proc.poll() is None:  # an exception here (a second signal ends us at once)
            proc.kill()
            proc.wait()


def warm_up_scene(scene: Scene) -> Scene:
    """A tiny scene with the forms of ``scene`` (degree, quadrature degree, walls, material
    law, return map; the numbers are Constants and do not change the code).
    Run before the first run of its kind, it fills the form cache, so that no timed run
    pays the JIT compilation (a minute or more the first time)."""
    m, radius = scene.material, scene.particle.radius
    material = {"young": m.young, "poisson": m.poisson}
    if m.yield_stress is not None:
        material["yield_stress"] = m.yield_stress
    return scene_from_dict(
        {
            "particle": {"radius": radius},
            "material": material,
            "loading": {
                "rates": list(scene.loading.rates),
                "walls": list(scene.loading.walls),
                "output_strains": [0.002],
            },
            "mesh": {
                "size": 0.6 * radius,
                "degree": scene.mesh.degree,
                "quadrature_degree": scene.mesh.resolved_quadrature_degree(),
            },
            "stepping": {"max_strain_increment": 0.002},
            "constitutive": {"return_map": scene.constitutive.return_map},
            "output": {"field_interval": 0},
        }
    )


def _warm_up(out: Path, scene: Scene, np: int) -> bool:
    folder = Path(tempfile.mkdtemp(dir=out, prefix=".warm-up."))
    try:
        atomic_write_text(folder / INPUT, scene_to_toml(scene))
        with open(folder / LOG, "w") as log:
            return run_child(worker_command(folder, np), log) == 0
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def run_sweep(
    out: Path,
    runs: list[SweepRun],
    np: int = 1,
    echo=print,
    warm_up: bool = True,
    results: Path | None = None,
) -> SweepProgress:
    """Run every run not done yet, one process each, one after the other (timings are
    only comparable when nothing else runs); with ``warm_up``, a tiny run of the same
    forms first for each kind of run (see :func:`warm_up_scene`), untimed. With
    ``results`` (RESULTS), a run completed in its ledger is done.
    A signal (caught by the caller's interrupt.handling()) stops the run in progress and
    the sweep; the same call runs that run again."""
    progress = SweepProgress()
    warmed: set[str] = set()
    rows = ledger_rows(results)
    for run in runs:
        if interrupt.requested():
            break
        folder = Path(out) / run.folder
        if is_done(out, run, rows):
            progress.skipped.append(run.name)
            where = "" if is_done(out, run) else f" (in {Path(results) / LEDGER})"
            echo(f"{run.name}: completed earlier{where}, skipped")
            continue
        kind = scene_to_toml(warm_up_scene(run.scene))
        if warm_up and kind not in warmed:
            warmed.add(kind)
            t0 = time.perf_counter()
            ok = _warm_up(Path(out), warm_up_scene(run.scene), np)
            state = "forms compiled or cached" if ok else "FAILED (the run will compile)"
            echo(f"warm-up for {run.name}: {state}, {time.perf_counter() - t0:.1f} s")
        folder.mkdir(parents=True, exist_ok=True)
        (folder / COST).unlink(missing_ok=True)  # never pair an old cost with a new run
        atomic_write_text(folder / INPUT, scene_to_toml(run.scene))
        echo(f"{run.name}: running ...")
        with open(folder / LOG, "w") as log:
            code = run_child(worker_command(folder, np), log)
        cost = run_state(out, run)
        signum = interrupt.requested()
        if signum and (cost is None or cost["status"] != "completed"):
            echo(f"{run.name}: stopped by {interrupt.name(signum)}")
            break  # a run that completed as the signal came counts as any other
        progress.ran.append(run.name)
        if cost is not None and cost["status"] == "completed":
            echo(
                f"{run.name}: completed in {cost['wall_s']:.1f} s, "
                f"{cost['newton_iterations']} Newton iterations"
            )
        else:
            progress.failed.append(run.name)
            why = cost["message"] if cost else f"exit status {code}"
            echo(f"{run.name}: did not complete ({why}); see {folder / LOG}")
    progress.interrupted = interrupt.requested()
    return progress


# ------------------------------------------------------------------------------- worker
def run_cost(scene: Scene, outcome, problem, wall: float, comm) -> dict[str, Any]:
    """What one sweep run cost, over every run it made (a Richardson run: both), reduced
    over ranks: the slowest rank's times, the largest process's peak memory."""
    import resource

    from mpi4py import MPI

    from sphere_triax import compat

    runs = [outcome] + ([outcome.companion] if outcome.companion is not None else [])

    def counted(o, key):
        """Summed over the records, and the work after the last one (a stopped or
        interrupted run's last interval, in its final state)."""
        after = getattr(o.state, key) if o.state is not None else 0
        return sum(getattr(r, key) for r in o.records) + after

    its = [counted(o, "newton_iterations") for o in runs]
    timings = {
        k: comm.allreduce(sum(o.timings.get(k, 0.0) for o in runs), op=MPI.MAX)
        for k in ("residual", "jacobian", "snes", "history")
    }
    # the final state's elapsed time: a run that stopped also spent its failed attempts
    stepping = sum(o.state.wall_time if o.state else o.records[-1].wall_time for o in runs)
    stepping = comm.allreduce(stepping, op=MPI.MAX)
    wall = comm.allreduce(wall, op=MPI.MAX)
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB
    assembly = timings["jacobian"] + timings["residual"]
    return {
        "scene": scene_to_toml(scene),
        "status": "completed" if outcome.completed else "stopped",
        "message": outcome.message,
        "wall_s": wall,
        "stepping_s": stepping,
        "setup_s": wall - stepping,
        "newton_iterations": sum(its),
        "newton_iterations_per_run": its,
        "substeps": sum(counted(o, "substeps") for o in runs),
        "cutbacks": sum(counted(o, "cutbacks") for o in runs),
        # Newton iterations not kept: failed attempts, sub-steps a retry redid (stepping.py)
        "failed_newton_iterations": sum(counted(o, "failed_iterations") for o in runs),
        "timings_s": timings,
        "assembly_s": assembly,
        "linear_solve_s": timings["snes"] - assembly,
        "history_s": timings["history"],
        "peak_rss_mb": comm.allreduce(rss_mb, op=MPI.MAX),
        "peak_rss_mb_all_ranks": comm.allreduce(rss_mb, op=MPI.SUM),
        "mpi_size": comm.size,
        "num_dofs": problem.num_dofs(),
        "machine": f"{platform.node()} ({cpu_model()}, {os.cpu_count()} cores)",
        # 1-minute load average at the end of the run: a run timed while other jobs shared
        # the cores shows it here (one process alone on an idle machine: about 1)
        "load_average_1min": os.getloadavg()[0],
        "dolfinx_version": compat.DOLFINX_VERSION,
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


def run_worker(folder: Path) -> int:
    """Run FOLDER/sweep_input.toml into FOLDER, then write FOLDER/sweep.json (rank 0)."""
    from mpi4py import MPI

    from sphere_triax import compat  # noqa: F401  (dolfinx_solver before petsc4py)
    from sphere_triax.simulation import simulate

    comm = MPI.COMM_WORLD
    logging.basicConfig(
        level=logging.INFO if comm.rank == 0 else logging.WARNING, format="%(message)s"
    )
    try:
        scene = load_scene(folder / INPUT)
        t0 = time.perf_counter()
        outcome, problem = simulate(scene, folder, comm)
        cost = run_cost(scene, outcome, problem, time.perf_counter() - t0, comm)
        if comm.rank == 0:
            atomic_write_text(folder / COST, json.dumps(cost, indent=2) + "\n")
        comm.barrier()
        return 0 if outcome.completed else 1
    except Exception:
        import traceback

        traceback.print_exc()
        sys.stderr.flush()
        if comm.size > 1:
            comm.Abort(1)
        return 1
