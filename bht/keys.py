"""The key files of the wire authentication (common.auth).

    session.key    one line of 64 hex digits (32 random bytes), mode 0600: the stations'. Both
                   stations of a session use the same file; each derives its own sending key,
                   its peer's and its operator commands' from it (common.auth.sender_key).
    operator.key   mode 0600, what an operator host (`bht operator`) holds instead: the operator
                   root key (common.auth.operator_root), from which only the operator commands'
                   keys follow, and the stations' Ed25519 public keys, to check their signed
                   operating_state (the acknowledgement) without any key that could forge one:
                       # bht operator key v1
                       operator <64 hex digits>
                       console.pub <64 hex digits>
                       slave.pub <64 hex digits>
    stations.pub   mode 0644, the public keys alone, for readers that are no station (a lab's
                   tools, bridges): "console <64 hex digits>" and "slave <64 hex digits>".

`bht certs` writes all three next to the certificates, `bht demo` an ephemeral session key per
run; `bht console|slave --key-file FILE` reads session.key, `bht operator --key-file FILE` either
file.
"""

from __future__ import annotations

import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

from bht.paths import write_with_mode
from common import auth
from common.auth import KEY_SIZE
from common.errors import BhtError

OPERATOR_HEADER = "# bht operator key v1"
ROLES = ("console", "slave")


class KeyFileError(BhtError):
    """A key file is missing, unreadable, too open, or not a key."""


def write_key_file(path: Path, force: bool = False) -> Path:
    """A new random session key in `path`, created 0600; an existing file is kept unless force."""
    return _write(path, secrets.token_hex(KEY_SIZE) + "\n", 0o600, force)


def _write(path: Path, text: str, mode: int, force: bool) -> Path:
    """`text` in a new file `path` with `mode` whatever the umask; an existing one only if force."""
    path = Path(path)
    if path.exists() and not force:
        raise KeyFileError(f"{path} exists; refusing to overwrite a key (--force to replace it)")
    return write_with_mode(path, text, mode)


def public_keys(session_key: bytes) -> dict[str, bytes]:
    """The stations' Ed25519 public keys (their operating_state signatures) of a session key."""
    return {r: auth.public_key(auth.signing_seed(session_key, r)) for r in ROLES}


def write_operator_key_file(path: Path, session_key: bytes, force: bool = False) -> Path:
    """operator.key of `session_key` (see the module docstring), created 0600."""
    lines = [OPERATOR_HEADER, f"operator {auth.operator_root(session_key).hex()}"]
    lines += [f"{r}.pub {k.hex()}" for r, k in public_keys(session_key).items()]
    return _write(path, "\n".join(lines) + "\n", 0o600, force)


def write_public_key_file(path: Path, session_key: bytes, force: bool = False) -> Path:
    """stations.pub of `session_key`, created 0644 (public: no secret in it)."""
    text = "".join(f"{r} {k.hex()}\n" for r, k in public_keys(session_key).items())
    return _write(path, text, 0o644, force)


@dataclass(frozen=True)
class OperatorKeys:
    """What `bht operator` signs and checks with: the operator root key and the stations'
    public keys."""

    root: bytes
    public: dict[str, bytes]


def read_operator_keys(path: Path) -> OperatorKeys:
    """OperatorKeys from an operator.key file, or derived from a session key file."""
    text = _read_private(path)
    if not text.startswith(OPERATOR_HEADER):
        session_key = _session_key(path, text)
        return OperatorKeys(auth.operator_root(session_key), public_keys(session_key))
    fields = _labelled(path, text[len(OPERATOR_HEADER) :], ("operator", "console.pub", "slave.pub"))
    return OperatorKeys(fields["operator"], {r: fields[f"{r}.pub"] for r in ROLES})


def read_public_keys(path: Path) -> dict[str, bytes]:
    """The stations' public keys from a stations.pub file (any mode: it holds no secret)."""
    try:
        text = Path(path).read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"{path}: cannot read it ({exc.__class__.__name__})") from None
    return _labelled(path, text, ROLES)


def _labelled(path: Path, text: str, labels: tuple[str, ...]) -> dict[str, bytes]:
    got: dict[str, bytes] = {}
    for line in text.splitlines():
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        if len(parts) != 2 or parts[0] not in labels or parts[0] in got:
            raise KeyFileError(f"{path}: unexpected line {line[:40]!r}; lines are {labels}")
        try:
            key = bytes.fromhex(parts[1])
        except ValueError:
            key = b""
        if len(key) != KEY_SIZE:
            raise KeyFileError(f"{path}: {parts[0]} must be {2 * KEY_SIZE} hex digits")
        got[parts[0]] = key
    missing = [lb for lb in labels if lb not in got]
    if missing:
        raise KeyFileError(f"{path}: no {', '.join(missing)} line (bht certs writes the file)")
    return got


def read_key_file(path: Path) -> bytes:
    """The session key in `path`; refused unless only its owner can read or write it."""
    return _session_key(path, _read_private(path))


def _read_private(path: Path) -> str:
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
    return text


def _session_key(path: Path, text: str) -> bytes:
    if text.startswith(OPERATOR_HEADER):
        raise KeyFileError(
            f"--key-file {path}: an operator key file (for bht operator); a station needs the "
            "session key file (session.key)"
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
