"""common.wire: round trips, every rejection reason, and decoding arbitrary bytes."""

import hashlib
import hmac
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import auth, wire
from common.errors import BhtError
from common.linkfilter import LinkBounds, LinkFilter
from common.messages import MasterSample, OperatingState, SlaveSample

X = np.array([0.01, -0.002, 0.003])
V = np.array([0.1, 0.2, -0.3])
A = np.array([1.0, -2.0, 3.0])
EPOCH = 0x0123456789ABCDEF
SESSION_KEY = bytes(range(32))
KEY = auth.SenderKey(auth.sender_key(SESSION_KEY, "or1", "console"))
KEY_S = auth.SenderKey(auth.sender_key(SESSION_KEY, "or1", "slave"))
KEY_OP = auth.SenderKey(auth.sender_key(SESSION_KEY, "or1", "console-operator"))
OP_EPOCH, TARGET = 0x5555_0000_0000_0001, 0x0AAA_0000_0000_0002  # bht operator's, the console's


def master(seq=7, t=12.5, state=OperatingState.ENGAGED, x=X, v=V, a=A):
    return MasterSample(
        seq, t, state, np.asarray(x, float), np.asarray(v, float), np.asarray(a, float)
    )


def slave(seq=3, t=1.25, f=(1.0, -0.5, 0.0), x=(0.35, 0.01, 0.0), v=(0.01, 0.0, 0.0)):
    return SlaveSample(seq, t, OperatingState.ENABLED, np.array(f), np.array(x), np.array(v))


def test_master_round_trip():
    buf = wire.encode_master(master()._replace(e_in=0.25), 1, EPOCH, to_epoch=TARGET)
    assert len(buf) == 144
    assert wire.epoch_of(buf) == EPOCH and wire.to_epoch_of(buf) == TARGET
    got = wire.decode_master(buf, 1)
    assert (got.seq, got.t_send, got.state) == (7, 12.5, OperatingState.ENGAGED)
    np.testing.assert_array_equal(got.x, X)
    np.testing.assert_array_equal(got.v, V)
    np.testing.assert_array_equal(got.a, A)
    assert got.e_in == 0.25


@pytest.mark.parametrize("e_in", [-1e-9, 2e6])
def test_an_energy_out_of_range_is_rejected(e_in):
    buf = wire.encode_slave(slave()._replace(e_in=e_in), 2, EPOCH)
    with pytest.raises(wire.WireError) as e:
        wire.decode_slave(buf, 2)
    assert e.value.reason == "energy"


def test_slave_round_trip():
    got = wire.decode_slave(wire.encode_slave(slave(), 2, EPOCH), 2)
    assert (got.seq, got.t_send, got.state) == (3, 1.25, OperatingState.ENABLED)
    np.testing.assert_array_equal(got.f_env, [1.0, -0.5, 0.0])
    np.testing.assert_array_equal(got.x, [0.35, 0.01, 0.0])


def test_state_round_trip():
    buf = wire.encode_state(5, 2.0, OperatingState.PAUSED, 2, EPOCH)
    assert len(buf) == 152
    assert wire.epoch_of(buf) == EPOCH
    got = wire.decode_state(buf, "slave", 2)
    assert (got.seq, got.t_send, got.state, got.role) == (5, 2.0, OperatingState.PAUSED, "slave")
    assert (got.epoch, got.to_epoch, got.ack_epoch, got.ack_seq, got.ack_command) == (
        EPOCH, 0, 0, 0, "",
    )  # fmt: skip


SIGNER = auth.Signer(auth.signing_seed(SESSION_KEY, "console"), "or1", "console")
VERIFIER = auth.Verifier(SIGNER.public, "or1", "console")


