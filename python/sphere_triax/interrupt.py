"""SIGINT, SIGTERM and SIGUSR1 as a request to stop at the next converged state (no DOLFINx).

A batch scheduler (SLURM) sends SIGTERM and, about 30 s later, SIGKILL; Ctrl-C sends SIGINT.
SIGUSR1 is the stop that both launchers hand on: mpich's mpirun forwards SIGINT, SIGTERM and
SIGUSR1 to every rank, but Open MPI's (5.0, prterun) forwards only SIGUSR1 (and SIGUSR2,
SIGTSTP, SIGCONT, ...): on SIGINT or SIGTERM it sends the ranks SIGTERM and SIGKILL about
0.2 s later, exits 1 and drops their output, so under Open MPI `kill -USR1 <mpirun>` (or
SLURM's `--signal=USR1@120`) is the way to stop a job cleanly.
The handler only records the signal: the load stepping and the SNES monitor ask
:func:`collective` between sub-steps and at every Newton iteration, and since that is an
allreduce, every rank stops at the same point even when only one of them got the signal.
The run then writes its last converged state (curves, checkpoint, run.json 'interrupted')
and exits with 128 + the signal number (130, 143, 138). A second signal ends the process at
once: every result file is written under a temporary name and renamed, so even that
leaves the folder consistent (resume removes the stale temporaries).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys

from mpi4py import MPI

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)

_received = 0  # the first signal number received, 0 = none


def _handler(signum, _frame) -> None:
    global _received
    if _received:
        os.write(2, f"sphere-triax: {signal.Signals(signum).name} again: exiting now\n".encode())
        os._exit(128 + signum)
    _received = signum


def requested() -> int:
    """The signal this process received (0 = none); rank-local, see :func:`collective`."""
    return _received


def collective(comm) -> int:
    """The signal any rank of ``comm`` received (0 = none): the same on every rank, so a
    decision taken on it is collective. Call it on every rank at the same point."""
    return comm.allreduce(_received, op=MPI.MAX)


def exit_status(signum: int) -> int:
    return 128 + signum


def name(signum: int) -> str:
    return signal.Signals(signum).name


@contextlib.contextmanager
def handling():
    """Install the handlers for the duration of a run (main thread only), then put the old
    ones back and forget the signal, so an in-process caller (the tests) is unaffected."""
    global _received
    _received = 0
    previous = {}
    with contextlib.suppress(ValueError):  # not the main thread: leave signals alone
        for s in SIGNALS:
            previous[s] = signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        _received = 0
        sys.stderr.flush()


__all__ = ["collective", "exit_status", "handling", "name", "requested"]
