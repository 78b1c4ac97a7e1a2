"""Wire protocol between the stations: key expressions and a fixed binary layout (docs/protocol.md).

Pure: no Zenoh, no clock, no I/O. Every message is one little-endian, fixed-size record: a 48-byte
header (magic, schema version, message kind, station id, operating state, seq, monotonic send
time, the sender's per-run epoch, and the epoch of the receiver's run it is addressed to), a
payload of float64 values in SI units, and a 16-byte tag (common.auth: HMAC-SHA-256 over all bytes
before it, keyed per session and sender; all zeros from a sender without a key, and unchecked by a
receiver without one). The operating state (kind 3) also carries an Ed25519 signature that a
reader without the HMAC keys can check (common.auth.Verifier). Nothing is pickled or serialised as
text. Decoding validates everything before a value reaches a controller and raises `WireError`
with a short machine-readable `reason` (so telemetry can count rejections by reason).

Key expressions (CRTK-style names, `<session>` is one path segment):

    bht/<session>/console/measured_cp       MasterSample  (kind 1)
    bht/<session>/slave/measured_cf         SlaveSample   (kind 2)
    bht/<session>/<role>/operating_state    StateMessage  (kind 3)
    bht/<session>/<role>/operator           OperatorCommand (kind 4)
    bht/<session>/slave/heart_rate          HeartRateMessage (kind 5)
    bht/<session>/alive/<role>              liveliness token (no payload)
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from common import auth
from common.errors import BhtError
from common.messages import MasterSample, OperatingState, SlaveSample

MAGIC = b"BHTW"
# 4: the receiver's epoch (to_epoch) in every header, the acknowledgement and signature of kind 3;
# 3: E_in in kinds 1, 2 and kind 5 (heart rate); 2: the per-run epoch
SCHEMA_VERSION = 4
ROLES = ("console", "slave")

# Header: magic 4s | version u8 | kind u8 | station_id u16 | state u8 | reserved 7x | seq u64
# | t_send f64 | epoch u64 | to_epoch u64; every message ends with the 16-byte tag
HEADER = struct.Struct("<4sBBHB7xQdQQ")
MASTER = struct.Struct("<4sBBHB7xQdQQ10d16s")  # header + x(3) v(3) a(3) E_in + tag
SLAVE = struct.Struct("<4sBBHB7xQdQQ10d16s")  # header + f_env(3) x(3) v(3) E_in + tag
# header + acknowledged command (sender epoch, seq, code, result) + Ed25519 signature + tag
STATE = struct.Struct("<4sBBHB7xQdQQQQBB6x64s16s")
OPERATOR = struct.Struct("<4sBBHB7xQdQQB7x16s")  # header + command + tag
HEART = struct.Struct("<4sBBHB7xQdQQ7d16s")  # header + bpm, valid, warning, 2 bands + tag
assert HEADER.size == 48 and MASTER.size == SLAVE.size == 144 and STATE.size == 152
assert OPERATOR.size == 72 and HEART.size == 120
SIZES = {1: MASTER.size, 2: SLAVE.size, 3: STATE.size, 4: OPERATOR.size, 5: HEART.size}
MAX_SIZE = max(SIZES.values())  # a receive callback drops anything longer unread
SIGNATURE_SIZE = auth.SIGNATURE_SIZE
_SIG_AT = STATE.size - auth.TAG_SIZE - SIGNATURE_SIZE  # offset of kind 3's signature
_NO_TAG = bytes(auth.TAG_SIZE)
_NO_SIG = bytes(SIGNATURE_SIZE)

_SEQ_MAX = 2**64 - 1
_EPOCH_MAX = 2**64 - 1
_SESSION = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


class Kind(IntEnum):
    """Message kinds (header byte 5)."""

    MASTER = 1  # console -> slave, measured_cp
    SLAVE = 2  # slave -> console, measured_cf
    STATE = 3  # either way, operating_state
    OPERATOR = 4  # bht operator -> a station, operator
    HEART = 5  # slave -> console, heart_rate


class WireError(BhtError, ValueError):
    """A received message is malformed or implausible; `reason` names the check that failed."""

    REASONS = (
        "length", "magic", "version", "kind", "station", "state", "seq", "time", "nonfinite",
        "epoch", "mac", "position", "velocity", "acceleration", "force", "energy", "replay",
        "new_epoch",
        "duplicate", "out_of_order", "seq_jump", "clock", "stale", "key", "operator", "overflow",
        "heart", "peer_epoch", "signature",
    )  # fmt: skip

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class Bounds:
    """Plausibility limits applied on receipt (per component, SI units).

    Positions are in a station's task frame (master: re home; slave: world); the defaults are
    generous for a desk-sized workspace and far inside what float64 or a controller would choke on.
    """

    position_m: float = 1.0  # |x_i| <= this [m]
    velocity_m_s: float = 5.0  # |v_i| [m/s]
    acceleration_m_s2: float = 1000.0  # |a_i| [m/s^2]
    force_n: float = 50.0  # |f_i| [N]


DEFAULT_BOUNDS = Bounds()


ACK_APPLIED, ACK_REFUSED = 1, 2  # kind 3's ack result: the station applied / declined the command


@dataclass(frozen=True)
class StateMessage:
    """An operating-state announcement (kind 3), with the last operator command the station
    took (ack_*: its sender's epoch and seq, its command word, ACK_APPLIED or ACK_REFUSED; zeros
    and "" before the first)."""

    seq: int
    t_send: float  # [s] sender's monotonic clock
    state: OperatingState
    role: str  # "console" or "slave", from the key it was published on
    epoch: int = 0  # the sender's run
    to_epoch: int = 0  # the run of the peer it addresses (0: none yet)
    ack_epoch: int = 0
    ack_seq: int = 0
    ack_command: str = ""
    ack_result: int = 0


def validate_session(session: str) -> str:
    """A session name is one key segment: 1-64 of [A-Za-z0-9_-] (no '/', '*', '$', '?', '#')."""
    if not _SESSION.match(session):
        raise WireError("key", f"session {session!r} must be 1-64 characters of [A-Za-z0-9_-]")
    return session


def key_master(session: str) -> str:
    """Key of the console's MasterSample stream (CRTK measured_cp of the master)."""
    return f"bht/{validate_session(session)}/console/measured_cp"