def test_state_layout_with_its_acknowledgement_and_signature_matches_the_documented_offsets():
    """Kind 3 of schema 4 at the offsets of docs/protocol.md: the addressed run at 40, the
    acknowledged command (sender epoch 48, seq 56, code 64, result 65), the Ed25519 signature over
    bytes 0-71 (with the session and role as context) at 72, the tag over bytes 0-135 at 136."""
    buf = wire.encode_state(9, 4.0, OperatingState.ENGAGED, 1, EPOCH, KEY, to_epoch=TARGET,
                            ack=(OP_EPOCH, 3, "clutch", wire.ACK_APPLIED), signer=SIGNER)  # fmt: skip
    assert int.from_bytes(buf[40:48], "little") == TARGET
    assert int.from_bytes(buf[48:56], "little") == OP_EPOCH
    assert int.from_bytes(buf[56:64], "little") == 3 and buf[64] == 2 and buf[65] == 1
    assert buf[66:72] == bytes(6)
    # the signature checked with the cryptography package directly (the public key only)
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

    Ed25519PublicKey.from_public_bytes(SIGNER.public).verify(
        buf[72:136], b"bht sign v1|or1|console|" + buf[:72]
    )
    raw = auth.sender_key(SESSION_KEY, "or1", "console")
    assert buf[136:] == hmac.new(raw, buf[:136], hashlib.sha256).digest()[:16]
    got = wire.decode_state(buf, "console", 1, key=KEY, verifier=VERIFIER)
    assert (got.to_epoch, got.ack_epoch, got.ack_seq, got.ack_command, got.ack_result) == (
        TARGET, OP_EPOCH, 3, "clutch", wire.ACK_APPLIED,
    )  # fmt: skip
    # a reader holding the public key only: verified without any HMAC key
    assert wire.decode_state(buf, "console", verifier=VERIFIER).seq == 9


def test_a_state_signed_for_another_session_or_role_or_altered_does_not_verify():
    buf = wire.encode_state(9, 4.0, OperatingState.ENGAGED, 1, EPOCH, signer=SIGNER)
    for v in (auth.Verifier(SIGNER.public, "or2", "console"),
              auth.Verifier(SIGNER.public, "or1", "slave")):  # fmt: skip
        with pytest.raises(wire.WireError) as e:
            wire.decode_state(buf, "console", verifier=v)
        assert e.value.reason == "signature"
    with pytest.raises(wire.WireError) as e:
        wire.decode_state(_patch(buf, 8, "<B", 3), "console", verifier=VERIFIER)  # PAUSED
    assert e.value.reason == "signature"


def test_the_operator_root_derives_the_operator_keys_and_no_station_key():
    root = auth.operator_root(SESSION_KEY)
    for role in ("console-operator", "slave-operator"):
        assert auth.operator_key(root, "or1", role) == auth.sender_key(SESSION_KEY, "or1", role)
    station_keys = {auth.sender_key(SESSION_KEY, "or1", r) for r in ("console", "slave")}
    assert root not in station_keys and SESSION_KEY not in station_keys
    assert auth.operator_key(root, "or1", "console") not in station_keys


HEART = wire.HeartRateMessage(4, 3.0, 152.5, True, True, 60.0, 165.0, 60.0, 100.0)
GOOD_H = wire.encode_heart(HEART, OperatingState.ENGAGED, 2, EPOCH)


def test_heart_round_trip_and_documented_offsets():
    """Kind 5 (docs/protocol.md): header, then bpm, valid, warning, advised band, designed band
    as float64 at 48, 56, ..., 96, the tag at 104."""
    assert len(GOOD_H) == 120 and GOOD_H[5] == 5
    assert struct.unpack("<7d", GOOD_H[48:104]) == (152.5, 1.0, 1.0, 60.0, 165.0, 60.0, 100.0)
    assert wire.decode_heart(GOOD_H, 2) == HEART
    assert wire.key_heart("s1") == "bht/s1/slave/heart_rate"


