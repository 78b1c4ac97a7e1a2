"""Message authentication of the wire protocol (docs/protocol.md, Authentication).

Pure: no I/O (the session key file is read at the command-line edge, bht/keys.py). Every message
ends in a 16-byte tag, HMAC-SHA-256 truncated to 16 bytes over all the bytes before it, keyed
with the *sender's* key. Each sender's key is derived from one session key by HKDF-SHA-256
(RFC 5869, zero salt) with info = b"bht wire v2|" + session name + b"|" + role, so a key is tied to
one session (operating room) and one role: a station holding the session key could still pose as
its peer, but a message of one session or role never verifies under another's key.
"""

from __future__ import annotations

import hmac

TAG_SIZE = 16  # [bytes] HMAC-SHA-256 truncated (128-bit tag)
KEY_SIZE = 32  # [bytes] session key and derived keys
INFO = b"bht wire v2|"


def sender_key(session_key: bytes, session: str, role: str) -> bytes:
    """HKDF-SHA-256(session_key, salt = 32 zero bytes, info = INFO|session|role), 32 bytes."""
    if len(session_key) < KEY_SIZE:
        raise ValueError(
            f"the session key must be at least {KEY_SIZE} bytes, got {len(session_key)}"
        )
    prk = hmac.digest(bytes(32), session_key, "sha256")  # extract
    info = INFO + session.encode("ascii") + b"|" + role.encode("ascii")
    return hmac.digest(prk, info + b"\x01", "sha256")  # expand: one block is 32 bytes


def tag(key: bytes, body: bytes) -> bytes:
    """The 16-byte tag of a message body (every byte before the tag)."""
    return hmac.digest(key, body, "sha256")[:TAG_SIZE]


def verify(key: bytes, body: bytes, got: bytes) -> bool:
    """True if `got` is the tag of `body` under `key` (constant-time comparison)."""
    return hmac.compare_digest(tag(key, body), got)