def key_slave(session: str) -> str:
    """Key of the slave's SlaveSample stream (CRTK measured_cf of the slave)."""
    return f"bht/{validate_session(session)}/slave/measured_cf"


def key_state(session: str, role: str) -> str:
    """Key of a station's operating_state."""
    return f"bht/{validate_session(session)}/{_role(role)}/operating_state"


def key_operator(session: str, role: str) -> str:
    """Key of a station's operator commands (pedal / buttons at that station): kind 4."""
    return f"bht/{validate_session(session)}/{_role(role)}/operator"


OPERATOR_COMMANDS = {"console": ("engage", "clutch", "reset"), "slave": ("reset",)}
OPERATOR_CODES = {"engage": 1, "clutch": 2, "reset": 3}  # payload byte of kind 4
_OPERATOR_WORDS = {code: word for word, code in OPERATOR_CODES.items()}


@dataclass(frozen=True)
class OperatorCommand:
    """An operator command (kind 4) for one station."""

    seq: int  # per sender epoch, from 1
    t_send: float  # [s] the sender's estimate of the addressed station's clock
    epoch: int  # the sender's (one `bht operator` run's) epoch
    target_epoch: int  # the addressed station's wire epoch, from its operating_state
    command: str  # one of OPERATOR_COMMANDS[role]


def operator_role(role: str) -> str:
    """The sender label of `role`'s operator commands (common.auth.sender_key's `role`): a key of
    its own, so that a station's sample tag never verifies as a command and vice versa."""
    return f"{_role(role)}-operator"


def encode_operator(
    command: str,
    role: str,
    seq: int,
    t_send: float,
    station_id: int,
    epoch: int,
    target_epoch: int,
    key: auth.SenderKey | None = None,
) -> bytes:
    """An operator command for station `station_id` of `role` -> 72 bytes (kind 4); `key` is the
    key of operator_role(role) (None: an all-zero tag)."""
    code = operator_code(command, role)
    _check_out(seq, t_send, station_id, epoch)
    if not 1 <= target_epoch <= _EPOCH_MAX:
        raise WireError("epoch", f"target epoch {target_epoch} must be in [1, 2^64-1]")
    buf = OPERATOR.pack(
        MAGIC,
        SCHEMA_VERSION,
        Kind.OPERATOR,
        station_id,
        0,
        seq,
        t_send,
        epoch,
        target_epoch,
        code,
        _NO_TAG,
    )  # fmt: skip  (the target epoch is the header's to_epoch)
    return _signed(buf, key)


