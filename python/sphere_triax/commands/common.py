"""What the verbs of the command line share: the exit statuses, the user error, the
checks made on rank 0 for every rank, the notes on old scene keys, and the fit of run
folders (``fit``, and ``study`` after its runs)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from sphere_triax.run_folder import RunFolderError
from sphere_triax.runs.overrides import SpecError
from sphere_triax.scene import SceneError

EXIT_FAILURE = 1
EXIT_USER_ERROR = 2


class UsageError(ValueError):
    """A bad option or option combination: one line, exit status 2."""


USER_ERRORS = (UsageError, SceneError, RunFolderError, SpecError)


def one_line(text: str) -> str:
    return " ".join(str(text).split()) or "(no message)"


def print_notes(notes) -> None:
    """The notes on old and removed scene keys, once each (call on rank 0 only)."""
    for note in dict.fromkeys(notes):
        print(f"sphere-triax: note: {note}", file=sys.stderr, flush=True)


def decide_on_rank0(comm, check):
    """Run ``check`` on rank 0 and give every rank its result, or the same user error."""
    result, error = None, None
    if comm.rank == 0:
        try:
            result = check()
        except USER_ERRORS as e:
            error = str(e)
    result, error = comm.bcast((result, error), root=0)
    if error is not None:
        raise UsageError(error)
    return result


def fit(run_dirs, out: Path, consistency: str, allow_incomplete: bool = False, comm=None) -> int:
    """Fit Table 1 and write it: the inputs checked on rank 0, the materials fitted on all
    ranks of ``comm`` (each rank a share: analysis.fits.table1), the files written by rank 0."""
    from mpi4py import MPI

    from sphere_triax.analysis.assumptions import plot_assumptions
    from sphere_triax.analysis.table1 import (
        plot_fig3,
        table1,
        write_dem_parameters,
        write_table1,
    )
    from sphere_triax.run_folder import check_creatable, check_fit_inputs

    comm = comm or MPI.COMM_SELF

    def check():
        inputs = check_fit_inputs(run_dirs, allow_incomplete=allow_incomplete)
        check_creatable(out)
        return inputs

    inputs = decide_on_rank0(comm, check)
    try:
        result = table1(run_dirs, consistency=consistency, comm=comm)
    except (SceneError, ValueError, KeyError) as e:  # the same error on every rank
        raise UsageError(one_line(e)) from None

    def write():
        nonlocal result
        incomplete = [f"{i.folder} ({i.status})" for i in inputs if not i.complete]
        if incomplete:
            note = (
                f"Incomplete runs, fitted up to their last converged step: {', '.join(incomplete)}."
            )
            result = dataclasses.replace(
                result,
                notes=(note, *result.notes),
                options={**result.options, "incomplete_runs": incomplete},
            )
        out.mkdir(parents=True, exist_ok=True)
        paths = write_table1(result, out)
        write_dem_parameters(result, out)
        keys = [m.key for m in result.materials]
        for sy, nu in keys:
            plot_fig3(result, out / f"fig3_sy{sy:g}_nu{nu:g}.png", material=(sy, nu))
        for t in result.materials:
            if t.assumptions:
                plot_assumptions(
                    f"sy = {t.key[0]:g} MPa, nu = {t.key[1]:g}, H = {t.fit.H:.1f} MPa",
                    t.assumptions,
                    out / f"assumptions_sy{t.key[0]:g}_nu{t.key[1]:g}.png",
                )
        print(paths["md"].read_text(), end="")
        return 0

    return decide_on_rank0(comm, write)
