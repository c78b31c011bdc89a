"""Shared test set-up: the DOLFINx habits (collect garbage and synchronise after each test,
temporary folders made on rank 0 and broadcast) and small scene builders.

Under ``mpirun -n N`` a test that fails on one rank only would leave the other ranks in
its next collective call for ever; so a failure prints its report and ends every rank
(MPI_Abort). Assert on reduced data (:func:`on_every_rank`, ``comm.allreduce``), never on
one rank's arrays."""

from __future__ import annotations

import functools
import gc
import os
import re
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from mpi4py import MPI  # noqa: E402

from sphere_triax import compat  # noqa: E402,F401  (loads dolfinx_solver before petsc4py)
from sphere_triax.files import read_toml  # noqa: E402
from sphere_triax.scene import (  # noqa: E402
    SECTION_TYPES,
    Scene,
    SceneError,
    scene_from_dict,
    toml_value,
)

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent


COARSE_1_1_1 = REPO / "benchmarks" / "scenes" / "newton_1-1-1_h0.15_coarse.toml"


#: The sections of the numerical method, whose key names do not repeat across them.
NUMERICS = ("newton", "stepping", "constitutive")


def numerics(**keys) -> dict[str, dict]:
    """Keys of the newton, stepping and constitutive sections given by name alone
    (``max_strain_increment=0.01, tangent="symmetric"``), sorted into their sections."""
    out: dict[str, dict] = {}
    for key, value in keys.items():
        section = next((s for s in NUMERICS if key in SECTION_TYPES[s].__dataclass_fields__), None)
        if section is None:
            raise TypeError(f"{key} is not a key of [{'], ['.join(NUMERICS)}]")
        out.setdefault(section, {})[key] = value
    return out


def coarse_1_1_1(**keys) -> Scene:
    """The Newton tests' coarse 1:1:1 scene (benchmarks/scenes/newton_1-1-1_h0.15_coarse.toml,
    which `benchmarks/newton_budget.py --coarse` measures) with the :func:`numerics` keys
    given."""
    data = read_toml(COARSE_1_1_1, "scene file", SceneError)
    for section, table in numerics(**keys).items():
        data.setdefault(section, {}).update(table)
    return scene_from_dict(data)


#: The numerics of the tests' small scenes unless a test names others: sub-steps of 0.01,
#: Newton on the exact tangent to atol alone (cheap, and the tests of the stepping compare
#: forces at a level force_rtol would move).
TEST_NUMERICS = {"max_strain_increment": 0.01, "force_rtol": 0.0, "tangent": "exact"}


def coarse_uniaxial(final_strain: float, steps: int, material=None, contact=None, **keys) -> Scene:
    """One wall (z) on the coarse mesh (0.15 mm, pole 0.05 mm), sy 100 MPa, nu 0.3 unless
    ``material`` says otherwise, the default contact unless ``contact`` does, no fields:
    the small plastic scene of the stepping, restart and return-map tests, with
    :data:`TEST_NUMERICS` and the :func:`numerics` keys given over them."""
    return scene_from_dict(
        {
            "material": {"yield_stress": 100.0, "poisson": 0.3, **(material or {})},
            "loading": {"rates": [0, 0, 1.0], "walls": ["z"], "final_strain": final_strain,
                        "steps": steps},
            "mesh": {"size": 0.15, "pole_size": 0.05},
            "contact": contact or {},
            **numerics(**{**TEST_NUMERICS, **keys}),
            "output": {"field_interval": 0},
        }
    )  # fmt: skip


def small_scene_toml(
    final_strain: float,
    steps: int,
    mesh: dict,
    *,
    rates=(0.0, 0.0, 1.0),
    walls=("z",),
    yield_stress: float | None = 100.0,
    **sections,
) -> str:
    """The text of the tests' small scene files (for `sphere-triax run` and batches): the
    uniaxial (z) loading unless ``rates`` and ``walls`` say otherwise, sy 100 MPa (None:
    elastic), the ``mesh`` keys given and the other ``sections`` as tables of keys; every
    other key at its default. One key per line, so that a test can replace one."""
    tables = {"material": {} if yield_stress is None else {"yield_stress": yield_stress},
              "loading": {"rates": list(rates), **({"walls": list(walls)} if walls else {}),
                          "final_strain": final_strain, "steps": steps},
              "mesh": mesh, **sections}  # fmt: skip
    lines = []
    for name, table in tables.items():
        if table:
            lines += [f"[{name}]", *(f"{k} = {toml_value(v)}" for k, v in table.items())]
    return "\n".join(lines) + "\n"