def operator_code(command: str, role: str) -> int:
    """The wire code of one of `role`'s operator commands; WireError("operator") otherwise."""
    if command not in OPERATOR_COMMANDS[_role(role)]:
        raise WireError("operator", _unknown_command(command, role))
    return OPERATOR_CODES[command]


def decode_operator(
    buf: bytes, role: str, station_id: int | None = None, key: auth.SenderKey | None = None
) -> OperatorCommand:
    """72 bytes -> OperatorCommand for `role` (its target epoch the header's to_epoch); `station_id`, if given, must be the addressed one,
    `key` (of operator_role(role)), if given, the key the tag must verify under."""
    buf = bytes(buf)
    if len(buf) <= _ASCII_MAX and _is_ascii_command(buf):
        raise WireError(
            "version",
            "an ASCII operator command (the unauthenticated form before kind 4) is no longer "
            "accepted: upgrade bht operator",
        )
    _, seq, t, (code,) = _header(buf, OPERATOR, Kind.OPERATOR, station_id, key)
    target = to_epoch_of(buf)
    if target == 0:
        raise WireError("epoch", "target epoch must be >= 1 (0 marks an invalid message)")
    word = _OPERATOR_WORDS.get(code, "")
    if word not in OPERATOR_COMMANDS[_role(role)]:
        raise WireError("operator", _unknown_command(word or f"code {code}", role))
    return OperatorCommand(seq, t, epoch_of(buf), target, word)


_ASCII_MAX = 16  # [bytes] the longest payload looked at as an old ASCII command word


def size_reason(buf: bytes, size: int) -> str:
    """Why a payload of the wrong size (not `size`) is refused: "version" for another schema
    version of this protocol or an old ASCII operator word, else "length"."""
    if len(buf) > 4 and buf[:4] == MAGIC and buf[4] != SCHEMA_VERSION:
        return "version"
    if len(buf) <= _ASCII_MAX and _is_ascii_command(buf):
        return "version"
    return "length"


def _is_ascii_command(buf: bytes) -> bool:
    word = buf.decode("ascii", "replace").strip().lower()
    return any(word in words for words in OPERATOR_COMMANDS.values())


def _unknown_command(word: str, role: str) -> str:
    return (
        f"unknown operator command {word[:32]!r} for {role}; valid: "
        f"{', '.join(OPERATOR_COMMANDS[role])}"
    )


def key_heart(session: str) -> str:
    """Key of the slave's heart-rate estimate and band warning (kind 5)."""
    return f"bht/{validate_session(session)}/slave/heart_rate"


@dataclass(frozen=True)
class HeartRateMessage:
    """The slave's heart-rate estimate (kind 5, docs/protocol.md): bpm is 0 without an estimate;
    advised_* the band of the re-tuning the slave advises while warning (0, 0 otherwise);
    band_* the band the slave's running impedances were designed for."""

    seq: int
    t_send: float  # [s] sender's monotonic clock
    bpm: float  # [beats/min]
    valid: bool
    warning: bool  # the mean rate is out of the band the impedances were designed for
    advised_min_bpm: float
    advised_max_bpm: float
    band_min_bpm: float
    band_max_bpm: float


HEART_BPM_MAX = 400.0  # plausibility bound of the estimate [beats/min]
# a band on the wire is a common.config.HeartBand's: (HEART_BAND_MIN, HEART_BAND_MAX] [beats/min]
HEART_BAND_MIN, HEART_BAND_MAX = 10.0, 300.0


def encode_heart(
    msg: HeartRateMessage,
    state: OperatingState,
    station_id: int,
    epoch: int,
    key: auth.SenderKey | None = None,
    to_epoch: int = 0,
) -> bytes:
    """HeartRateMessage -> 120 bytes (kind 5), addressed to the console run `to_epoch`."""
    _check_out(msg.seq, msg.t_send, station_id, epoch)
    buf = HEART.pack(
        MAGIC, SCHEMA_VERSION, Kind.HEART, station_id, int(state), msg.seq, msg.t_send, epoch,
        to_epoch, msg.bpm, float(msg.valid), float(msg.warning), msg.advised_min_bpm, msg.advised_max_bpm,
        msg.band_min_bpm, msg.band_max_bpm, _NO_TAG,
    )  # fmt: skip
    return _signed(buf, key)


