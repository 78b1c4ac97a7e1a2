"""LinkFilter: sequence, age and clock offset of a peer stream; no single message poisons it."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from common import wire
from common.auth import SenderKey, sender_key
from common.linkfilter import SILENCE, LinkBounds, LinkFilter, OperatorFilter
from common.messages import MasterSample, OperatingState
from common.safety import SafetyConfig
from common.wire import WireError

DT = 1e-3  # the peer's control period [s]
B = LinkBounds(timeout_s=0.05, window_s=0.5, seq_jump_max=100, confirm=3)
E1, E2 = 0x1111, 0x2222  # wire epochs of two runs of the peer


def reason(f: LinkFilter, seq: int, t_send: float, t_recv: float, epoch=E1) -> str | None:
    """None if accepted, else the rejection reason."""
    try:
        f.check(epoch, seq, t_send, t_recv)
    except WireError as e:
        return e.reason
    return None


def genuine(f: LinkFilter, seqs, offset=0.0, latency=0.0005, epoch=E1) -> list[str | None]:
    return [reason(f, s, s * DT, s * DT + offset + latency, epoch) for s in seqs]


# ------------------------------------------------------------------------------------ unit tests


@given(offset=st.floats(-1e6, 1e6), latency=st.floats(0.0, 0.01))
def test_steady_stream_is_accepted_whatever_the_clock_offset(offset, latency):
    f = LinkFilter(LinkBounds())
    for k in range(1, 50):
        t_send = k * 1e-3
        assert f.check(E1, k, t_send, t_send + offset + latency) <= 1e-6 + 1e-9 * abs(offset)


def test_a_sample_held_longer_than_the_timeout_is_rejected_and_changes_nothing():
    f = LinkFilter(LinkBounds())
    offset = 1234.5  # another host's clock
    for k in range(1, 11):
        f.check(E1, k, k * 1e-3, k * 1e-3 + offset + 0.0005)
    assert f.check(E1, 20, 0.020, 0.020 + offset + 0.0005 + 0.049) == pytest.approx(0.049)
    assert reason(f, 21, 0.021, 0.021 + offset + 0.0005 + 1.5) == "stale"  # 1.5 s in a queue
    assert f.last == 20 and f.gaps == 9
    assert f.check(E1, 22, 0.022, 0.022 + offset + 0.0005) == pytest.approx(0.0)
    assert f.gaps == 10  # 21 was rejected, so it counts as skipped


@pytest.mark.parametrize(
    ("seq", "t_send", "why"),
    [
        (2**63, None, "seq_jump"),  # the forged master sample
        (2**64 - 1, 1.0, "seq_jump"),  # the secure-mode glitch: huge seq and an old stamp
        (None, 1e9, "clock"),  # far-future t_send: once poisoned the running minimum
        (None, -1e9 + 1.0, "stale"),
        (3, None, "out_of_order"),
        (10, None, "duplicate"),
    ],
)
def test_one_forged_sample_is_rejected_and_the_real_stream_goes_on(seq, t_send, why):
    f = LinkFilter(B)
    assert genuine(f, range(1, 11)) == [None] * 10
    seq = 11 if seq is None else seq
    t_send = 10.5 * DT if t_send is None else t_send
    assert reason(f, seq, t_send, 10.6 * DT) == why
    assert f.last == 10 and f.gaps == 0 and f.offset_s(11 * DT) == pytest.approx(0.0005)
    assert genuine(f, range(11, 200)) == [None] * 189
    assert f.gaps == 0 and f.adopted == 0


def test_a_restarted_peer_is_accepted_after_confirm_samples_and_its_old_run_is_a_replay():
    f = LinkFilter(B)
    genuine(f, range(1, 400))
    # the peer restarts 50 ms later from seq 1 with a new epoch (same host: same clock)
    t0 = 0.45
    got = [reason(f, s, t0 + s * DT, t0 + s * DT + 0.0005, E2) for s in range(1, 21)]
    assert got == ["new_epoch"] * (B.confirm - 1) + [None] * (21 - B.confirm)
    assert f.adopted == 1 and f.last == 20 and f.epoch == E2 and f.previous == E1
    # the previous run's messages, replayed now (fresh t_send, next seq) between the new run's:
    # rejected, and the new run goes on
    for k in range(50):
        t = t0 + (21 + k) * DT
        assert reason(f, 400 + k, t - 0.0004, t - 0.0004 + 0.0005, E1) == "replay"
        assert reason(f, 21 + k, t, t + 0.0005, E2) is None
    # once nothing of the old run was accepted for window_s, it is retired for good
    got = [reason(f, s, t0 + s * DT, t0 + s * DT + 0.0005, E2) for s in range(71, 600)]
    assert got == [None] * len(got) and f.retired == (E1,) and f.previous == 0
    t = t0 + 600 * DT
    assert [reason(f, 500 + k, t + k * DT, t + k * DT + 0.0005, E1) for k in range(9)] == [
        "replay"
    ] * 9


def test_a_live_reference_is_never_replaced_by_a_newcomer():
    """A key holder's burst beside the live stream (a new epoch, or the same epoch with a seq
    jump), each burst sample between two real ones: the burst is never adopted, however long,
    since the reference never falls silent for SILENCE * timeout_s."""
    for burst_epoch, burst_seq in ((E2, 1), (E1, 10**9)):
        f = LinkFilter(B)
        genuine(f, range(1, 100))
        for k in range(200):
            s, t = 100 + k, (100 + k) * DT
            for j in range(5):  # five consecutive, consistent burst samples per real period
                bs = burst_seq + 5 * k + j
                assert reason(f, bs, t + j * 1e-4, t + j * 1e-4 + 0.0005, burst_epoch) is not None
            assert reason(f, s, t + 0.0006, t + 0.0011) is None
        assert f.adopted == 0 and f.epoch == E1 and f.last == 299


@pytest.mark.parametrize("burst_epoch, burst_seq", [(E2, 1), (E1, 10**9)])
def test_a_stream_adopted_in_error_is_undone_when_the_real_one_resumes(burst_epoch, burst_seq):
    """The real stream stalls for 0.1 s (longer than the silence), a key holder's burst of 57
    samples (a new epoch, or the seq jump of issue 27) is adopted, then falls silent; the real
    stream resumes where it was: re-adopted after confirm samples, the burst's epoch retired."""
    f = LinkFilter(B)
    genuine(f, range(1, 100))
    t_b = 0.2
    got = [reason(f, burst_seq + j, t_b + j * 1e-4, t_b + j * 1e-4 + 0.0005, burst_epoch)
           for j in range(57)]  # fmt: skip
    assert got[B.confirm - 1 :] == [None] * (57 - B.confirm + 1)
    assert f.adopted == 1 and f.epoch == burst_epoch and f.previous == E1
    # the real stream resumes 1 ms after the burst's end (it kept counting while stalled)
    got = [reason(f, s, s * DT, s * DT + 0.0005) for s in range(207, 230)]
    assert got == [got[0]] * (B.confirm - 1) + [None] * (23 - B.confirm + 1)
    assert f.epoch == E1 and f.last == 229 and f.reverted == 1
    assert f.retired == ((burst_epoch,) if burst_epoch != E1 else ())
    assert f.previous == 0


