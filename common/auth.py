"""Message authentication of the wire protocol (docs/protocol.md, Authentication).

Pure: no I/O (the key files are read at the command-line edge, bht/keys.py). Every message ends
in a 16-byte tag, HMAC-SHA-256 truncated to 16 bytes over all the bytes before it, keyed with the
*sender's* key. Each station's key is derived from one session key by HKDF-SHA-256 (RFC 5869,
zero salt) with info = b"bht wire v2|" + session name + b"|" + role, so a key is tied to one
session (operating room) and one role: a station holding the session key could still pose as its
peer, but a message of one session or role never verifies under another's key.

The operator commands' keys come from an *operator root key*, itself derived from the session key
(operator_root): an operator host is given only that root (`bht certs` writes operator.key), from
which no station key follows. The operating state (kind 3) is also signed with Ed25519 under a
key pair derived per role from the session key (signing_seed), so that a reader given only the
public keys (stations.pub) can check what it reads without being able to forge it.
"""

from __future__ import annotations

import hashlib
import hmac

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

TAG_SIZE = 16  # [bytes] HMAC-SHA-256 truncated (128-bit tag)
KEY_SIZE = 32  # [bytes] session key and derived keys
SIGNATURE_SIZE = 64  # [bytes] Ed25519
INFO = b"bht wire v2|"
OPERATOR_INFO = b"bht operator root v1"
SIGN_INFO = b"bht sign v1|"


def _hkdf(ikm: bytes, info: bytes) -> bytes:
    """HKDF-SHA-256(ikm, salt = 32 zero bytes, info), 32 bytes (one expand block)."""
    if len(ikm) < KEY_SIZE:
        raise ValueError(f"the session key must be at least {KEY_SIZE} bytes, got {len(ikm)}")
    prk = hmac.digest(bytes(32), ikm, "sha256")  # extract
    return hmac.digest(prk, info + b"\x01", "sha256")  # expand: one block is 32 bytes


def operator_root(session_key: bytes) -> bytes:
    """The operator root key: HKDF(session_key, info = OPERATOR_INFO); what an operator host
    holds instead of the session key."""
    return _hkdf(session_key, OPERATOR_INFO)


def sender_key(session_key: bytes, session: str, role: str) -> bytes:
    """HKDF-SHA-256(session_key, info = INFO|session|role), 32 bytes; for an operator role
    (`<station>-operator`) the same from operator_root(session_key)."""
    if role.endswith("-operator"):
        return operator_key(operator_root(session_key), session, role)
    return _hkdf(session_key, INFO + session.encode("ascii") + b"|" + role.encode("ascii"))


def operator_key(root: bytes, session: str, role: str) -> bytes:
    """The key of operator role `role` (`console-operator`, `slave-operator`) from the root."""
    return _hkdf(root, INFO + session.encode("ascii") + b"|" + role.encode("ascii"))


def signing_seed(session_key: bytes, role: str) -> bytes:
    """The Ed25519 private key (seed) of station `role`: HKDF(session_key, SIGN_INFO|role)."""
    return _hkdf(session_key, SIGN_INFO + role.encode("ascii"))


def _context(session: str, role: str) -> bytes:
    return SIGN_INFO + session.encode("ascii") + b"|" + role.encode("ascii") + b"|"


class Signer:
    """Signs message bodies of one session and role (the signature covers the session and role,
    so a signed message of one never verifies as another's)."""

    __slots__ = ("_key", "_context", "public")

    def __init__(self, seed: bytes, session: str, role: str) -> None:
        self._key = Ed25519PrivateKey.from_private_bytes(seed)
        self._context = _context(session, role)
        self.public = public_key(seed)

    def sign(self, body: bytes) -> bytes:
        return self._key.sign(self._context + body)


class Verifier:
    """Checks the signatures of one session and role with the public key only."""

    __slots__ = ("_key", "_context")

    def __init__(self, public: bytes, session: str, role: str) -> None:
        if len(public) != KEY_SIZE:
            raise ValueError(f"an Ed25519 public key is {KEY_SIZE} bytes, got {len(public)}")
        self._key = Ed25519PublicKey.from_public_bytes(public)
        self._context = _context(session, role)

    def verify(self, body: bytes, signature: bytes) -> bool:
        try:
            self._key.verify(signature, self._context + body)
        except InvalidSignature:
            return False
        return True


def public_key(seed: bytes) -> bytes:
    """The 32-byte Ed25519 public key of a seed."""
    pub = Ed25519PrivateKey.from_private_bytes(seed).public_key()
    return pub.public_bytes(Encoding.Raw, PublicFormat.Raw)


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
