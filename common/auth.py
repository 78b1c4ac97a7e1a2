"""Message authentication of the wire protocol (docs/protocol.md, Authentication).

Pure: no I/O (the session key file is read at the command-line edge, bht/keys.py). Every message
ends in a 16-byte tag, HMAC-SHA-256 truncated to 16 bytes over all the bytes before it, keyed
with the *sender's* key. Each sender's key is derived from one session key by HKDF-SHA-256
(RFC 5869, zero salt) with info = b"bht wire v2|" + session name + b"|" + role, so a key is tied to
one session (operating room) and one role: a station holding the session key could still pose as
its peer, but a message of one session or role never verifies under another's key.
"""

from __future__ import annotations

import hashlib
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


class SenderKey:
    """A sender's key (from sender_key) ready to tag and verify messages.

    HMAC-SHA-256(K, m) = H((K ^ opad) || H((K ^ ipad) || m)) (RFC 2104); the hash states after
    the two key blocks are computed once here and copied per message, which saves two of the five
    SHA-256 compressions of a 112-byte message (tests check the tags against `hmac.digest`).
    """

    __slots__ = ("_inner", "_outer")

    def __init__(self, key: bytes) -> None:
        if len(key) != KEY_SIZE:
            raise ValueError(f"a sender key is {KEY_SIZE} bytes, got {len(key)}")
        block = key.ljust(64, b"\0")  # SHA-256 block size; a 32-byte key is zero-padded
        self._inner = hashlib.sha256(bytes(b ^ 0x36 for b in block))
        self._outer = hashlib.sha256(bytes(b ^ 0x5C for b in block))

    def tag(self, body: bytes) -> bytes:
        """The 16-byte tag of a message body (every byte before the tag)."""
        inner = self._inner.copy()
        inner.update(body)
        outer = self._outer.copy()
        outer.update(inner.digest())
        return outer.digest()[:TAG_SIZE]

    def verify(self, body: bytes, got: bytes) -> bool:
        """True if `got` is the tag of `body` (constant-time comparison)."""
        return hmac.compare_digest(self.tag(body), got)


def reference_tag(key: bytes, body: bytes) -> bytes:
    """The same tag by the standard library's HMAC (the plain reference of SenderKey.tag)."""
    return hmac.digest(key, body, "sha256")[:TAG_SIZE]
