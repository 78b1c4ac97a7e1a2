"""Single forged messages against live stations, in the default peer configuration and through
the secure router (issue 13, parts 3, 4 and 7): a third party (tests/security/forger.py: struct,
hmac and zenoh only, written from docs/protocol.md) holding the session key, as a glitching
console would, puts well-formed, validly authenticated master samples with seq = 2^63, with
t_send = 1e9 s and with seq = 2^64 - 1 / t_send = 1.0 s (all with the console's epoch, copied
from its stream), plus schema-1 samples and samples without a valid tag, between the real
console's samples, then a stream of consecutive key-less samples from seq 2^62 (which,
unauthenticated, once made the slave follow it), samples tagged with valid keys of other
identities (the slave's, another session's console), replays of the console's own samples of
this run, and forged operator commands (a kind-4 clutch
without the key, the old ASCII word) on the console's operator key. Before, one of the first
three locked the slave out of the real console for the rest of the run (PAUSED 31-46 %), and a
command on the operator key was applied.

The bound comes from the configuration, not from this machine's speed: a rejected message
changes no filter state, so the real stream is never rejected because of one, and the slave
leaves ENGAGED only after link_timeout_s without an accepted sample. Even a forged sample taken as
a tentative reference costs at most link_confirm real samples (3 ms at 1 kHz), far below the
timeout, so the slave must see no link loss and (the issue's target) spend at most 1 % of the run
PAUSED after it first engaged.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from bht import certs
from bht.keys import write_key_file
from common.safety import SafetyConfig
from slave_station.station import LAYOUT as SL
from tests.distributed.conftest import HANDSHAKE_MAX

from .conftest import PY, free_port, wait_listening

pytestmark = pytest.mark.slow
FORGER = "tests/security/forger.py"
DURATION = 10.0  # the forger needs ~5 s after the slave engages
TIMEOUT_S = 0.25  # link watchdog widened as in tests/distributed/test_live.py (shared 2-core host)
REPEAT = 20
PAUSED_MAX = 0.01


def test_single_forged_samples_are_counted_and_never_lock_out_the_real_console(procs, tmp_path):
    """Default configuration: peer to peer on loopback, the forger a peer of both stations."""
    session = "forge1"
    pc, ps = free_port(), free_port()
    console_net = ["--zenoh-listen", f"tcp/127.0.0.1:{pc}"]
    slave_net = ["--zenoh-listen", f"tcp/127.0.0.1:{ps}", "--zenoh-connect", f"tcp/127.0.0.1:{pc}"]
    _attack(procs, tmp_path, session, console_net, slave_net, (str(pc), str(ps)))


def test_the_same_forgeries_through_the_secure_router(procs, tmp_path, pki):
    """Secure configuration: router with mutual TLS and the access control of this one session;
    the forger holds the console's certificate (so the router lets it put on the console's keys)
    and the viewer's (to read the stream), and the session key for the glitches as above."""
    session = "forge2"
    port = free_port()
    files = certs.write_zenoh_configs(
        tmp_path / "zenoh", pki["dir"], [f"127.0.0.1:{port}"], session=session
    )
    procs.start([PY, "-m", "bht.cli", "router", "--zenoh-config", str(files["router"])])
    wait_listening(port)
    _attack(procs, tmp_path, session, ["--zenoh-config", str(files["console"])],
            ["--zenoh-config", str(files["slave"])], (str(files["console"]), str(files["viewer"])))  # fmt: skip


