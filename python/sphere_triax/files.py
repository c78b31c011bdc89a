"""Writing result files so that a half-written file never looks complete (pure Python)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


class OutputError(RuntimeError):
    """A result file could not be written (disk full, permissions, ...). Raised on every
    rank alike, so a caller may handle it collectively; the message is one line."""


def umask_mode(mode: int = 0o666) -> int:
    """``mode`` with the process umask applied: what ``open()`` would have created.

    ``mkstemp`` creates 0600 files whatever the umask, so a renamed temporary file would be
    unreadable to colleagues; the caller chmods it to this mode before the rename."""
    mask = os.umask(0)
    os.umask(mask)
    return mode & ~mask


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, umask_mode())
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_savefig(fig, path: str | Path, dpi: int = 150) -> Path:
    """Save a matplotlib figure as :func:`atomic_write_text` writes text (temp + rename,
    umask-honouring mode)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi)
        os.chmod(tmp, umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
