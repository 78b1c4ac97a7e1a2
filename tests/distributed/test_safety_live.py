"""Safety across real processes on loopback: a killed or hung console, clutch and re-engage over
the operator key, and a restarted console, as the slave station experiences them."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from bht.keys import write_key_file
from common.messages import OperatingState as S
from slave_station.station import LAYOUT as SL

from .conftest import HANDSHAKE_MAX, bht, free_ports, listener_config
from .test_signals import Lines

pytestmark = pytest.mark.slow
BHT = str(Path(sys.executable).parent / "bht")
# A 150 ms watchdog: on a shared 2-core host a scheduling stall above 50 ms can pause the pair
# before the scripted action. The tests assert what follows from the configuration (never
# ENGAGED on a sample older than the watchdog; held until an explicit re-engage), not how many
# milliseconds this machine took: those figures are printed.
LINK_TIMEOUT_S = 0.15
WATCHDOG = (
    "--set",
    f"slave.safety.link_timeout_s={LINK_TIMEOUT_S}",
    "--set",
    f"master.safety.link_timeout_s={LINK_TIMEOUT_S}",
)


def _key(tmp: Path) -> Path:
    """The session key of the pair (and of a restarted console): authenticated stations, so a
    replay of the first console's samples carries valid tags and only its epoch gives it away."""
    path = tmp / "session.key"
    return path if path.exists() else write_key_file(path)


def _console(tmp, session, pc, reaper, tag="console"):
    p = bht(
        "console",
        "--duration",
        "60",
        "--session",
        session,
        "--out",
        str(tmp / tag),
        "--zenoh-listen",
        f"tcp/127.0.0.1:{pc}",
        "--key-file",
        str(_key(tmp)),
        *WATCHDOG,
    )
    reaper.append(psutil.Process(p.pid))
    return p, Lines(p)


def _slave(tmp, session, pc, ps, reaper):
    p = bht(
        "slave",
        "--duration",
        "60",
        "--session",
        session,
        "--out",
        str(tmp / "slave"),
        "--zenoh-listen",
        f"tcp/127.0.0.1:{ps}",
        "--zenoh-connect",
        f"tcp/127.0.0.1:{pc}",
        "--wait-peer",
        "120",
        "--key-file",
        str(_key(tmp)),
        *WATCHDOG,
    )
    reaper.append(psutil.Process(p.pid))
    return p, Lines(p)


