"""The attacks of issue 27 against live stations (tests/security/attacker.py, one process each):
floods before the tag check, replays of an earlier run made with the same session.key, a key
holder's seq-jump burst, a flood of the operator key during real presses, 60 KB operator
payloads, and the heart-rate message through the secure router.

Each runs the real `bht console` and `bht slave` as processes, peer to peer on loopback (the
attacker a peer of both, as any process of the host can be), or behind the secure router. The
link watchdog is widened to 250 ms as in tests/distributed/test_live.py (on a shared 2-core host a
scheduling stall above 50 ms pauses both stations, with or without an attack); what is asserted
is what the stations took and what they did, from their own summaries and telemetry, never a
timing of this machine. The figures each attack reached are printed (`pytest -s`) for the note.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from bht import certs
from bht.keys import read_key_file, write_key_file, write_operator_key_file
from console.station import LAYOUT as CL
from slave_station.station import LAYOUT as SL

from .conftest import PY, finish, free_port, wait_listening

pytestmark = [pytest.mark.slow, pytest.mark.live]
ATTACKER = "tests/security/attacker.py"
TIMEOUT_S = 0.25
PAUSED_MAX = 0.01
ENGAGED, PAUSED = 2, 3


class Pair:
    """A console and a slave process on free loopback ports, their results in `out`."""

    def __init__(self, procs, out: Path, session: str, key: Path, console_s: float,
                 slave_s: float | None, extra: tuple[str, ...] = ()) -> None:  # fmt: skip
        self.procs, self.out, self.session = procs, out, session
        pc, ps = str(free_port()), str(free_port())
        self.ports = (pc if console_s else "-", ps if slave_s else "-")
        common = ["--session", session, "--out", str(out), "--wait-peer", "60", "--quiet",
                  "--key-file", str(key), "--set", f"slave.safety.link_timeout_s={TIMEOUT_S}",
                  "--set", f"master.safety.link_timeout_s={TIMEOUT_S}", *extra]  # fmt: skip
        self.console = None
        if console_s:
            self.console = procs.start([PY, "-m", "bht.cli", "console", *common, "--duration",
                                        str(console_s), "--zenoh-listen",
                                        f"tcp/127.0.0.1:{pc}"])  # fmt: skip
        self.slave = None
        if slave_s:
            connect = ["--zenoh-connect", f"tcp/127.0.0.1:{pc}"] if console_s else []
            self.slave = procs.start([PY, "-m", "bht.cli", "slave", *common, "--duration",
                                      str(slave_s), "--zenoh-listen", f"tcp/127.0.0.1:{ps}",
                                      *connect])  # fmt: skip
        if console_s:
            wait_listening(int(pc), 60)
        if slave_s:
            wait_listening(int(ps), 60)

    def attack(self, *args: str, timeout: float = 120.0) -> dict:
        """Run one attacker action to its end; its JSON line."""
        r = subprocess.run([PY, ATTACKER, args[0], *self.ports, self.session, *args[1:]],
                           capture_output=True, text=True, timeout=timeout,
                           stdin=subprocess.DEVNULL)  # fmt: skip
        lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
        assert lines, f"attacker {args} printed nothing (rc {r.returncode}): {r.stderr[-1500:]}"
        return json.loads(lines[-1])

    def start_attack(self, *args: str) -> subprocess.Popen:
        return self.procs.start([PY, ATTACKER, args[0], *self.ports, self.session, *args[1:]])

    def finish(self, timeout: float = 120.0) -> dict:
        """Wait for the stations; {role: (summary, telemetry)}."""
        got = {}
        for role, p in (("console", self.console), ("slave", self.slave)):
            if p is None:
                continue
            _, err = p.communicate(timeout=timeout)
            assert p.returncode == 0, f"{role}: {err[-2000:]}"
            got[role] = (json.loads((self.out / f"{role}.json").read_text()),
                         np.load(self.out / f"{role}.npy"))  # fmt: skip
        return got


def _result(p: subprocess.Popen) -> dict:
    return finish(p, timeout=120.0)


def _paused_after_engaging(table: np.ndarray, layout, link: np.ndarray | None = None) -> float:
    """The share of ticks PAUSED from the first ENGAGED one on; with the station's link table,
    of those while the peer's liveliness token was up (the station that stops second pauses when
    its peer ends: that is the end of the run, not the attack)."""
    states = layout.get(table, "state")[:, 0]
    if link is not None:
        states = states[link[:, 1] == 1.0]
    engaged = np.flatnonzero(states == ENGAGED)
    assert engaged.size, "never engaged"
    return float(np.mean(states[engaged[0] :] == PAUSED))


def _runs(states: np.ndarray) -> list[int]:
    """The operating states of a run, consecutive repeats collapsed."""
    keep = np.concatenate([[True], np.diff(states) != 0])
    return [int(s) for s in states[keep]]


@pytest.fixture
def key(tmp_path) -> Path:
    return write_key_file(tmp_path / "session.key")


def test_a_keyless_flood_on_the_slaves_input_neither_pauses_it_nor_displaces_the_console(
    procs, tmp_path, key
):
    """Issue 27, 2: a constant 144-byte payload addressed to the slave's run (so each one costs it
    an HMAC), put as fast as one process can for 4 s, then this run's authentic console samples
    re-put in a loop for 3 s: refused on receipt (mac; duplicate, out_of_order), and the slave
    stays ENGAGED on the real console (PAUSED was 90.5 % and 77 % before)."""
    pair = Pair(procs, tmp_path, "flood1", key, 20.0, 18.0)
    junk = pair.attack("flood", "4", "junk")
    copies = pair.attack("flood", "3", "copies")
    got = pair.finish()
    assert junk["engaged_seen"] and copies["engaged_seen"]
    s_info, s_tab = got["slave"]
    link, station = s_info["link"], s_info["station"]
    paused = _paused_after_engaging(s_tab, SL)
    print(f"\nkey-less flood: junk {junk['sent']} at {junk['rate_hz']:.0f} Hz, copies "
          f"{copies['sent']} at {copies['rate_hz']:.0f} Hz; slave rejected {link['rejected']}, "
          f"accepted {link['messages_accepted']}, PAUSED {100 * paused:.2f} % after engaging, "
          f"deadline misses {s_info['loop']['deadline_misses']}")  # fmt: skip
    assert paused <= PAUSED_MAX, (paused, station)
    assert station["link_losses"] == 0 and station["final_state"] == "ENGAGED"
    assert link["streams_adopted"] == 0
    # the flood arrived and was refused by reason (Zenoh may drop part of it on the way)
    assert link["rejected"].get("mac", 0) >= 1000
    copies_refused = link["rejected"].get("duplicate", 0) + link["rejected"].get("out_of_order", 0)
    assert copies_refused >= 1000
    c_link = np.load(tmp_path / "console_link.npy")
    assert _paused_after_engaging(got["console"][1], CL, c_link) <= PAUSED_MAX


def test_a_recording_of_an_earlier_run_never_drives_the_slave_nor_locks_out_the_console(
    procs, tmp_path, key
):
    """Issue 27, 1: an eavesdropper records a run (console samples and states, valid tags); with
    the same session.key, a key-less peer declares the console's liveliness token and replays it
    (a) to a slave with no console: the slave never engages (it did 87 % of the run before);
    (b) beside the real console, which stalls for 3 s (SIGSTOP) in the middle: the slave pauses
    on the stall, never takes the replay, and takes the real console back at once; `bht
    operator` (with operator.key) re-engages it and prints the acknowledgement."""
    rec = tmp_path / "run1.jsonl"
    first = Pair(procs, tmp_path / "run1", "replay1", key, 10.0, 8.0)
    recorded = first.attack("record", "8", str(rec))
    first.finish()
    assert recorded["recorded"] > 3000

    # (a) the slave alone, the replay posing as the console
    alone = Pair(procs, tmp_path / "alone", "replay1", key, 0.0, 8.0)
    replayer = alone.start_attack("replay", "14", str(rec))
    got = alone.finish()
    replayed = _result(replayer)
    s_info, s_tab = got["slave"]
    link = s_info["link"]
    print(
        f"\nreplay, no console: sent {replayed['sent']}; slave rejected {link['rejected']}, "
        f"accepted {link['messages_accepted']}, states {s_info['station']['state_fraction']}"
    )
    assert "ENGAGED" not in s_info["station"]["state_fraction"]
    assert link["messages_accepted"] == 0 and link["rejected"].get("peer_epoch", 0) >= 1000
    assert not (SL.get(s_tab, "state")[:, 0] == ENGAGED).any()

    # (b) beside the real console, through a 3 s stall of it
    op_key = write_operator_key_file(tmp_path / "operator.key", read_key_file(key))
    live = Pair(procs, tmp_path / "live", "replay1", key, 26.0, 24.0)
    replayer = live.start_attack("replay", "30", str(rec))
    assert live.attack("engaged")["engaged_seen"]
    time.sleep(2.0)
    live.console.send_signal(signal.SIGSTOP)
    time.sleep(3.0)
    live.console.send_signal(signal.SIGCONT)
    time.sleep(1.0)
    ops = []
    for word in ("clutch", "engage"):
        r = subprocess.run(
            [PY, "-m", "bht.cli", "operator", "console", word, "--session", "replay1",
             "--connect", f"tcp/127.0.0.1:{live.ports[0]}", "--key-file", str(op_key),
             "--wait", "20"],
            capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL,
        )  # fmt: skip
        ops.append(r)
        time.sleep(0.5)
    got = live.finish()
    _result(replayer)
    for word, r in zip(("clutch", "engage"), ops, strict=True):
        assert r.returncode == 0, r.stderr[-1500:]
        assert r.stdout.startswith(f"console applied '{word}' (station run "), r.stdout
    s_info, s_tab = got["slave"]
    c_info, _ = got["console"]
    link = s_info["link"]
    states = SL.get(s_tab, "state")[:, 0]
    episodes = _runs(states[np.flatnonzero(states == ENGAGED)[0] :])
    print(f"replay beside a stalled console: slave rejected {link['rejected']}, accepted "
          f"{link['messages_accepted']}, adopted {link['streams_adopted']}, reverted "
          f"{link['streams_reverted']}, states after engaging {episodes}")  # fmt: skip
    # engaged, paused by the stall (the replay did not keep it engaged), engaged again by the
    # operator's clutch and engage, and so to the end: the real console was never locked out
    assert episodes == [ENGAGED, PAUSED, ENGAGED], episodes
    assert s_info["station"]["final_state"] == "ENGAGED"
    assert link["peer_epoch"] == c_info["wire_epoch"]
    assert link["rejected"].get("peer_epoch", 0) >= 1000
    assert c_info["link"]["operator_commands"] == ["clutch", "engage"]


def test_a_key_holders_seq_jump_burst_never_locks_the_real_console_out(procs, tmp_path, key):
    """Issue 27, 5: a holder of the session key puts 57 tagged samples with the console's epoch
    and a seq 10^6 past its stream, back to back, five times: the live stream is never replaced
    (it locked the console out, PAUSED 71 %, before); the slave never loses the link."""
    pair = Pair(procs, tmp_path, "burst1", key, 16.0, 14.0)
    burst = pair.attack("burst", str(key), "57", "5")
    got = pair.finish()
    assert burst["engaged_seen"] and burst["sent"] == 285
    s_info, s_tab = got["slave"]
    link, station = s_info["link"], s_info["station"]
    paused = _paused_after_engaging(s_tab, SL)
    print(f"\nkey holder's burst: sent {burst['sent']}; slave rejected {link['rejected']}, "
          f"adopted {link['streams_adopted']}, reverted {link['streams_reverted']}, PAUSED "
          f"{100 * paused:.2f} % after engaging")  # fmt: skip
    assert link["rejected"].get("seq_jump", 0) >= 1
    # a burst adopted at all (only if the real stream had been silent for 25 ms) was undone
    assert link["streams_adopted"] == link["streams_reverted"]
    assert station["link_losses"] == 0 and station["final_state"] == "ENGAGED"
    assert paused <= PAUSED_MAX, (paused, station)


def test_forty_signed_presses_all_apply_under_a_keyless_flood_of_the_operator_key(
    procs, tmp_path, key
):
    """Issue 27, 3: a kind-4 clutch addressed to the console's run with a zero tag, put as fast as
    one process can, while the surgeon presses 40 times (clutch, engage, ...; each a new sender
    epoch, as `bht operator` sends them): all 40 are applied and acknowledged (17 of 40 were
    dropped before), and each flood message is refused on receipt (mac)."""
    op_key = write_operator_key_file(tmp_path / "operator.key", read_key_file(key))
    pair = Pair(procs, tmp_path, "press1", key, 34.0, 32.0)
    flood = pair.start_attack("flood", "16", "operator")
    presses = pair.attack("presses", str(op_key), "40")
    flooded = _result(flood)
    got = pair.finish()
    c_info, _ = got["console"]
    link = c_info["link"]
    print(f"\noperator flood: {flooded['sent']} at {flooded['rate_hz']:.0f} Hz; presses "
          f"acknowledged {presses['acked']} of 40; console took {len(link['operator_commands'])}"
          f", rejected {link['rejected']}")  # fmt: skip
    assert flooded["engaged_seen"] and presses["engaged_seen"]
    assert presses["acked"] == 40
    assert link["operator_commands"] == presses["words"]
    assert link["rejected"].get("mac", 0) >= 1000
    assert link["rejected"].get("overflow", 0) == 0


def test_60_kb_operator_payloads_are_refused_uncopied_and_the_stations_run_on(procs, tmp_path, key):
    """Issue 27, 3: 60 KB payloads on the console's operator key at 1 kHz for 6 s are each
    refused as `length` before they are copied out of Zenoh (they were decoded as ASCII before:
    2,985 deadline misses and both stations PAUSED ~75 %). The deadline misses are printed, not
    asserted; scripts/flood_cost.py gives the receive cost per payload."""
    pair = Pair(procs, tmp_path, "big1", key, 16.0, 14.0)
    big = pair.attack("flood", "6", "big")
    got = pair.finish()
    c_info, c_tab = got["console"]
    s_info, s_tab = got["slave"]
    print(
        f"\n60 KB flood: {big['sent']} at {big['rate_hz']:.0f} Hz; console rejected "
        f"{c_info['link']['rejected']}, deadline misses console "
        f"{c_info['loop']['deadline_misses']}, slave {s_info['loop']['deadline_misses']}"
    )
    assert big["engaged_seen"] and big["sent"] >= 3000
    assert c_info["link"]["rejected"].get("length", 0) >= 0.5 * big["sent"]
    assert c_info["link"]["operator_commands"] == []
    assert s_info["station"]["final_state"] == "ENGAGED"  # the slave stops first
    assert _paused_after_engaging(s_tab, SL) <= PAUSED_MAX
    c_link = np.load(tmp_path / "console_link.npy")
    assert _paused_after_engaging(c_tab, CL, c_link) <= PAUSED_MAX


def test_through_the_secure_router_the_console_gets_the_slaves_heart_rate(procs, tmp_path, pki,
                                                                          key):  # fmt: skip
    """Issue 27, 6: the router's access control lacked slave/heart_rate, so behind it the
    console never had the slave's estimate. Now the console's hr_est is finite once the slave's
    is, and equal to it (the same 250-tick message)."""
    session, port = "heart1", free_port()
    files = certs.write_zenoh_configs(tmp_path / "zenoh", pki["dir"], [f"127.0.0.1:{port}"],
                                      session=session)  # fmt: skip
    procs.start([PY, "-m", "bht.cli", "router", "--zenoh-config", str(files["router"])])
    wait_listening(port)
    common = ["--session", session, "--out", str(tmp_path), "--wait-peer", "60", "--quiet",
              "--key-file", str(key), "--set", f"slave.safety.link_timeout_s={TIMEOUT_S}",
              "--set", f"master.safety.link_timeout_s={TIMEOUT_S}"]  # fmt: skip
    console = procs.start([PY, "-m", "bht.cli", "console", *common, "--duration", "24",
                           "--zenoh-config", str(files["console"])])  # fmt: skip
    slave = procs.start([PY, "-m", "bht.cli", "slave", *common, "--duration", "22",
                         "--zenoh-config", str(files["slave"])])  # fmt: skip
    for p in (console, slave):
        _, err = p.communicate(timeout=150)
        assert p.returncode == 0, err[-2000:]
    c = CL.get(np.load(tmp_path / "console.npy"), "hr_est")[:, 0]
    s = SL.get(np.load(tmp_path / "slave.npy"), "hr_est")[:, 0]
    assert np.isfinite(s).any(), "the slave never had an estimate (too short a contact?)"
    assert np.isfinite(c).any(), "the console never received the slave's estimate"
    rejected = json.loads((tmp_path / "console.json").read_text())["link"]["rejected"]
    print(
        f"\nheart rate behind the router: slave {s[np.isfinite(s)][-1]:.1f} bpm, console "
        f"{c[np.isfinite(c)][-1]:.1f} bpm; console rejected {rejected}"
    )
    assert set(c[np.isfinite(c)]) <= set(s[np.isfinite(s)])  # the slave's own values, sent
    assert "heart" not in rejected