def decode_heart(
    buf: bytes, station_id: int | None = None, key: auth.SenderKey | None = None
) -> HeartRateMessage:
    """120 bytes -> HeartRateMessage: bpm in [0, HEART_BPM_MAX], flags 0 or 1, and each band
    either none (0, 0) or a HeartBand's: HEART_BAND_MIN < min <= max <= HEART_BAND_MAX."""
    _, seq, t, p = _header(bytes(buf), HEART, Kind.HEART, station_id, key)
    bpm, valid, warning, lo, hi, b_lo, b_hi = p
    if not 0.0 <= bpm <= HEART_BPM_MAX:
        raise WireError("heart", f"bpm {bpm:.6g} must be in [0, {HEART_BPM_MAX:g}]")
    for name, x in (("valid", valid), ("warning", warning)):
        if x not in (0.0, 1.0):
            raise WireError("heart", f"{name} must be 0 or 1, got {x:.6g}")
    for name, a, b in (("advised", lo, hi), ("band", b_lo, b_hi)):
        if (a, b) != (0.0, 0.0) and not HEART_BAND_MIN < a <= b <= HEART_BAND_MAX:
            raise WireError(
                "heart", f"{name} band {a:.6g}-{b:.6g} bpm must be 0-0 (none) or lie in "
                f"({HEART_BAND_MIN:g}, {HEART_BAND_MAX:g}] with min <= max"
            )  # fmt: skip
    return HeartRateMessage(seq, t, bpm, valid == 1.0, warning == 1.0, lo, hi, b_lo, b_hi)


def key_alive(session: str, role: str) -> str:
    """Liveliness token key of a station."""
    return f"bht/{validate_session(session)}/alive/{_role(role)}"


def _role(role: str) -> str:
    if role not in ROLES:
        raise WireError("key", f"role {role!r} must be one of {ROLES}")
    return role


# ---------------------------------------------------------------------------------------- encode


def _check_out(seq: int, t_send: float, station_id: int, epoch: int) -> None:
    if not 1 <= epoch <= _EPOCH_MAX:
        raise WireError("epoch", f"epoch {epoch} must be in [1, 2^64-1]")
    if not 1 <= seq <= _SEQ_MAX:
        raise WireError("seq", f"seq {seq} must be in [1, 2^64-1]")
    if not 1 <= station_id <= 0xFFFF:
        raise WireError("station", f"station id {station_id} must be in [1, 65535]")
    if not (math.isfinite(t_send) and t_send > 0.0):
        raise WireError("time", f"t_send {t_send} must be finite and > 0")


def encode_master(
    sample: MasterSample,
    station_id: int,
    epoch: int,
    key: auth.SenderKey | None = None,
    to_epoch: int = 0,
) -> bytes:
    """MasterSample -> 144 bytes (kind 1); `epoch` is the sender's per-run epoch, `key` its
    sender key (common.auth.SenderKey; None: an all-zero tag), `to_epoch` the run of the
    receiver it is for (learnt from the receiver's operating_state; 0: none known yet)."""
    _check_out(sample.seq, sample.t_send, station_id, epoch)
    buf = MASTER.pack(
        MAGIC, SCHEMA_VERSION, Kind.MASTER, station_id, int(sample.state), sample.seq,
        sample.t_send, epoch, to_epoch, *_vec3(sample.x), *_vec3(sample.v), *_vec3(sample.a),
        float(sample.e_in), _NO_TAG,
    )  # fmt: skip
    return _signed(buf, key)


def encode_slave(
    sample: SlaveSample,
    station_id: int,
    epoch: int,
    key: auth.SenderKey | None = None,
    to_epoch: int = 0,
) -> bytes:
    """SlaveSample -> 144 bytes (kind 2); `epoch`, `key` and `to_epoch` as for encode_master."""
    _check_out(sample.seq, sample.t_send, station_id, epoch)
    buf = SLAVE.pack(
        MAGIC, SCHEMA_VERSION, Kind.SLAVE, station_id, int(sample.state), sample.seq,
        sample.t_send, epoch, to_epoch, *_vec3(sample.f_env), *_vec3(sample.x), *_vec3(sample.v),
        float(sample.e_in), _NO_TAG,
    )  # fmt: skip
    return _signed(buf, key)