def _operator(session, station, cmd, port, key):
    argv = [BHT, "operator", station, cmd, "--session", session]
    # --wait: how long it may take the new process's session to see the station's operating
    # state, this machine's speed (the default 5 s was not enough with a CPU hog on a slowed
    # host), not what is tested: each command's effect is read from the slave's table
    argv += ["--connect", f"tcp/127.0.0.1:{port}", "--key-file", str(key), "--wait", "40"]
    r = subprocess.run(
        argv,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    return time.monotonic()


def _stop(proc, lines):
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
    return lines


def _slave_table(tmp):
    return np.load(tmp / "slave" / "slave.npy")


def _never_engaged_on_a_stale_sample(tab) -> None:
    """The watchdog's invariant, tick by tick: ENGAGED only with a master sample at most
    link_timeout_s old."""
    state, age = SL.get(tab, "state")[:, 0], SL.get(tab, "master_age")[:, 0]
    engaged = state == S.ENGAGED
    assert np.all(age[engaged] <= LINK_TIMEOUT_S), np.nanmax(age[engaged])


def _started(lines, role):
    assert lines.wait_for("running", 120), f"{role} never started: {''.join(lines.lines)}"


def test_killed_console_is_seen_by_liveliness_and_the_slave_holds_then_retracts(tmp_path, reaper):
    pc, ps = free_ports(2)
    console, cl = _console(tmp_path, "kill", pc, reaper)
    slave, sl = _slave(tmp_path, "kill", pc, ps, reaper)
    _started(cl, "console"), _started(sl, "slave")
    time.sleep(3.0)
    t_kill = time.monotonic()
    console.kill()  # SIGKILL: no goodbye, only the liveliness token disappears
    console.wait(10)
    time.sleep(2.5)
    _stop(slave, sl)
    tab = _slave_table(tmp_path)
    t, state = SL.get(tab, "t")[:, 0], SL.get(tab, "state")[:, 0]
    assert np.any((t < t_kill) & (state == S.ENGAGED)), "never engaged before the kill"
    i = int(np.argmax((t >= t_kill) & (state == S.PAUSED)))
    assert state[i] == S.PAUSED and np.all(state[i:] == S.PAUSED)  # held: no re-engage alone
    _never_engaged_on_a_stale_sample(tab)
    info = json.loads((tmp_path / "slave" / "slave.json").read_text())
    print(f"SIGKILL detection {1e3 * (t[i] - t_kill):.1f} ms")
    assert info["link"]["peer_losses"] >= 1  # the liveliness token's loss was seen
    # then the held reference retracts (after retract_after_s = 1 s)
    target = SL.get(tab, "kp_x_m")[:, 0]
    assert target[-1] < target[i] - 1e-3


def test_hung_console_trips_the_watchdog_and_waking_up_does_not_reengage(tmp_path, reaper):
    pc, ps = free_ports(2)
    console, cl = _console(tmp_path, "hang", pc, reaper)
    slave, sl = _slave(tmp_path, "hang", pc, ps, reaper)
    _started(cl, "console"), _started(sl, "slave")
    time.sleep(3.0)
    t_stop = time.monotonic()
    console.send_signal(signal.SIGSTOP)
    time.sleep(2.0)
    console.send_signal(signal.SIGCONT)
    time.sleep(0.5)
    _stop(slave, sl), _stop(console, cl)
    tab = _slave_table(tmp_path)
    t, state = SL.get(tab, "t")[:, 0], SL.get(tab, "state")[:, 0]
    assert np.any((t < t_stop) & (state == S.ENGAGED)), "never engaged before the stop"
    after = t >= t_stop
    assert np.any(after & (state == S.PAUSED)), "the hang was not detected"
    i = int(np.argmax(after & (state == S.PAUSED)))
    print(f"SIGSTOP detection {1e3 * (t[i] - t_stop):.1f} ms")
    _never_engaged_on_a_stale_sample(tab)
    # the console woke up still ENGAGED, but the slave waits for an explicit re-engage
    assert np.all(state[i:] == S.PAUSED)


class Recorder:
    """A plain Zenoh peer in this process that records the console's samples and can put them
    again later (a replay of the previous run)."""

    def __init__(self, session: str, ports) -> None:
        import zenoh

        conf = listener_config(ports)
        self.key = f"bht/{session}/console/measured_cp"
        self.got: list[bytes] = []
        self.z = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
        self.sub = self.z.declare_subscriber(
            self.key, lambda s: self.got.append(s.payload.to_bytes())
        )

    def stop_recording(self) -> list[bytes]:
        self.sub.undeclare()
        return list(self.got)

    def replay(self, msgs: list[bytes], rate_hz: float = 1000.0) -> None:
        pub = self.z.declare_publisher(self.key, express=True)
        for m in msgs:
            pub.put(m)
            time.sleep(1.0 / rate_hz)

    def close(self) -> None:
        self.z.close()


def test_clutch_and_reengage_over_the_operator_key_and_console_restart(tmp_path, reaper):
    pc, ps = free_ports(2)
    console, cl = _console(tmp_path, "clutch", pc, reaper)
    slave, sl = _slave(tmp_path, "clutch", pc, ps, reaper)
    _started(cl, "console"), _started(sl, "slave")
    rec = Recorder("clutch", (pc, ps))
    try:
        _clutch_restart_and_replay(tmp_path, reaper, pc, console, cl, slave, sl, rec)
    finally:
        rec.close()


def _clutch_restart_and_replay(tmp_path, reaper, pc, console, cl, slave, sl, rec):
    time.sleep(2.0)
    t_clutch = _operator("clutch", "console", "clutch", pc, _key(tmp_path))
    time.sleep(1.5)
    t_engage_sent = time.monotonic()
    t_engage = _operator("clutch", "console", "engage", pc, _key(tmp_path))
    time.sleep(1.5)
    t_kill = time.monotonic()
    # a console restart: kill it and start a new one on the same session and port
    old = rec.stop_recording()[-500:]  # the last 0.5 s of the first console's run
    console.kill()
    console.wait(10)
    t_restart = time.monotonic()
    console2, cl2 = _console(tmp_path, "clutch", pc, reaper, tag="console2")
    _started(cl2, "console2")
    time.sleep(1.0)
    rec.replay(old)  # the previous run's samples, byte for byte, while the slave holds
    time.sleep(0.5)
    t_before_reengage = time.monotonic()
    _operator("clutch", "console", "clutch", pc, _key(tmp_path))
    time.sleep(0.5)
    t_reengage = _operator("clutch", "console", "engage", pc, _key(tmp_path))
    time.sleep(1.5)
    _stop(slave, sl), _stop(console2, cl2)
    tab = _slave_table(tmp_path)
    t, state = SL.get(tab, "t")[:, 0], SL.get(tab, "state")[:, 0]
    target = SL.get(tab, "kp_x_m")
    # each command acts before the next one is sent (the operator returns once it has sent)
    assert np.any((t > t_clutch) & (t < t_engage_sent) & (state == S.PAUSED))
    assert np.any((t > t_engage) & (t < t_kill) & (state == S.ENGAGED))
    # after the restart the new console is ENGAGED, yet the slave holds until the surgeon
    # re-engages explicitly (clutch + engage), and nothing moves while it waits
    paused = int(np.argmax((t > t_kill) & (state == S.PAUSED)))  # the old console's loss seen
    waiting = (t >= t[paused]) & (t < t_before_reengage)
    assert state[paused] == S.PAUSED and np.any(t[waiting] > t_restart)
    assert np.all(state[waiting] == S.PAUSED)
    assert np.any((t > t_reengage) & (state == S.ENGAGED))
    step = np.abs(np.diff(target, axis=0)).max(axis=1)
    print(f"largest reference step {1e6 * step.max():.0f} um")
    assert step.max() < 1e-3  # never a reference step above 1 mm
    # the new console's epoch was taken (after link_confirm samples); the replayed samples of
    # the first run (same session key, valid tags) were rejected as replays, and no stream but the new console's was adopted
    link = json.loads((tmp_path / "slave" / "slave.json").read_text())["link"]
    second = json.loads((tmp_path / "console2" / "console.json").read_text())["wire_epoch"]
    first = {int.from_bytes(m[32:40], "little") for m in old}
    assert len(old) == 500 and first != {int(second, 16)} and len(first) == 1
    assert all(m[112:] != bytes(16) for m in old)  # the replayed samples carry their valid tags
    print(f"slave after the restart and replay: {link['rejected']}, adopted "
          f"{link['streams_adopted']}")  # fmt: skip
    assert link["streams_adopted"] == 1
    assert 1 <= link["rejected"]["replay"] <= len(old)
    assert link["rejected"].get("new_epoch", 0) <= 2  # link_confirm - 1
    # (and at each console's start what it sent before it knew the slave's run: Binding)
    assert set(link["rejected"]) <= {"replay", "new_epoch", "peer_epoch"}, link["rejected"]
    assert link["rejected"].get("peer_epoch", 0) <= 2 * HANDSHAKE_MAX
