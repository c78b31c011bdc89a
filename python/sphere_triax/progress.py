"""What a user sees while a run or a batch goes: on a terminal a tqdm bar (a run's strain,
forces, Newton iterations and ETA; a batch's jobs done of those to run), otherwise plain
lines that a log file or a batch system's output keeps (``run``: one per sub-step; a batch:
one per job start and end). Only world rank 0 prints; ``-q`` prints neither.

The bar goes to stderr when stderr is a terminal (``isatty``); anything logged meanwhile is
written above it, except the per-sub-step lines (logger ``sphere_triax.steps``), which the
bar replaces. No MPI here: the callers decide which rank gets a bar.
"""

from __future__ import annotations

import logging
import os
import sys
from contextlib import contextmanager
from typing import TextIO

from tqdm import tqdm

#: The logger of the per-sub-step lines (stepping.py): plain lines, or replaced by the bar.
STEP_LOGGER = "sphere_triax.steps"
RUN_BAR_FORMAT = "{percentage:3.0f}%|{bar:12}| {elapsed}<{remaining} {desc}"
JOBS_BAR_FORMAT = "{percentage:3.0f}%|{bar:12}| {elapsed}<{remaining} {desc}"


def is_terminal(stream) -> bool:
    """Whether ``stream`` is a terminal (a closed or file-less stream is not)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


def _width(stream) -> dict:
    """tqdm's size options: follow the terminal's size, or 100 columns and 20 rows where it
    reports none (a pseudo-terminal without a size hides tqdm's bar; a test's stream)."""
    try:
        size = os.get_terminal_size(stream.fileno())
    except (AttributeError, ValueError, OSError):
        return {"ncols": 100, "nrows": 20}
    if size.columns > 0 and size.lines > 0:
        return {"dynamic_ncols": True}
    return {"ncols": size.columns or 100, "nrows": size.lines or 20}


def force_text(force) -> str:
    """The wall forces as the bar shows them (4 significant digits, N)."""
    return " ".join(f"{f:.4g}" for f in force)


class RunBar:
    """One run's bar: ``begin`` for each run of a scene (a Richardson pair has two, one
    after the other on one process), ``substep`` after each converged sub-step, ``record``
    at each reported step (the forces), ``close`` at the end. The bar's length is the load
    path's time (the strain may go down on an unloading path); the ETA is tqdm's, from the
    recent rate, so it grows when plastic steps get harder."""

    def __init__(self, stream: TextIO):
        self.stream = stream
        self.bar: tqdm | None = None
        self.label = "run"
        self.steps = 0
        self.step = 0
        self.strain = 0.0
        self.iterations = 0
        self.force = None

    def begin(self, scene, label: str = "run", time: float = 0.0) -> None:
        self.close()
        report = scene.report_times()
        total = report[-1][0]
        self.label, self.steps, self.step, self.iterations, self.force = (
            label,
            len(report),
            0,
            0,
            None,
        )
        self.strain = scene.loading.strain_at(time / scene.time_scale())
        self.bar = tqdm(
            total=total,
            initial=min(time, total),
            file=self.stream,
            bar_format=RUN_BAR_FORMAT,
            **_width(self.stream),
            mininterval=0.0,
            leave=True,
        )
        self._show()

    def substep(self, step: int, time: float, strain: float, iterations: int) -> None:
        self.step, self.strain, self.iterations = step, strain, iterations
        if self.bar is not None:
            self.bar.update(min(time, self.bar.total) - self.bar.n)
            self._show()

    def record(self, record) -> None:
        self.force = record.force
        self._show()

    def text(self) -> str:
        text = f"{self.label}: strain {self.strain:.4f} step {self.step}/{self.steps}"
        text += f" Newton {self.iterations}"
        if self.force is not None:
            text += f" F {force_text(self.force)} N"
        return text

    def _show(self) -> None:
        if self.bar is not None:
            self.bar.set_description_str(self.text(), refresh=True)

    def write(self, text: str) -> None:
        """A line above the bar."""
        if self.bar is None:
            print(text, file=self.stream, flush=True)
        else:
            self.bar.write(text, file=self.stream)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class _AboveTheBar(logging.Handler):
    """Log lines written above the bar; the per-sub-step lines dropped (the bar shows them)."""

    def __init__(self, bar: RunBar):
        super().__init__()
        self.bar = bar

    def emit(self, record: logging.LogRecord) -> None:
        if record.name == STEP_LOGGER:
            return
        try:
            self.bar.write(self.format(record))
        except Exception:  # noqa: BLE001 (logging's own rule: never raise from emit)
            self.handleError(record)


@contextmanager
def run_output(rank: int, quiet: bool, stream: TextIO | None = None):
    """The log output of one ``run`` on this process; yields its RunBar (rank 0, a terminal,
    not quiet) or None. Rank 0 logs INFO (the plain per-sub-step lines unless a bar replaces
    them), the other ranks and ``quiet`` only warnings."""
    stream = sys.stderr if stream is None else stream
    logger = logging.getLogger("sphere_triax")
    talk = rank == 0 and not quiet
    bar = RunBar(stream) if talk and is_terminal(stream) else None
    handler = _AboveTheBar(bar) if bar is not None else logging.StreamHandler(stream)
    handler.setFormatter(logging.Formatter("%(message)s"))
    before = (logger.level, logger.propagate)
    logger.setLevel(logging.INFO if talk else logging.WARNING)
    logger.propagate = False
    logger.addHandler(handler)
    try:
        yield bar
    finally:
        if bar is not None:
            bar.close()
        logger.removeHandler(handler)
        logger.setLevel(before[0])
        logger.propagate = before[1]


class JobsProgress:
    """World rank 0's view of a batch (or a study): one line per job start and end, and on
    a terminal a bar of the jobs finished out of those to run, with how many run now."""

    def __init__(self, label: str, total: int, stdout: TextIO, stderr: TextIO, quiet=False):
        self.label = label
        self.total = total
        self.stdout = stdout
        self.quiet = quiet
        self.bar = None
        if not quiet and total and is_terminal(stderr):
            self.bar = tqdm(
                total=total,
                desc=self.text(0, {}),
                file=stderr,
                bar_format=JOBS_BAR_FORMAT,
                **_width(stderr),
                mininterval=0.0,
                leave=True,
            )

    def line(self, text: str) -> None:
        if not self.quiet:
            self._print(text)

    def _print(self, text: str) -> None:
        if self.bar is not None:
            self.bar.clear()
        print(f"{self.label}: {text}", file=self.stdout, flush=True)
        if self.bar is not None:
            self.bar.refresh()

    def update(self, finished: int, counts: dict[str, int]) -> None:
        """``finished`` jobs of this invocation ended; ``counts``: statuses now (non-zero)."""
        if self.bar is None:
            return
        self.bar.update(finished - self.bar.n)
        self.bar.set_description_str(self.text(finished, counts), refresh=True)

    def text(self, finished: int, counts: dict[str, int]) -> str:
        now = ", ".join(f"{c} {s}" for s, c in counts.items() if c)
        return f"{self.label}: {finished}/{self.total} jobs" + (f" ({now})" if now else "")

    def summary(self, text: str) -> None:
        """The last line, also when quiet."""
        self.close()
        print(f"{self.label}: {text}", file=self.stdout, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