def encode_state(
    seq: int,
    t_send: float,
    state: OperatingState,
    station_id: int,
    epoch: int,
    key: auth.SenderKey | None = None,
    *,
    to_epoch: int = 0,
    ack: tuple[int, int, str, int] = (0, 0, "", 0),
    signer: auth.Signer | None = None,
) -> bytes:
    """Operating state -> 152 bytes (kind 3): `to_epoch` the peer run this station addresses,
    `ack` (sender epoch, seq, command word, ACK_*) the last operator command it took, `signer`
    the station's Ed25519 key (None: an all-zero signature)."""
    _check_out(seq, t_send, station_id, epoch)
    a_epoch, a_seq, a_word, a_result = ack
    code = OPERATOR_CODES[a_word] if a_word else 0
    buf = STATE.pack(
        MAGIC, SCHEMA_VERSION, Kind.STATE, station_id, int(state), seq, t_send, epoch, to_epoch,
        a_epoch, a_seq, code, a_result, _NO_SIG, _NO_TAG,
    )  # fmt: skip
    if signer is not None:
        buf = buf[:_SIG_AT] + signer.sign(buf[:_SIG_AT]) + _NO_TAG
    return _signed(buf, key)


def _signed(buf: bytes, key: auth.SenderKey | None) -> bytes:
    if key is None:
        return buf
    body = buf[: -auth.TAG_SIZE]
    return body + key.tag(body)


def epoch_of(buf: bytes) -> int:
    """The sender's epoch of a message that a decode_* function accepted."""
    return _EPOCH.unpack_from(buf, 32)[0]


def to_epoch_of(buf: bytes) -> int:
    """The epoch of the receiver's run a message is addressed to (0: none)."""
    return _EPOCH.unpack_from(buf, 40)[0]


def seq_of(buf: bytes) -> int:
    """The seq field of a message of at least HEADER.size bytes."""
    return _EPOCH.unpack_from(buf, 16)[0]


_EPOCH = struct.Struct("<Q")


def _vec3(v: np.ndarray) -> list[float]:
    if type(v) is np.ndarray and v.shape == (3,) and v.dtype == np.float64:
        return v.tolist()  # type: ignore[no-any-return]  # the stations' samples: no conversion
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.size != 3:
        raise WireError("length", f"payload vectors have 3 components, got {a.size}")
    return a.tolist()


# ---------------------------------------------------------------------------------------- decode


def _header(
    buf: bytes,
    layout: struct.Struct,
    kind: Kind,
    station_id: int | None,
    key: auth.SenderKey | None,
) -> tuple:
    if len(buf) != layout.size:
        if len(buf) > 4 and buf[:4] == MAGIC and buf[4] != SCHEMA_VERSION:
            raise _version(buf[4])  # another version has another size: say so, not "length"
        raise WireError("length", f"{kind.name} message is {layout.size} bytes, got {len(buf)}")
    f = layout.unpack(buf)
    magic, version, got_kind, sid, state, seq, t_send, epoch = f[:8]  # f[8]: to_epoch
    if magic != MAGIC:
        raise WireError("magic", f"magic must be {MAGIC!r}, got {magic!r}")
    if version != SCHEMA_VERSION:
        raise _version(version)
    if key is not None and not key.verify(buf[: -auth.TAG_SIZE], f[-1]):
        raise WireError("mac", "authentication tag does not match the sender's key")
    if got_kind != kind:
        raise WireError("kind", f"message kind must be {int(kind)} ({kind.name}), got {got_kind}")
    if sid == 0 or (station_id is not None and sid != station_id):
        want = "non-zero" if station_id is None else str(station_id)
        raise WireError("station", f"station id must be {want}, got {sid}")
    if state not in _STATES:
        raise WireError("state", f"operating state must be one of {sorted(_STATES)}, got {state}")
    if seq == 0:
        raise WireError("seq", "seq must be >= 1 (0 marks an invalid message)")
    if not (math.isfinite(t_send) and t_send > 0.0):
        raise WireError("time", f"t_send must be finite and > 0, got {t_send}")
    if epoch == 0:
        raise WireError("epoch", "epoch must be >= 1 (0 marks an invalid message)")
    values = f[9:-1]
    if layout is MASTER or layout is SLAVE or layout is HEART:
        for x in values:
            if not math.isfinite(x):
                raise WireError("nonfinite", "payload holds NaN or Inf")
    return _STATE_OF[state], seq, t_send, values