def test_the_seq_of_one_epoch_never_goes_back():
    """A restart without a new epoch (or a replay of this run) is never taken, however many
    consistent samples follow: only a new epoch resets the sequence."""
    f = LinkFilter(B)
    genuine(f, range(1, 400))
    t0 = 0.45
    got = [reason(f, s, t0 + s * DT, t0 + s * DT + 0.0005) for s in range(1, 400)]
    assert set(got) == {"out_of_order", "duplicate"} and f.adopted == 0 and f.last == 399


def test_one_forged_new_epoch_retires_nothing():
    f = LinkFilter(B)
    genuine(f, range(1, 100))
    for k in range(B.confirm - 1):  # fewer than confirm forged samples of a made-up epoch
        assert reason(f, 1 + k, (99.5 + k) * DT, (99.6 + k) * DT, epoch=0xBAD) == "new_epoch"
    assert genuine(f, range(100, 200)) == [None] * 100
    assert f.retired == () and f.epoch == E1


def test_a_new_clock_epoch_ahead_is_confirmed_like_a_restart():
    """The peer's clock jumps 30 s ahead: its samples are "clock" until the reference has been
    silent for SILENCE * timeout_s (25 ms here, half the link timeout: the station does not
    pause), then the consistent candidate is adopted."""
    f = LinkFilter(B)
    genuine(f, range(1, 100))
    got = [reason(f, k, k * DT + 30.0, k * DT + 0.0005) for k in range(100, 140)]
    t_last = 99 * DT + 0.0005  # the receive time of the last accepted sample
    first = next(k for k in range(40) if (100 + k) * DT + 0.0005 - t_last >= SILENCE * B.timeout_s)
    assert 23 <= first <= 25  # about 25 ms
    assert got == ["clock"] * first + [None] * (40 - first)
    assert f.retired == ()  # the same run: its epoch stays


