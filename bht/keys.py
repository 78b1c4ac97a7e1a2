"""The session key file of the wire authentication (common.auth): one line of 64 hex digits
(32 random bytes), readable by its owner only.

`bht certs` writes one next to the certificates (`session.key`), `bht demo` an ephemeral one per
run; `bht console|slave --key-file FILE` reads it. Both stations of a session use the same file;
each derives its own sending key and its peer's from it (common.auth.sender_key).
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from common.auth import KEY_SIZE
from common.errors import BhtError


class KeyFileError(BhtError):
    """A key file is missing, unreadable, too open, or not a key."""


def write_key_file(path: Path, force: bool = False) -> Path:
    """A new random session key in `path`, created 0600; an existing file is kept unless force."""
    path = Path(path)
    if path.exists() and not force:
        raise KeyFileError(f"{path} exists; refusing to overwrite a key (--force to replace it)")
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(KEY_SIZE) + "\n")
    return path


def read_key_file(path: Path) -> bytes:
    """The session key in `path`; refused unless only its owner can read or write it."""
    path = Path(path)
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(
            f"--key-file {path}: cannot read it ({exc.__class__.__name__})"
        ) from None
    if mode & 0o077:
        raise KeyFileError(
            f"--key-file {path}: mode {mode:04o} lets others read it; it must be 0600 "
            f"(chmod 600 {path})"
        )
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) < KEY_SIZE:
        raise KeyFileError(
            f"--key-file {path}: must hold one line of at least {2 * KEY_SIZE} hex digits "
            f"(bht certs writes one)"
        )
    return key