def test_layout_matches_the_documented_offsets():
    """Independent of the encoder's Struct: read fields at the offsets of docs/protocol.md."""
    buf = wire.encode_master(master()._replace(e_in=0.5), 513, EPOCH, to_epoch=TARGET)
    assert buf[0:4] == b"BHTW"
    assert buf[4] == 4 and buf[5] == 1
    assert int.from_bytes(buf[6:8], "little") == 513
    assert buf[8] == 2 and buf[9:16] == bytes(7)
    assert int.from_bytes(buf[16:24], "little") == 7
    assert struct.unpack("<d", buf[24:32])[0] == 12.5
    assert int.from_bytes(buf[32:40], "little") == EPOCH
    assert int.from_bytes(buf[40:48], "little") == TARGET
    assert struct.unpack("<3d", buf[48:72]) == tuple(X)
    assert struct.unpack("<3d", buf[72:96]) == tuple(V)
    assert struct.unpack("<3d", buf[96:120]) == tuple(A)
    assert struct.unpack("<d", buf[120:128])[0] == 0.5
    assert buf[128:144] == bytes(16)  # no key: an all-zero tag
    signed = wire.encode_master(master()._replace(e_in=0.5), 513, EPOCH, KEY, TARGET)
    assert signed[:128] == buf[:128]
    raw = auth.sender_key(SESSION_KEY, "or1", "console")
    assert signed[128:] == hmac.new(raw, buf[:128], hashlib.sha256).digest()[:16]


def test_documented_example_bytes():
    m = master(x=(0.01, -0.002, 0.0), v=(0, 0, 0), a=(0, 0, 0))
    buf = wire.encode_master(m, 1, EPOCH, to_epoch=0xFEDCBA9876543210)
    assert buf[:48].hex(" ") == (
        "42 48 54 57 04 01 01 00 02 00 00 00 00 00 00 00 "
        "07 00 00 00 00 00 00 00 00 00 00 00 00 00 29 40 "
        "ef cd ab 89 67 45 23 01 10 32 54 76 98 ba dc fe"
    )
    assert buf[48:56].hex(" ") == "7b 14 ae 47 e1 7a 84 3f"


def test_version_1_is_rejected_with_a_message_that_says_so():
    """A schema-1 sender (32-byte header, no epoch: 104-byte samples) is told apart from garbage."""
    v1 = struct.pack("<4sBBHB7xQd9d", b"BHTW", 1, 1, 1, 2, 7, 12.5, *([0.0] * 9))
    for buf in (v1, _patch(GOOD_M, 4, "<B", 1)):
        with pytest.raises(wire.WireError) as e:
            wire.decode_master(buf)
        assert e.value.reason == "version"
        assert "version 1" in str(e.value) and "version 4" in str(e.value)


def test_version_2_and_3_samples_are_rejected_by_version():
    """A schema-2 sample (128 bytes, no E_in) and a schema-3 one (136 bytes, no to_epoch) are
    named by their version, not their length."""
    head = struct.pack("<4sBBHB7xQdQ", b"BHTW", 2, 1, 1, 2, 7, 12.5, EPOCH)
    for version, buf in ((2, head + bytes(72 + 16)), (3, GOOD_M[:4] + b"\x03" + GOOD_M[5:136])):
        with pytest.raises(wire.WireError) as e:
            wire.decode_master(buf)
        assert e.value.reason == "version" and f"version {version}" in str(e.value)
        assert "version 4" in str(e.value)


def test_keys():
    assert wire.key_master("s1") == "bht/s1/console/measured_cp"
    assert wire.key_slave("s1") == "bht/s1/slave/measured_cf"
    assert wire.key_state("s1", "slave") == "bht/s1/slave/operating_state"
    assert wire.key_alive("s1", "console") == "bht/s1/alive/console"
    for bad in ("", "a/b", "a*", "$x", "x" * 65):
        with pytest.raises(wire.WireError) as e:
            wire.key_master(bad)
        assert e.value.reason == "key"
    with pytest.raises(wire.WireError):
        wire.key_alive("s", "router")


def _patch(buf: bytes, offset: int, fmt: str, value) -> bytes:
    b = bytearray(buf)
    struct.pack_into(fmt, b, offset, value)
    return bytes(b)


GOOD_M = wire.encode_master(master(), 1, EPOCH)
GOOD_S = wire.encode_slave(slave(), 2, EPOCH)


def op(cmd="engage", role="console", seq=1, key=KEY_OP, sid=1, target=TARGET) -> bytes:
    return wire.encode_operator(cmd, role, seq, 3.5, sid, OP_EPOCH, target, key)