def test_a_stream_that_is_only_late_is_taken_when_the_reference_lapses():
    """Every sample 0.2 s late (> timeout): a queue, not a restart. Rejected as stale until
    window_s after the last accepted sample; then the reference lapses and the stream is taken
    (the reference recovers by itself)."""
    f = LinkFilter(B)
    genuine(f, range(1, 100))  # last accepted at t_recv 0.0995
    late = range(100, 1000)
    got = genuine(f, late, latency=0.2005)
    t_recv = [s * DT + 0.2005 for s in late]
    first = got.index(None)
    # stale, and once the seq is more than seq_jump_max past the last accepted, seq_jump
    assert got[0] == "stale" and set(got[:first]) == {"stale", "seq_jump"}
    assert t_recv[first] >= 99 * DT + 0.0005 + B.window_s > t_recv[first - 1]
    assert set(got[first:]) == {None}


def test_the_window_follows_a_drifting_clock_that_a_running_minimum_would_not():
    """The peer's clock runs 200 ppm slow: the delay grows 0.2 ms/s, 60 ms after 300 s (more than
    the timeout over the first sample's delay), but only 0.1 ms over the 0.5 s window."""
    f = LinkFilter(B)
    for k in range(1, 30_001):  # 100 Hz for 300 s
        t_recv = k * 0.01
        f.check(E1, k, t_recv * (1 - 200e-6), t_recv + 0.0005)
    assert f.adopted == 0 and f.gaps == 0
    assert f.offset_s(300.0) == pytest.approx(300.0 * 200e-6 + 0.0005, abs=2e-4)


def test_a_forged_first_sample_costs_at_most_confirm_real_samples():
    f = LinkFilter(B)
    assert reason(f, 2**63, 1e9, 0.0, epoch=0xBAD) is None  # nothing to judge it by: tentative
    got = genuine(f, range(1, 50))
    assert got == ["new_epoch"] * (B.confirm - 1) + [None] * (50 - B.confirm)
    assert f.retired == (0xBAD,)


def test_reset_forgets_the_reference_but_keeps_the_gap_count():
    f = LinkFilter(B)
    genuine(f, [1, 2, 5])
    assert f.gaps == 2
    f.reset()
    assert genuine(f, [1]) == [None] and f.gaps == 2
    f.reset()
    assert genuine(f, [1], epoch=E2) == [None]  # any epoch not retired


def test_bounds_from_the_safety_config():
    s = SafetyConfig(link_timeout_s=0.25, link_window_s=3.0, link_seq_jump_max=7, link_confirm=4)
    assert LinkBounds.of(s) == LinkBounds(0.25, 3.0, 7, 4)
    for bad in (dict(timeout_s=0.0), dict(window_s=0.01), dict(seq_jump_max=0), dict(confirm=1)):
        with pytest.raises(ValueError):
            LinkBounds(**bad)