def on_every_rank(flag) -> bool:
    """True when ``flag`` holds on every rank (what a rank-safe assertion asserts)."""
    return MPI.COMM_WORLD.allreduce(bool(flag), op=MPI.LAND)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    comm = MPI.COMM_WORLD
    if comm.size > 1 and report.failed:
        os.write(
            2,
            f"\n[rank {comm.rank} of {comm.size}] {item.nodeid} failed in {report.when}; "
            f"ending every rank:\n{report.longreprtext}\n".encode(errors="replace"),
        )
        comm.Abort(1)


@pytest.fixture(autouse=True)
def _collective_cleanup():
    yield
    gc.collect()
    MPI.COMM_WORLD.barrier()


def make_shared_tmp() -> Path:
    """A temporary folder made on rank 0 and broadcast, so that collective writers (XDMF)
    see one path on every rank."""
    comm = MPI.COMM_WORLD
    path = tempfile.mkdtemp(prefix="sphere-triax-") if comm.rank == 0 else None
    return Path(comm.bcast(path, root=0))


@pytest.fixture
def shared_tmp():
    return make_shared_tmp()


class SignalAfter:
    """interrupt.collective that reports SIGTERM once it has been called more than
    ``stop`` times (None: never): a run stopped at a chosen point of its Newton
    iterations, on every rank alike (the call count is the same on each)."""

    def __init__(self, original):
        self.original, self.calls, self.stop = original, 0, None

    def __call__(self, comm):
        self.calls += 1
        if self.stop is not None and self.calls > self.stop:
            return signal.SIGTERM
        return self.original(comm)


@pytest.fixture
def signal_after(monkeypatch) -> SignalAfter:
    """Counts the stepping's and Newton's signal checks; set ``.stop`` (and reset
    ``.calls``) to stop a run there. An uninterrupted run first gives the count to halve."""
    from sphere_triax import interrupt  # noqa: PLC0415

    stand_in = SignalAfter(interrupt.collective)
    monkeypatch.setattr(interrupt, "collective", stand_in)
    return stand_in


class FaultPlan:
    """A stepping.Solve (``simulate(scene, solve=...)``, ``run_loading(problem, solve=...)``)
    that reports a failed Newton solve, without running Newton, for every sub-step
    ``fails(strain_from, strain_to, retried)`` picks (strains of the load path; ``retried``:
    the sub-step is in a redo of its interval, stepping.Attempt.retry > 0, i.e. after an
    interval retry, step_policies.INTERVAL_RETRIES). Such a failure counts the scene's
    newton.max_iterations, as a Newton stopped at its cap does. Every other sub-step runs
    the problem's Newton. ``failures``: how many it made fail (this process's runs).

    A failure picked by a rule is the same on every platform: the tests of the stepping's
    bookkeeping and recovery must not hang on where a real Newton happens to fail (DOLFINx
    0.9 and 0.11 differ there by a few iterations)."""

    def __init__(self, fails):
        self.fails, self.failures = fails, 0

    def __call__(self, problem, attempt):
        from sphere_triax.newton import StepResult  # noqa: PLC0415

        if self.fails(attempt.strain_from, attempt.strain_to, attempt.retry > 0):
            self.failures += 1
            n = problem.scene.newton.max_iterations
            return StepResult(False, n, -5, [1.0] * (n + 1))
        return problem.solve()


def stop_halfway_and_resume(scene: Scene, out, signal_after: SignalAfter):
    """(the uninterrupted run, the run of ``scene`` in ``out`` stopped by a signal halfway
    through the uninterrupted run's signal checks, and its resume from the checkpoint)."""
    from sphere_triax.simulation import simulate  # noqa: PLC0415

    reference, _ = simulate(scene)
    assert reference.completed
    signal_after.calls, signal_after.stop = 0, signal_after.calls // 2
    stopped, _ = simulate(scene, out)
    assert stopped.interrupted and not stopped.completed
    signal_after.stop = None
    resumed, _ = simulate(scene, out, resume=True)
    assert resumed.completed
    return reference, stopped, resumed