GOOD_OP = op()

REJECTIONS = [
    ("length", lambda: wire.decode_master(GOOD_M[:-1])),
    ("length", lambda: wire.decode_master(GOOD_M + b"\0")),
    ("length", lambda: wire.decode_state(GOOD_M, "console")),
    ("magic", lambda: wire.decode_master(b"XHTW" + GOOD_M[4:])),
    ("version", lambda: wire.decode_master(_patch(GOOD_M, 4, "<B", 5))),
    ("energy", lambda: wire.decode_master(_patch(GOOD_M, 120, "<d", -1.0))),
    ("kind", lambda: wire.decode_master(GOOD_S)),
    ("kind", lambda: wire.decode_slave(GOOD_M)),
    ("station", lambda: wire.decode_master(_patch(GOOD_M, 6, "<H", 0))),
    ("station", lambda: wire.decode_master(GOOD_M, station_id=9)),
    ("state", lambda: wire.decode_master(_patch(GOOD_M, 8, "<B", 5))),
    ("seq", lambda: wire.decode_master(_patch(GOOD_M, 16, "<Q", 0))),
    ("time", lambda: wire.decode_master(_patch(GOOD_M, 24, "<d", 0.0))),
    ("time", lambda: wire.decode_master(_patch(GOOD_M, 24, "<d", math.nan))),
    ("time", lambda: wire.decode_master(_patch(GOOD_M, 24, "<d", -1.0))),
    ("epoch", lambda: wire.decode_master(_patch(GOOD_M, 32, "<Q", 0))),
    ("epoch", lambda: wire.encode_master(master(), 1, 0)),
    ("mac", lambda: wire.decode_master(GOOD_M, key=KEY)),  # unsigned
    ("mac", lambda: wire.decode_master(wire.encode_master(master(), 1, EPOCH, KEY_S), key=KEY)),
    ("mac", lambda: wire.decode_state(wire.encode_state(1, 1.0, 1, 1, 9), "console", key=KEY)),
    ("nonfinite", lambda: wire.decode_master(_patch(GOOD_M, 56, "<d", math.inf))),
    ("nonfinite", lambda: wire.decode_slave(_patch(GOOD_S, 112, "<d", math.nan))),
    ("position", lambda: wire.decode_master(_patch(GOOD_M, 48, "<d", 1.5))),
    ("position", lambda: wire.decode_slave(_patch(GOOD_S, 80, "<d", -2.0))),
    ("velocity", lambda: wire.decode_master(_patch(GOOD_M, 80, "<d", 6.0))),
    ("velocity", lambda: wire.decode_slave(_patch(GOOD_S, 96, "<d", -9.0))),
    ("acceleration", lambda: wire.decode_master(_patch(GOOD_M, 104, "<d", 2000.0))),
    ("force", lambda: wire.decode_slave(_patch(GOOD_S, 48, "<d", 51.0))),
    ("key", lambda: wire.key_master("or/3")),
    ("operator", lambda: wire.decode_operator(GOOD_OP, "slave", key=KEY_OP)),  # engage
    ("operator", lambda: wire.decode_operator(_patch(GOOD_OP, 48, "<B", 9), "console")),
    ("operator", lambda: wire.encode_operator("engage", "slave", 1, 1.0, 2, 1, 1)),
    ("version", lambda: wire.decode_operator(b"engage", "console")),  # the old ASCII form
    ("version", lambda: wire.decode_operator(b"reset\n", "slave")),
    ("length", lambda: wire.decode_operator(b"fly", "console")),
    ("kind", lambda: wire.decode_operator(_patch(GOOD_OP, 5, "<B", 3), "console")),
    ("heart", lambda: wire.decode_heart(_patch(GOOD_H, 48, "<d", 401.0))),
    ("heart", lambda: wire.decode_heart(_patch(GOOD_H, 80, "<d", -1.0))),
    ("heart", lambda: wire.decode_heart(_patch(GOOD_H, 56, "<d", 0.5))),
    ("heart", lambda: wire.decode_heart(_patch(GOOD_H, 96, "<d", 500.0))),
    ("length", lambda: wire.decode_heart(GOOD_H[:-1])),
    ("mac", lambda: wire.decode_heart(GOOD_H, key=KEY)),
    ("station", lambda: wire.decode_operator(GOOD_OP, "console", station_id=2)),
    ("epoch", lambda: wire.decode_operator(_patch(GOOD_OP, 40, "<Q", 0), "console")),
    ("mac", lambda: wire.decode_operator(GOOD_OP, "console", key=KEY)),  # the sample key
    ("mac", lambda: wire.decode_operator(op(key=KEY), "console", key=KEY_OP)),
    ("mac", lambda: wire.decode_operator(op(key=None), "console", key=KEY_OP)),
    ("heart", lambda: wire.decode_heart(_patch(GOOD_H, 88, "<d", 5.0))),  # below a HeartBand
    ("heart", lambda: wire.decode_heart(_patch(GOOD_H, 96, "<d", 50.0))),  # min 60 > max 50
    (
        "signature",
        lambda: wire.decode_state(wire.encode_state(1, 1.0, 1, 1, 9), "console", verifier=VERIFIER),
    ),  # unsigned
    (
        "operator",
        lambda: wire.decode_state(_patch(wire.encode_state(1, 1.0, 1, 2, 9), 64, "<B", 1), "slave"),
    ),  # an engage acknowledged by a slave
    ("peer_epoch", lambda: _admitted(wire.encode_master(master(), 1, EPOCH, KEY, TARGET + 1))),
    (
        "replay",
        lambda: _filtered((1, 0.0), (1, 0.001, 2), (2, 0.002, 2), (3, 0.003, 2), (9, 0.004)),
    ),
    ("new_epoch", lambda: _filtered((1, 0.0), (2, 0.001), (3, 0.002, 2))),
    ("duplicate", lambda: _filtered((1, 0.0), (2, 0.001), (2, 0.001))),
    ("out_of_order", lambda: _filtered((5, 0.0), (6, 0.001), (4, 0.002))),
    ("seq_jump", lambda: _filtered((1, 0.0), (2, 0.001), (2**63, 0.002))),
    ("clock", lambda: _filtered((1, 0.0), (2, 0.001), (3, 1e9))),
    ("stale", lambda: _filtered((1, 0.0), (2, 0.001), (3, 0.002 - 1.5))),
]