# ----------------------------------------------------------------------------- property tests

# A forged message, relative to the real stream's state when it is injected: of the real epoch,
# its seq is beyond the jump bound ahead or not newer than the last real one, or its t_send is off
# by more than the timeout (early or late), the other field then arbitrary; or of any other epoch
# with any seq and t_send, plausible ones included.
far_seq = st.one_of(
    st.integers(B.seq_jump_max + 1, 2**64).map(lambda j: ("ahead", j)),
    st.integers(0, 10**6).map(lambda j: ("back", j)),
)
far_time = st.one_of(
    st.floats(B.timeout_s * 1.01, 1e9).map(lambda e: ("late", e)),
    st.floats(B.timeout_s * 1.01, 1e9).map(lambda e: ("early", e)),
)
near_seq = st.integers(-5, 5).map(lambda j: ("near", j))
ok_time = st.floats(0.0, B.timeout_s / 2).map(lambda e: ("ok", e))
other_epoch = st.integers(1, 2**64 - 1).filter(lambda e: e != E1)
forgery = st.one_of(
    st.tuples(far_seq, st.floats(-1e9, 1e9), st.just(E1)),
    st.tuples(near_seq, far_time, st.just(E1)),
    st.tuples(st.one_of(near_seq, far_seq), st.one_of(ok_time, far_time), other_epoch),
)
real_gap = st.integers(1, B.seq_jump_max)
LAT_MAX = B.timeout_s / 2  # the real link's latency spread, inside the timeout


def forged_message(spec, last: int, t: float, offset: float) -> tuple[int, float, float, int]:
    (sk, sv), tv, epoch = spec
    if sk == "ahead":
        seq = last + sv
    elif sk == "back":
        seq = max(1, last - sv)
    else:
        seq = max(1, last + sv)
    if isinstance(tv, tuple):
        tk, e = tv
        t_send = t - offset - {"late": LAT_MAX + e, "early": -e, "ok": e}[tk]
    else:
        t_send = tv
    return seq, t_send, t, epoch


@settings(max_examples=300, deadline=None)
@given(
    gaps=st.lists(real_gap, min_size=5, max_size=80),
    latency=st.lists(st.floats(0.0, LAT_MAX), min_size=80, max_size=80),
    offset=st.floats(-1e5, 1e5),
    forged=st.dictionaries(
        st.integers(B.confirm, 80), st.lists(forgery, min_size=1, max_size=B.confirm - 1)
    ),
)
def test_forged_runs_shorter_than_confirm_never_change_the_accepted_real_stream(
    gaps, latency, offset, forged
):
    """A real stream (gaps up to the jump bound, latency within half the timeout, any clock
    offset) with runs of up to confirm-1 out-of-bound forged messages injected anywhere after the
    reference is established: every real sample is accepted, every forged one rejected, and the
    seq and gap count are those of the real stream alone."""
    f = LinkFilter(B)
    seq, real_gaps, t_recv = 0, 0, 0.0
    for k, g in enumerate(gaps):
        for spec in forged.get(k, []):  # received at the instant of the last real sample
            fs, ft, fr, fe = forged_message(spec, seq, t_recv, offset)
            assert reason(f, fs, ft, fr, fe) is not None, (spec, fs, ft, fr, fe)
        seq += g
        real_gaps += g - 1 if k else 0
        t_recv = seq * DT + offset + latency[k]
        assert reason(f, seq, seq * DT, t_recv) is None
    assert f.last == seq and f.gaps == real_gaps
    assert f.adopted == 0


