"""Output paths named on a command line, checked before any work is done.

A command that runs for a while (an experiment, a station, a demo, a benchmark) and only then finds
that it cannot write its results has lost the run. Each command therefore checks its output paths
first and names the option and the reason in its one-line error.
"""

from __future__ import annotations

import os
from pathlib import Path

from common.errors import BhtError


class OutputPathError(BhtError):
    """An output folder or file named by a command-line option cannot be written."""


def check_output_dir(path: str | Path, option: str) -> Path:
    """Check, creating nothing, that the folder `option` names exists or can be created."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"{option} {p}: exists and is not a folder")
    base = p
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise OutputPathError(f"{option} {p}: cannot create the folder ({base} is not a folder)")
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputPathError(f"{option} {p}: folder {base} is not writable")
    return p


OUTPUT_DIR_MODE = 0o700  # a new output folder: telemetry is its owner's, as the Rerun rings are


def output_dir(path: str | Path, option: str) -> Path:
    """Create the folder `option` names (with its parents) and check that it is writable.

    A folder created here is OUTPUT_DIR_MODE whatever the umask (a run's telemetry and
    recordings are not for other local users); a folder that exists keeps its mode.
    """
    p = check_output_dir(path, option)
    try:
        p.mkdir(parents=True, exist_ok=True, mode=OUTPUT_DIR_MODE)  # the umask only clears bits
    except OSError as exc:
        raise OutputPathError(f"{option} {p}: cannot create the folder ({exc.strerror})") from None
    return p  # writable: check_output_dir checked it, or the folder it was created in


def output_file(path: str | Path, option: str) -> Path:
    """Check that the file `option` names can be written: its folder exists and is writable."""
    p = Path(path)
    if p.is_dir():
        raise OutputPathError(f"{option} {p}: is a folder, not a file")
    folder = p.parent
    if not folder.is_dir():
        if folder.exists():
            raise OutputPathError(f"{option} {p}: {folder} is not a folder")
        raise OutputPathError(f"{option} {p}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputPathError(f"{option} {p}: folder {folder} is not writable")
    return p


def describe_os_error(exc: OSError) -> str:
    """One line for an OSError met while writing (disk full, permissions changed mid-run)."""
    where = f"{exc.filename}: " if exc.filename else ""
    return f"{where}{exc.strerror or exc}"


def write_with_mode(path: str | Path, text: str, mode: int) -> Path:
    """`text` in a new file `path` (an old one is replaced) with exactly `mode`, whatever the
    umask: created O_EXCL with `mode`, then fchmod, since the umask may have taken bits off."""
    path = Path(path)
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    os.fchmod(fd, mode)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return path