def _admitted(buf: bytes) -> None:
    """A master sample through a receive callback's admission for the console run TARGET."""
    from common.admission import Admission

    adm = Admission(wire.Kind.MASTER, TARGET, KEY)
    if not adm(buf, 1.0):
        (reason,) = adm.rejected
        raise wire.WireError(reason, "refused on receipt")


def _filtered(*samples: tuple) -> None:
    """Samples (seq, t_send[, epoch, default 1]) into a LinkFilter, received 1 ms apart, 0.5 ms
    after the first t_send; only the last one's rejection is raised."""
    f = LinkFilter(LinkBounds())
    for k, (seq, t_send, *epoch) in enumerate(samples):
        try:
            f.check(epoch[0] if epoch else 1, seq, t_send, 1e-3 * k + 0.0005)
        except wire.WireError:
            if k == len(samples) - 1:
                raise


@pytest.mark.parametrize(("reason", "call"), REJECTIONS, ids=[r for r, _ in REJECTIONS])
def test_rejection_reasons(reason, call):
    with pytest.raises(wire.WireError) as e:
        call()
    assert e.value.reason == reason
    assert isinstance(e.value, BhtError)
    assert reason in wire.WireError.REASONS


def test_every_reason_is_exercised():
    covered = {r for r, _ in REJECTIONS}
    # "overflow" (a full operator queue) is the station loop's: tests/runtime/test_loop.py
    assert covered | {"overflow"} == set(wire.WireError.REASONS)


def test_reserved_bytes_are_ignored():
    b = bytearray(GOOD_M)
    b[9:16] = b"\xff" * 7
    assert wire.decode_master(bytes(b)).seq == 7