@settings(max_examples=300, deadline=None)
@given(
    n_old=st.integers(B.confirm, 60),
    start=st.integers(1, 2**63),
    offset=st.floats(-1e5, 1e5),
    new_offset=st.floats(-1e5, 1e5),
    pause=st.floats(0.0, 2 * B.window_s),
)
def test_a_restarted_peer_is_re_accepted(n_old, start, offset, new_offset, pause):
    """After a real stream, the peer restarts `pause` seconds later from any seq with any new
    clock offset: its samples are all accepted from the confirm-th on, or if they are only late
    (stale by the old reference), from the first received window_s after the old stream's last
    accepted sample."""
    f = LinkFilter(B)
    assert genuine(f, range(1, n_old + 1), offset=offset) == [None] * n_old
    t_last = n_old * DT + offset + 0.0005  # receive time of the last old sample
    got, t_recv = [], []
    for k in range(1000):
        tr = t_last + pause + (k + 1) * DT
        got.append(reason(f, start + k, tr - new_offset - offset - 0.0005, tr, E2))
        t_recv.append(tr)
    assume(abs(new_offset - B.timeout_s) > 1e-6)  # not on the boundary, where rounding decides
    silence = B.timeout_s * SILENCE
    assume(all(abs(tr - t_last - silence) > 1e-9 for tr in t_recv[:60]))
    late = new_offset > B.timeout_s  # its delay exceeds the old reference's by the timeout
    # a new epoch is adopted once confirmed and once the old stream has been silent long enough
    first = max(B.confirm - 1, next(k for k, tr in enumerate(t_recv) if tr - t_last > silence))
    if late:  # ... and if late, by confirm samples after the old reference lapsed
        first = (
            B.confirm
            - 1
            + next(k for k, tr in enumerate(t_recv) if tr > t_last + B.window_s + 1e-6)
        )
    assert set(got[first:]) == {None}, (got[first - 2 : first + 3], first)
    assert f.last == start + 999 and f.epoch == E2 and f.retired == (E1,)
    # a replay of the old run, now, with any seq and any plausible t_send: rejected
    tr = t_recv[-1]
    for k in range(B.confirm * 2):
        assert reason(f, n_old + 1 + k, tr - offset - 0.0005, tr, E1) == "replay"


@settings(max_examples=200, deadline=None)
@given(
    run=st.lists(
        st.tuples(
            st.integers(1, 2**64 - 1),
            st.floats(-1e9, 1e9),
            st.one_of(st.just(E1), st.integers(1, 2**64 - 1)),
        ),
        min_size=1,
        max_size=B.confirm - 1,
    ),
    offset=st.floats(-1e5, 1e5),
)
def test_forged_messages_before_the_real_stream_cost_at_most_confirm_samples(run, offset):
    """Up to confirm-1 arbitrary samples (the real epoch copied, or any other) reach the filter
    before the real stream does: from the confirm-th real sample on, all are accepted."""
    f = LinkFilter(B)
    for k, (seq, t_send, epoch) in enumerate(run):
        reason(f, seq, t_send, offset + k * 1e-4, epoch)
    got = genuine(f, range(1, 60), offset=offset)
    assert set(got[B.confirm - 1 :]) == {None}, got


# ------------------------------------- the keyed receive path: decoder, then filter (property)

SESSION_KEY = bytes(range(32))
KEY = SenderKey(sender_key(SESSION_KEY, "or1", "console"))
# keys a forger might hold or guess: the other role's, another session's, the console's operator
# key (another label of the same session), an all-zero key
WRONG_KEYS = [
    SenderKey(sender_key(SESSION_KEY, "or1", "slave")),
    SenderKey(sender_key(SESSION_KEY, "or2", "console")),
    SenderKey(sender_key(SESSION_KEY, "or1", "console-operator")),
    SenderKey(bytes(32)),
]
GENUINE_EPOCH, N_GENUINE, T0 = 0x0123_4567_89AB_CDEF, 30, 5.0


def genuine_stream() -> list[tuple[bytes, float]]:
    """(bytes, t_recv) of the console's samples seq 1..N, 1 ms apart, 0.5 ms latency."""
    z = np.zeros(3)
    out = []
    for k in range(1, N_GENUINE + 1):
        x = np.array([k * 1e-4, 0.0, 0.0])
        m = MasterSample(k, T0 + k * DT, OperatingState.ENGAGED, x, z, z)
        out.append((wire.encode_master(m, 1, GENUINE_EPOCH, KEY), T0 + k * DT + 5e-4))
    return out


