"""What every command line of the project shares: one-line usage errors, one-line failures, and
single-write log lines. Imports nothing else of bht, so any command module may use it."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from bht.paths import describe_os_error
from common.errors import BhtError


class OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are a single line on stderr (exit code 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


Command = Callable[[argparse.Namespace], int]


def report_errors(prog: str, call: Callable[[], int]) -> int:
    """Run a command; a BhtError, or an OSError met while writing (disk full, a folder removed),
    becomes one line ``prog: error: ...`` on stderr and exit code 2."""
    try:
        return int(call())
    except BhtError as exc:
        message = str(exc)
    except OSError as exc:
        message = describe_os_error(exc)
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


def write_line(msg: str) -> None:
    """One line to stderr in a single write: the two stations of `bht demo` share the terminal,
    and print's separate write of the newline let their lines run into each other."""
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


RECORDING_ID_ENV = (
    "BHT_RECORDING_ID"  # the stations' shared Rerun recording id, off the command line
)