def test_custom_bounds():
    tight = wire.Bounds(position_m=0.005)
    with pytest.raises(wire.WireError) as e:
        wire.decode_master(GOOD_M, bounds=tight)
    assert e.value.reason == "position"


def test_encoder_refuses_invalid_samples():
    for kw, reason in ((dict(seq=0), "seq"), (dict(t=0.0), "time"), (dict(x=(0, 0)), "length")):
        with pytest.raises(wire.WireError) as e:
            wire.encode_master(master(**kw), 1, EPOCH)
        assert e.value.reason == reason
    with pytest.raises(wire.WireError) as e:
        wire.encode_master(master(), 0, EPOCH)
    assert e.value.reason == "station"


@settings(max_examples=400, deadline=None)
@given(st.binary(min_size=0, max_size=160))
def test_arbitrary_bytes_only_raise_wire_error(data):
    for decode in (wire.decode_master, wire.decode_slave):
        try:
            decode(data)
        except wire.WireError as e:
            assert e.reason in wire.WireError.REASONS
    try:
        wire.decode_state(data, "console")
    except wire.WireError:
        pass


@settings(max_examples=300, deadline=None)
@given(
    st.binary(min_size=96, max_size=96),
    st.sampled_from([1, 2]),
    st.integers(0, 5),
    st.integers(0, 2**64 - 1),
)
def test_valid_header_random_payload(payload, kind, state, seq):
    """A valid header with random payload bytes: decoded values are always finite and bounded."""
    buf = wire.HEADER.pack(b"BHTW", wire.SCHEMA_VERSION, kind, 1, state, seq, 1.0, 1, 1) + payload
    decode = wire.decode_master if kind == 1 else wire.decode_slave
    try:
        s = decode(buf)
    except wire.WireError:
        return
    vals = np.concatenate([s.x, s.v]) if kind == 1 else np.concatenate([s.f_env, s.x, s.v])
    assert np.all(np.isfinite(vals)) and np.all(np.abs(vals) <= 1000.0)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-0.99, 0.99), min_size=9, max_size=9),
    st.integers(1, 2**64 - 1),
    st.floats(1e-9, 1e9),
)
def test_round_trip_property(vals, seq, t):
    m = master(seq=seq, t=t, x=vals[0:3], v=vals[3:6], a=vals[6:9])
    got = wire.decode_master(wire.encode_master(m, 1, EPOCH))
    assert got.seq == seq and got.t_send == t
    np.testing.assert_array_equal(np.concatenate([got.x, got.v, got.a]), vals)


def test_signed_round_trips_verify_with_the_senders_key_only():
    m = wire.encode_master(master(), 1, EPOCH, KEY)
    assert wire.decode_master(m, 1, key=KEY).seq == 7
    assert wire.decode_master(m).seq == 7  # a receiver without a key does not check
    sl = wire.encode_slave(slave(), 2, EPOCH, KEY_S)
    assert wire.decode_slave(sl, 2, key=KEY_S).seq == 3
    st_ = wire.encode_state(5, 2.0, OperatingState.PAUSED, 2, EPOCH, KEY_S)
    assert wire.decode_state(st_, "slave", 2, key=KEY_S).seq == 5
    others = (
        KEY_S,  # the other role of the same session
        auth.SenderKey(auth.sender_key(SESSION_KEY, "or2", "console")),  # another session
        auth.SenderKey(auth.sender_key(bytes(32), "or1", "console")),  # another session key
    )
    for k in others:
        with pytest.raises(wire.WireError) as e:
            wire.decode_master(m, 1, key=k)
        assert e.value.reason == "mac"