GENUINE = genuine_stream()


@st.composite
def keyless_message(draw) -> bytes:
    """A master sample made without the console's key: any bytes, a well-formed one with any
    header and payload and a guessed tag or one under a wrong key, or a genuine one altered."""
    kind = draw(st.sampled_from(["bytes", "fields", "altered"]))
    if kind == "bytes":
        return draw(st.binary(max_size=160))
    if kind == "altered":
        buf = bytearray(draw(st.sampled_from(GENUINE))[0])
        pos = draw(st.integers(0, len(buf) - 1))
        buf[pos] ^= draw(st.integers(1, 255))
        return bytes(buf)
    seq = draw(st.one_of(st.integers(1, N_GENUINE + 5), st.integers(0, 2**64 - 1)))
    t_send = draw(st.one_of(st.floats(T0, T0 + 0.05), st.floats(allow_nan=True)))
    epoch = draw(st.one_of(st.just(GENUINE_EPOCH), st.integers(0, 2**64 - 1)))
    x = draw(st.lists(st.floats(-0.5, 0.5), min_size=9, max_size=9))
    state = draw(st.integers(0, 4))
    body = wire.MASTER.pack(
        b"BHTW", wire.SCHEMA_VERSION, 1, 1, state, seq, t_send, epoch, 0, *x, 0.0, bytes(16)
    )[:-16]
    key = draw(st.one_of(st.none(), st.sampled_from(WRONG_KEYS)))
    tag = key.tag(body) if key is not None else draw(st.binary(min_size=16, max_size=16))
    return body + tag


def accepted(messages: list[tuple[bytes, float]]) -> list[tuple[int, float]]:
    """What a keyed receiver takes, in order: (seq, x) of each sample that passes the decoder
    (tag under the console's key) and then the link filter."""
    f, out = LinkFilter(B), []
    for buf, t_recv in messages:
        try:
            m = wire.decode_master(buf, 1, key=KEY)
            f.check(wire.epoch_of(buf), m.seq, m.t_send, t_recv)
        except WireError:
            continue
        out.append((m.seq, float(m.x[0])))
    return out


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, N_GENUINE), keyless_message()), max_size=40))
def test_no_message_made_without_the_key_changes_the_accepted_stream(forgeries):
    """Forged messages (arrival slot, bytes) interleaved with the genuine stream: the receiver
    takes exactly the genuine samples, in order, as it does with no forgery at all."""
    want = [(k, k * 1e-4) for k in range(1, N_GENUINE + 1)]  # every genuine sample, by hand
    assert accepted(GENUINE) == want
    mixed = list(GENUINE)
    for slot, buf in sorted(forgeries, key=lambda f: -f[0]):  # later slots first: indices hold
        t = GENUINE[slot][1] if slot < N_GENUINE else GENUINE[-1][1] + DT
        mixed.insert(slot, (buf, t))
    assert accepted(mixed) == want


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(1, N_GENUINE), st.integers(0, N_GENUINE)), max_size=30))
def test_replays_of_genuine_samples_once_established_change_nothing(replays):
    """Copies of genuine samples already delivered (seq <= last, valid tags), replayed at any
    later point once `confirm` samples are taken: all rejected, the stream unchanged."""
    want = [(k, k * 1e-4) for k in range(1, N_GENUINE + 1)]
    mixed = list(GENUINE)
    for after, which in sorted(replays, key=lambda r: -r[0]):
        if after < B.confirm:
            continue
        copy = GENUINE[min(which, after - 1)][0]  # a sample delivered before slot `after`
        mixed.insert(after, (copy, GENUINE[after - 1][1] + 1e-4))
    assert accepted(mixed) == want


# ----------------------------------------------------------- operator commands (property)