_STATE_OF = {int(s): s for s in OperatingState}  # (a dict lookup: an Enum call costs 1 µs)
_STATES = frozenset(_STATE_OF)


def _version(version: int) -> WireError:
    if version == 1:
        detail = (
            f"schema version 1 (no per-run epoch) is no longer accepted; this receiver implements "
            f"version {SCHEMA_VERSION}: upgrade the sender"
        )
    elif version == 2:
        detail = (
            f"schema version 2 (samples without the passivity energy E_in) is no longer accepted; "
            f"this receiver implements version {SCHEMA_VERSION}: upgrade the sender"
        )
    elif version == 3:
        detail = (
            f"schema version 3 (messages not bound to the receiver's run) is no longer accepted; "
            f"this receiver implements version {SCHEMA_VERSION}: upgrade the sender"
        )
    else:
        detail = f"schema version must be {SCHEMA_VERSION}, got {version}"
    return WireError("version", detail)


def _bounded(values: tuple, limit: float, reason: str) -> np.ndarray:
    for x in values:
        if abs(x) > limit:
            raise WireError(reason, f"|{reason} component| {abs(x):.6g} exceeds {limit:g}")
    return np.array(values)


def _energy(e: float) -> float:
    if not 0.0 <= e <= ENERGY_MAX_J:
        raise WireError("energy", f"E_in {e:.6g} J must be in [0, {ENERGY_MAX_J:g}]")
    return e


ENERGY_MAX_J = 1e6  # [J] an E_in beyond this is a forgery or a corrupt message


def decode_master(
    buf: bytes,
    station_id: int | None = None,
    bounds: Bounds = DEFAULT_BOUNDS,
    key: auth.SenderKey | None = None,
) -> MasterSample:
    """144 bytes -> MasterSample; `station_id`, if given, is the only sender accepted; `key`, if
    given, the sender's key the tag must verify under (else the tag is not checked)."""
    state, seq, t, p = _header(buf, MASTER, Kind.MASTER, station_id, key)
    x = _bounded(p[0:3], bounds.position_m, "position")
    v = _bounded(p[3:6], bounds.velocity_m_s, "velocity")
    a = _bounded(p[6:9], bounds.acceleration_m_s2, "acceleration")
    return MasterSample(seq, t, state, x, v, a, _energy(p[9]))


def decode_slave(
    buf: bytes,
    station_id: int | None = None,
    bounds: Bounds = DEFAULT_BOUNDS,
    key: auth.SenderKey | None = None,
) -> SlaveSample:
    """144 bytes -> SlaveSample; `station_id` and `key` as for decode_master."""
    state, seq, t, p = _header(buf, SLAVE, Kind.SLAVE, station_id, key)
    f = _bounded(p[0:3], bounds.force_n, "force")
    x = _bounded(p[3:6], bounds.position_m, "position")
    v = _bounded(p[6:9], bounds.velocity_m_s, "velocity")
    return SlaveSample(seq, t, state, f, x, v, _energy(p[9]))


def decode_state(
    buf: bytes,
    role: str,
    station_id: int | None = None,
    key: auth.SenderKey | None = None,
    verifier: auth.Verifier | None = None,
) -> StateMessage:
    """152 bytes -> StateMessage; `role` is the sender's role, taken from the key expression;
    `verifier` (the sender's Ed25519 public key), if given, checks the signature ("signature"):
    a reader without the HMAC keys passes key=None and a verifier."""
    state, seq, t, p = _header(buf, STATE, Kind.STATE, station_id, key)
    a_epoch, a_seq, code, result, sig = p
    if verifier is not None and not verifier.verify(buf[:_SIG_AT], sig):
        raise WireError("signature", "the Ed25519 signature does not verify under the sender's key")
    word = _OPERATOR_WORDS.get(code, "") if code else ""
    if code and word not in OPERATOR_COMMANDS[_role(role)]:
        raise WireError("operator", f"acknowledged command code {code} is not one of {role}'s")
    if result not in (0, ACK_APPLIED, ACK_REFUSED) or bool(code) != bool(result):
        raise WireError("operator", f"acknowledgement result {result} for command code {code}")
    return StateMessage(
        seq, t, state, _role(role), epoch_of(buf), to_epoch_of(buf), a_epoch, a_seq, word, result
    )