def mpirun() -> list[str]:
    """The venv's mpirun (mpich from the dolfinx-solver-real wheel), else the system's."""
    for cand in (VENV_BIN / "mpirun", VENV_BIN / "mpiexec"):
        if cand.exists():
            return [str(cand)]
    return ["mpirun"]


@functools.cache
def mpirun_is_openmpi() -> bool:
    """Whether :func:`mpirun` is Open MPI's (the Debian image's 5.0, prterun) rather than
    mpich's Hydra (the venv's): the two differ in what reaches the ranks (see below)."""
    try:
        out = subprocess.run([*mpirun(), "--version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return False
    return "Open MPI" in out.stdout + out.stderr


#: Open MPI frames each message of its own between two lines of this (74 dashes).
OPENMPI_FRAME = "-" * 74
#: and starts each log line of its runtime (PRRTE, PMIx) with "[host:pid] ", e.g.
#: "[2ac7232730f7:00043] PMIX ERROR: PMIX_ERR_UNREACH in file ...pmix_server.c at line 3184"
#: (seen when a rank exits 2 while the server still talks to it).
OPENMPI_LOG_LINE = re.compile(r"\[[^\]\s]+:\d+\] ")


def ours(stderr: str) -> list[str]:
    """The lines of ``stderr`` that our processes wrote. Open MPI's mpirun appends its own
    framed report when a rank exits non-zero ('prterun detected that one or more processes
    exited with non-zero status ...', the process name, 'Exit code: 2'), from one
    :data:`OPENMPI_FRAME` line to the next, and its runtime may log a line of its own
    (:data:`OPENMPI_LOG_LINE`): both are dropped under Open MPI. Under mpich nothing is
    dropped, so a test stays as strict there as before."""
    lines = stderr.splitlines()
    if not mpirun_is_openmpi():
        return lines
    kept, framed = [], False
    for line in lines:
        if line.strip() == OPENMPI_FRAME:
            framed = not framed
        elif not framed and not OPENMPI_LOG_LINE.match(line):
            kept.append(line)
    return kept


def _descendants(pid: int) -> list[int]:
    """Every living process below ``pid`` (children, grandchildren, ...; from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue  # ended meanwhile
        ppid = int(stat.rsplit(")", 1)[1].split()[1])  # field 4; the name may hold spaces
        children.setdefault(ppid, []).append(int(entry.name))
    found, todo = [], [pid]
    while todo:
        below = children.get(todo.pop(), [])
        found += below
        todo += below
    return found


def _send(pids, signum) -> None:
    for pid in pids:
        try:
            os.kill(pid, signum)
        except ProcessLookupError:
            pass


def kill_job(proc: subprocess.Popen, signum) -> None:
    """``signum`` to mpirun and every process below it, as a scheduler kills a job (SLURM:
    every process of its cgroup). Not os.killpg: Open MPI's mpirun puts each rank in a
    process group of its own (and mpich's ranks are in sessions of their own), so the
    launcher's group does not hold the ranks, and ranks outliving a killed Open MPI mpirun
    keep running."""
    _send([*_descendants(proc.pid), proc.pid], signum)


def signal_ranks(proc: subprocess.Popen, signum) -> None:
    """``signum`` to the ranks of the job that ``proc`` (mpirun) launched, and not to the
    launcher: what srun does with a SIGTERM from SLURM. Open MPI's mpirun does not forward
    SIGINT or SIGTERM (it sends the ranks SIGTERM, then SIGKILL about 0.2 s later, and exits
    1), so there a clean stop has to reach the ranks themselves. The ranks are the
    processes below mpirun that run this interpreter."""
    exe = os.path.realpath(sys.executable)

    def runs_python(pid):
        try:
            return os.path.realpath(f"/proc/{pid}/exe") == exe
        except OSError:
            return False

    _send([pid for pid in _descendants(proc.pid) if runs_python(pid)], signum)