OP_KEY = SenderKey(sender_key(SESSION_KEY, "or1", "console-operator"))
STATION_EPOCH, OP_EPOCH = 0x0C0C_0000_0000_0001, 0x0B0B_0000_0000_0001
PRESSES = ["clutch", "engage", "clutch", "engage", "reset", "clutch"]


def genuine_presses() -> list[tuple[bytes, float]]:
    return [
        (wire.encode_operator(w, "console", k, T0 + k, 1, OP_EPOCH, STATION_EPOCH, OP_KEY),
         T0 + k + 0.01)
        for k, w in enumerate(PRESSES, 1)
    ]  # fmt: skip


PRESS_BYTES = genuine_presses()


def applied(messages: list[tuple[bytes, float]]) -> list[str]:
    f, out = OperatorFilter(STATION_EPOCH), []
    for buf, t_recv in messages:
        try:
            c = wire.decode_operator(buf, "console", 1, OP_KEY)
            f.check(c.epoch, c.seq, c.target_epoch, c.t_send, t_recv)
        except WireError:
            continue
        out.append(c.command)
    return out


@st.composite
def forged_or_replayed_press(draw) -> bytes:
    """A command without the operator key (guessed tag, a wrong key, altered bytes, the old ASCII
    form) or a replay of a genuine press."""
    kind = draw(st.sampled_from(["replay", "fields", "altered", "ascii"]))
    if kind == "replay":
        return draw(st.sampled_from(PRESS_BYTES))[0]
    if kind == "ascii":
        return draw(st.sampled_from([b"engage", b"clutch", b"reset", b"engage\n"]))
    if kind == "altered":
        buf = bytearray(draw(st.sampled_from(PRESS_BYTES))[0])
        buf[draw(st.integers(0, len(buf) - 1))] ^= draw(st.integers(1, 255))
        return bytes(buf)
    seq = draw(st.integers(1, 2**64 - 1))
    epoch = draw(st.one_of(st.just(OP_EPOCH), st.integers(1, 2**64 - 1)))
    target = draw(st.one_of(st.just(STATION_EPOCH), st.integers(1, 2**64 - 1)))
    code = draw(st.integers(0, 255))
    body = wire.OPERATOR.pack(
        b"BHTW", wire.SCHEMA_VERSION, 4, 1, 0, seq, T0 + 1, epoch, target, code, bytes(16)
    )
    key = draw(st.one_of(st.none(), st.sampled_from([*WRONG_KEYS[:2], KEY])))
    tag = key.tag(body[:-16]) if key is not None else draw(st.binary(min_size=16, max_size=16))
    return body[:-16] + tag


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, len(PRESSES)), forged_or_replayed_press()), max_size=30))
def test_no_forged_or_replayed_command_is_applied(extra):
    """Forged commands and replays of genuine ones at any point: the station applies exactly
    the genuine presses, in order (a replay is refused even when it arrives right after)."""
    assert applied(PRESS_BYTES) == PRESSES
    mixed = list(PRESS_BYTES)
    for slot, buf in sorted(extra, key=lambda e: -e[0]):
        t = PRESS_BYTES[min(slot, len(PRESSES) - 1)][1]
        mixed.insert(slot, (buf, t))
    got = applied(mixed)
    assert got == PRESSES, got


def test_a_seq_jump_after_a_long_gap_keeps_its_own_epoch_alive():
    """The link back after 0.3 s (within window_s: a seq jump beyond the bound, adopted once
    confirmed): the replaced reference is of the same epoch, so when it is dropped window_s later
    nothing is retired and the stream goes on (found by tests/sim/test_safety.py: with a 4 s cut
    and a 10 s window both stations paused again 10 s after it)."""
    f = LinkFilter(B)
    genuine(f, range(1, 100))
    got = genuine(f, range(400, 1500))  # 0.3 s later, 1.1 s of samples (window_s is 0.5 s)
    assert got[: B.confirm - 1] == ["seq_jump"] * (B.confirm - 1)
    assert set(got[B.confirm - 1 :]) == {None}
    assert f.retired == () and f.previous == 0 and f.epoch == E1