def test_sender_key_is_rfc5869_hkdf_sha256():
    """Cross-checked against the `cryptography` package's HKDF (another implementation)."""
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.kdf.hkdf import HKDF

    ikm = bytes(range(40))
    want = HKDF(hashes.SHA256(), 32, salt=None, info=b"bht wire v2|or7|slave").derive(ikm)
    assert auth.sender_key(ikm, "or7", "slave") == want
    with pytest.raises(ValueError):
        auth.sender_key(bytes(31), "or7", "slave")


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 143), st.integers(1, 255))
def test_any_changed_byte_of_a_signed_message_is_rejected(pos, flip):
    m = bytearray(wire.encode_master(master(), 1, EPOCH, KEY))
    m[pos] ^= flip
    with pytest.raises(wire.WireError) as e:
        wire.decode_master(bytes(m), 1, key=KEY)
    assert e.value.reason == {0: "magic", 1: "magic", 2: "magic", 3: "magic", 4: "version"}.get(
        pos, "mac"
    )


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=144, max_size=144), st.sampled_from([1, 2]))
def test_no_message_made_without_the_key_decodes(data, kind):
    """Well-formed header, any payload and tag: a keyed receiver takes none of them."""
    buf = wire.HEADER.pack(b"BHTW", wire.SCHEMA_VERSION, kind, 1, 2, 7, 1.0, EPOCH, 1) + data[48:]
    decode = wire.decode_master if kind == 1 else wire.decode_slave
    with pytest.raises(wire.WireError) as e:
        decode(buf, key=KEY)
    assert e.value.reason == "mac"


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=32, max_size=32), st.binary(min_size=0, max_size=300))
def test_sender_key_tags_equal_the_standard_librarys_hmac(key, body):
    assert auth.SenderKey(key).tag(body) == auth.reference_tag(key, body)
    assert auth.SenderKey(key).verify(body, auth.reference_tag(key, body))


# ------------------------------------------------------------------------ operator commands


def test_operator_command_layout_matches_the_documented_offsets():
    """Kind 4 read at the offsets of docs/protocol.md, independent of the encoder's Struct."""
    buf = op("clutch", seq=5, key=None)
    assert len(buf) == 72 and buf[0:4] == b"BHTW" and buf[4] == 4 and buf[5] == 4
    assert int.from_bytes(buf[6:8], "little") == 1 and buf[8:16] == bytes(8)
    assert int.from_bytes(buf[16:24], "little") == 5
    assert struct.unpack("<d", buf[24:32])[0] == 3.5
    assert int.from_bytes(buf[32:40], "little") == OP_EPOCH
    assert int.from_bytes(buf[40:48], "little") == TARGET
    assert buf[48] == 2 and buf[49:56] == bytes(7)  # engage 1, clutch 2, reset 3
    raw = auth.sender_key(SESSION_KEY, "or1", "console-operator")
    signed = op("clutch", seq=5)
    assert signed[:56] == buf[:56]
    assert signed[56:] == hmac.new(raw, buf[:56], hashlib.sha256).digest()[:16]


def test_operator_command_round_trip_with_its_own_key():
    got = wire.decode_operator(GOOD_OP, "console", station_id=1, key=KEY_OP)
    assert got == wire.OperatorCommand(1, 3.5, OP_EPOCH, TARGET, "engage")
    assert wire.operator_role("slave") == "slave-operator"
    slave_reset = wire.encode_operator("reset", "slave", 2, 1.0, 2, OP_EPOCH, TARGET)
    assert wire.decode_operator(slave_reset, "slave", station_id=2).command == "reset"


def test_the_old_ascii_operator_form_is_rejected_with_a_message_that_says_so():
    with pytest.raises(wire.WireError) as e:
        wire.decode_operator(b"clutch", "console")
    assert e.value.reason == "version" and "ASCII operator command" in str(e.value)


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=32, max_size=32), st.sampled_from(["console", "slave"]))
def test_no_operator_command_made_without_the_key_decodes(data, role):
    """A well-formed command with any target and tag: a keyed station takes none of them."""
    body = wire.OPERATOR.pack(
        b"BHTW", wire.SCHEMA_VERSION, 4, 1, 0, 1, 1.0, OP_EPOCH, 1, 3, bytes(16)
    )[:40]  # the header up to the target epoch, which `data` supplies with the rest
    with pytest.raises(wire.WireError) as e:
        wire.decode_operator(body + data, role, key=KEY_OP)
    assert e.value.reason == "mac"