def _attack(procs, tmp_path, session, console_net, slave_net, forger_net) -> None:
    key = write_key_file(tmp_path / "session.key")
    common = ["--session", session, "--out", str(tmp_path), "--wait-peer", "60", "--quiet",
              "--key-file", str(key),
              "--set", f"slave.safety.link_timeout_s={TIMEOUT_S}",
              "--set", f"master.safety.link_timeout_s={TIMEOUT_S}"]  # fmt: skip
    # the console outlives the slave, whose whole run is then with its real peer
    console = procs.start([PY, "-m", "bht.cli", "console", *common, "--duration",
                           str(DURATION + 3), *console_net])  # fmt: skip
    slave = procs.start([PY, "-m", "bht.cli", "slave", *common, "--duration", str(DURATION),
                         *slave_net])  # fmt: skip
    forger = procs.start([PY, FORGER, session, *forger_net, str(REPEAT), "60", str(key)])
    f_out, f_err = forger.communicate(timeout=DURATION + 90)
    _, c_err = console.communicate(timeout=DURATION + 90)
    _, s_err = slave.communicate(timeout=DURATION + 90)
    assert console.returncode == 0, c_err[-2000:]
    assert slave.returncode == 0, s_err[-2000:]
    lines = [ln for ln in f_out.splitlines() if ln.startswith("{")]
    assert lines, f_err[-2000:]
    attack = json.loads(lines[-1])
    want = {"seq_jump": 2 * REPEAT, "clock": REPEAT, "version": REPEAT, "mac": 3 * REPEAT}
    more = {"replay": REPEAT, "stream": 10 * REPEAT, "op_mac": REPEAT, "op_version": REPEAT}
    assert attack["engaged_seen"] and attack["sent"] == {**want, **more}
    # the console queues operator commands (none is overwritten): each forged one is counted,
    # by its reason, and none was applied
    c_link = json.loads((tmp_path / "console.json").read_text())["link"]
    assert c_link["operator_commands"] == []
    assert c_link["rejected"].get("mac") == REPEAT, c_link["rejected"]
    assert c_link["rejected"].get("version") == REPEAT, c_link["rejected"]

    info = json.loads((tmp_path / "slave.json").read_text())
    link, station = info["link"], info["station"]
    assert info["stopped_by"] == "duration"
    # each forged sample was rejected by its reason or overwritten in the latest-value mailbox by
    # the next real sample before a tick took it; nothing else was rejected. The t_send = 1e9
    # sample and the wrongly tagged ones have seq = the last real seq the forger saw + 5: if the
    # forger lagged the slave by more than that, the seq check rejects them first (out_of_order
    # or duplicate).
    got = dict(link["rejected"])
    late = sum(got.pop(r, 0) for r in ("out_of_order", "duplicate"))
    assert (
        got.pop("peer_epoch", 0) <= HANDSHAKE_MAX
    )  # the console's first, before it knew the slave
    # the replays of this run, and the samples with seq = last + 5 (the t_send = 1e9 ones and the
    # three with a wrong tag) when the forger lagged: the slave's receive callback checks the seq
    # before the tag (a compare is cheaper than an HMAC), so those are out_of_order, not mac
    assert late <= 5 * REPEAT
    # (a forged sample put between two real ones is often overwritten before a tick takes it, the
    # more so on a loaded machine: a reason may go uncounted here; tests/runtime/test_loop.py
    # counts every reason deterministically)
    assert set(got) <= set(want), link["rejected"]
    for reason, n in want.items():
        n += 10 * REPEAT if reason == "mac" else 0  # the stream without the key: all mac
        assert got.get(reason, 0) <= n + (late if reason == "clock" else 0), (reason, got)
    # the key-less stream was taken too and failed the tag check (how many of its samples a tick
    # took before a real one overwrote them depends on the machine's load: at least one)
    assert got["mac"] >= 1
    assert link["streams_adopted"] == 0  # no forged stream ever replaced the real one
    assert station["link_losses"] == 0

    states = SL.get(np.load(tmp_path / "slave.npy"), "state")[:, 0]
    engaged = np.flatnonzero(states == 2)
    assert engaged.size, "the slave never engaged"
    after = states[engaged[0] :]
    paused = float(np.mean(after == 3))
    cfg = SafetyConfig(link_timeout_s=TIMEOUT_S)
    assert cfg.link_confirm * info["dt"] < TIMEOUT_S  # the premise of the bound above
    assert paused <= PAUSED_MAX, (paused, station)
    assert station["final_state"] == "ENGAGED"
    print(
        f"\nforged {attack['sent']}; slave rejected {link['rejected']}, accepted "
        f"{link['messages_accepted']}, PAUSED {100 * paused:.2f} % after engaging"
    )
