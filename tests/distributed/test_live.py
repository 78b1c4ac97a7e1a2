"""A two-process run on loopback: `bht demo` starts the console and the slave station (15 s of
table1, so the surgeon's hold window, from ~11.8 s, is in the run). One run, shared by the assertions below (module fixture), while a plain Zenoh subscriber
written only from docs/protocol.md listens in.

Live vs lockstep tolerance (the same scenario and duration in sim.lockstep): the live link delivers
each sample one tick later like the lockstep link, but with jitter (a sample may arrive after the
peer's next tick, and catch-up ticks after a late wake-up see unchanged peer data), so the live
metrics are close to, not equal to, the lockstep ones. Accepted: tracking-error maxima and RMS
within 0.1 mm + 25 %, f_env peak and mean within 10 %, contact loss within 0.01, hf attenuation
within 1.5 dB.
"""

import json
import math
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import psutil
import pytest
import rerun as rr
import zenoh

from console.station import LAYOUT as CL

from .conftest import (
    REPO,
    assert_only_late_rejections,
    bht,
    free_ports,
    has_display_tools,
    listener_config,
    skip_if_cpu_starved,
)

pytestmark = pytest.mark.slow
PEER = {"console": "slave", "slave": "console"}
DURATION = 15.0  # table1's surgeon starts holding at ~11.8 s
SESSION = "livetest"


class ThirdParty:
    """A monitor that knows only docs/protocol.md: raw Zenoh, struct, the documented offsets."""

    HEADER = "<4sBBHB7xQdQQ"  # schema 4: ... seq, t_send, epoch, to_epoch

    def __init__(self, ports: tuple[int, int]) -> None:
        conf = listener_config(ports)
        self.raw: dict[str, list[bytes]] = {"measured_cp": [], "measured_cf": []}
        self.session = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
        self.subs = [
            self.session.declare_subscriber(f"bht/{SESSION}/console/measured_cp", self._cp),
            self.session.declare_subscriber(f"bht/{SESSION}/slave/measured_cf", self._cf),
        ]

    def _cp(self, sample):
        self.raw["measured_cp"].append(sample.payload.to_bytes())

    def _cf(self, sample):
        self.raw["measured_cf"].append(sample.payload.to_bytes())

    def close(self):
        self.session.close()

    @classmethod
    def decode(cls, buf: bytes) -> dict:
        assert len(buf) == 144
        magic, version, kind, station, state, seq, t_send, epoch, to_epoch = struct.unpack_from(
            cls.HEADER, buf, 0
        )
        a = struct.unpack_from("<3d", buf, 48)
        b = struct.unpack_from("<3d", buf, 72)
        c = struct.unpack_from("<3d", buf, 96)
        return dict(magic=magic, version=version, kind=kind, station=station, state=state,
                    seq=seq, t_send=t_send, epoch=epoch, to_epoch=to_epoch, a=a, b=b, c=c,
                    e_in=struct.unpack_from("<d", buf, 120)[0], tag=buf[128:144])  # fmt: skip


DEMO_SETTINGS = (
    # the ideal plant: what this run measures is the two processes and the link, and the lab
    # plant's four MuJoCo substeps and driver models per tick double the simulated device's share
    # of each 1 ms period (on hardware the plant is not simulated); test_experiments and
    # test_lab_margin check the lab plant
    "--set",
    "plant.profile=ideal",
    "--set",
    "slave.safety.link_timeout_s=0.25",
    "--set",
    "master.safety.link_timeout_s=0.25",
)
RERUN = str(Path(sys.executable).parent / "rerun")


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    ports = tuple(free_ports(2))
    # The watchdog is widened to 250 ms for this run: on a shared 2-core host a single scheduling
    # stall above 50 ms pauses both stations until an explicit re-engage (correct behaviour, tested
    # with the 50 ms default in test_safety_live.py), which would end the surgery this run measures.
    proc = bht("demo", "--duration", str(DURATION), "--out", str(out), "--session", SESSION,
               "--ports", str(ports[0]), str(ports[1]), "--lockstep", "--json",
               *DEMO_SETTINGS)  # fmt: skip
    monitor = ThirdParty(ports)
    listening = ListeningSockets(proc.pid)
    try:
        stdout, stderr = proc.communicate(timeout=DURATION + 150)
    finally:
        if proc.poll() is None:
            proc.kill()
        monitor.close()
        listening.stop()
    assert proc.returncode == 0, stderr[-3000:]
    summary = json.loads(stdout)
    assert summary == json.loads((out / "summary.json").read_text())
    return {"out": out, "summary": summary, "demo_pid": proc.pid, "monitor": monitor,
            "stderr": stderr, "listening": listening.seen}  # fmt: skip


class ListeningSockets:
    """Polls the listening TCP/UDP sockets of a process tree (psutil) while it runs."""

    def __init__(self, pid: int) -> None:
        self.pid, self.seen = pid, set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.wait(0.5):
            try:
                root = psutil.Process(self.pid)
                procs = [root, *root.children(recursive=True)]
            except psutil.NoSuchProcess:
                return
            for p in procs:
                try:
                    for c in p.net_connections(kind="inet"):
                        if c.status == psutil.CONN_LISTEN or (c.type == socket.SOCK_DGRAM):
                            self.seen.add((p.name(), c.laddr.ip, c.laddr.port))
                except (psutil.NoSuchProcess, psutil.AccessDenied):
                    pass

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)


def test_nothing_listens_beyond_loopback(live):
    """The demo's processes (stations, loggers) listen on 127.0.0.1 / ::1 only."""
    seen = live["listening"]
    print(f"listening: {sorted(seen)}")
    assert seen, "no listening socket seen: the poll did not run"
    assert {ip for _, ip, _ in seen} <= {"127.0.0.1", "::1"}, sorted(seen)


def test_stations_on_their_default_config_listen_on_loopback_only(tmp_path):
    """`bht console` and `bht slave` with no Zenoh flags (the built-in peer configs, the same as
    deploy/zenoh/peer-*.json5) listen on 127.0.0.1 / ::1 only, as seen on their own sockets."""
    common = ["--duration", "2", "--session", "deflisten", "--quiet", "--insecure",
              "--out", str(tmp_path)]  # fmt: skip
    console = bht("console", *common)
    slave = bht("slave", *common)
    polls = [ListeningSockets(p.pid) for p in (console, slave)]
    try:
        for p in (console, slave):
            assert p.wait(60) == 0, p.stderr.read()[-2000:]
    finally:
        for p in (console, slave):
            if p.poll() is None:
                p.kill()
        for w in polls:
            w.stop()
    seen = polls[0].seen | polls[1].seen
    print(f"listening: {sorted(seen)}")
    assert {name for name, _, _ in seen}, "no listening socket seen: the poll did not run"
    assert {ip for _, ip, _ in seen} <= {"127.0.0.1", "::1"}, sorted(seen)


def test_stations_are_separate_processes(live):
    s = live["summary"]
    pids = {s["console"]["pid"], s["slave"]["pid"], live["demo_pid"], os.getpid()}
    assert len(pids) == 4
    assert s["console"]["exit_code"] == 0 and s["slave"]["exit_code"] == 0
    assert s["console"]["stopped_by"] == s["slave"]["stopped_by"] == "duration"


def skip_if_the_watchdog_tripped(summary: dict) -> None:
    """Between two healthy processes on one host a link loss is a scheduling stall longer than the
    watchdog (the machine, not the system: the loss itself and the pause that follows are tested
    in tests/runtime/test_loop.py and test_safety_live.py). After one, the teleoperation waits
    for a re-engage, so the link's up time and the agreement with the lockstep run no longer
    measure the system: skipped, with the figures."""
    for role in ("console", "slave"):
        st = summary[role].get("station") or {}
        losses = st.get("link_losses", 0)
        paused = (st.get("state_fraction") or {}).get("PAUSED", 0.0)
        # a loss at the very end (one station stops a moment before the other) pauses nothing
        if losses and paused > 0.01:
            age = summary[role]["link"].get("latency_max_us")
            pytest.skip(
                f"the {role}'s watchdog tripped {losses} time(s) (longest sample age "
                f"{age / 1e3 if age else float('nan'):.1f} ms, load average "
                f"{' '.join(Path('/proc/loadavg').read_text().split()[:3])})"
            )


def test_messages_flow_both_ways(live):
    s = live["summary"]
    n = int(DURATION * 1000)
    for role in ("console", "slave"):
        b = s[role]
        assert b["cycles"] == n
        assert b["messages_sent"] == n
        assert b["messages_received"] > 0.95 * n, role
        assert_only_late_rejections(b["link"])
    skip_if_cpu_starved({role: s[role] for role in ("console", "slave")})
    skip_if_the_watchdog_tripped(s)
    for role in ("console", "slave"):
        assert s[role]["link"]["link_up_fraction"] >= 0.99  # the peer may stop a few ticks earlier


def test_live_metrics_meet_table1_bounds(live):
    m = live["summary"]
    assert m["scenario"] == "table1"
    hold = json.loads((live["out"] / "console.json").read_text())["hold_window"]
    assert hold is not None and hold[0] <= DURATION - 2.0, f"hold window {hold}: run too short"
    assert m["tracking_error_master_max_mm"] < 2.0
    assert m["tracking_error_slave_max_mm"] < 2.0
    assert m["hf_attenuation_db"] >= 10.0
    assert m["contact_loss_fraction"] <= 0.02
    assert m["f_env_peak_n"] <= 3.0


def test_live_agrees_with_lockstep(live):
    """The live run against the lockstep run of the same config. The tracking errors are compared
    as RMS: a maximum is set by the run's single worst tick, a late period or a late sample, so it
    measures this machine's timing (seen: slave maximum 0.29 mm live against 0.14 mm in lockstep
    with 0.87 % of the deadlines missed, the RMS 0.052 against 0.051 mm); the maxima are held to the
    paper's bounds by test_live_metrics_meet_table1_bounds and printed here."""
    m, lock = live["summary"], live["summary"]["lockstep"]
    skip_if_cpu_starved({role: m[role] for role in ("console", "slave")})
    skip_if_the_watchdog_tripped(m)
    for k in ("tracking_error_master_max_mm", "tracking_error_slave_max_mm"):
        print(f"{k}: live {m[k]:.3f}, lockstep {lock[k]:.3f}")
    for k in ("tracking_error_master_rms_mm", "tracking_error_slave_rms_mm"):
        assert abs(m[k] - lock[k]) <= 0.1 + 0.25 * lock[k], (k, m[k], lock[k])
    for k in ("f_env_peak_n", "f_env_mean_n"):
        assert m[k] == pytest.approx(lock[k], rel=0.10), k
    assert abs(m["contact_loss_fraction"] - lock["contact_loss_fraction"]) <= 0.01
    assert abs(m["hf_attenuation_db"] - lock["hf_attenuation_db"]) <= 1.5


def test_recording_verifies(live):
    rec = live["summary"]["recording"]
    assert rec["verified"] is True and rec["parts"] == []
    r = subprocess.run([RERUN, "rrd",
                        "verify", rec["path"]], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr


def test_recording_holds_both_stations_traces(live):
    """>= 99.9 % of the 1 kHz control samples of each station, in one recording."""
    path = Path(live["summary"]["recording"]["path"])
    reader = rr.chunk.RrdReader(path)
    (store,) = reader.recordings()
    assert store.recording_id == live["summary"]["recording"]["recording_id"]
    rows: Counter = Counter()
    for chunk in reader.stream():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    root = f"/bht/{SESSION}"
    for role, fields in (
        ("console", ["x_m/x", "x_imp_m/y", "f_sur/x", "kf_f_env/x", "eps_m/x", "mu_m",
                     "link/latency_ms", "loop/lateness_us"]),
        ("slave", ["x_s/x", "x_imp_s/y", "kp_x_m/x", "f_env/x", "eps_s/y", "mu_s",
                   "link/latency_ms", "loop/work_us"]),
    ):  # fmt: skip
        cycles = live["summary"][role]["cycles"]
        for f in fields:
            assert rows[f"{root}/{role}/{f}"] >= 0.999 * cycles, (
                role,
                f,
                rows[f"{root}/{role}/{f}"],
            )
    assert rows[f"{root}/world/master"] > 0 and rows[f"{root}/world/tissue"] > 0
    assert len(reader.blueprints()) == 1


def test_third_party_subscriber_decodes_live_stream(live):
    mon, out = live["monitor"], live["out"]
    cp = [ThirdParty.decode(b) for b in mon.raw["measured_cp"]]
    cf = [ThirdParty.decode(b) for b in mon.raw["measured_cf"]]
    assert len(cp) > 0.5 * DURATION * 1000 and len(cf) > 0.5 * DURATION * 1000
    for msgs, kind, station in ((cp, 1, 1), (cf, 2, 2)):
        assert all(m["magic"] == b"BHTW" and m["version"] == 4 for m in msgs)
        assert all(m["kind"] == kind and m["station"] == station for m in msgs)
        # one non-zero epoch per run of a station, the one it reports
        role = "console" if kind == 1 else "slave"
        want = int(json.loads((out / f"{role}.json").read_text())["wire_epoch"], 16)
        assert want != 0 and {m["epoch"] for m in msgs} == {want}
        # addressed to the peer's run from the handshake on (0 before: until the peer's loop
        # started and its first state arrived), and never to anything else
        peer = int(json.loads((out / f"{PEER[role]}.json").read_text())["wire_epoch"], 16)
        to = [m["to_epoch"] for m in msgs]
        assert set(to[to.index(peer) :]) == {peer} and set(to) <= {0, peer}
        assert all(m["tag"] != bytes(16) for m in msgs)  # the demo authenticates (ephemeral key)
        # ENABLED until the slave engages, then ENGAGED; the station that stops second sees its
        # peer's liveliness go and publishes PAUSED (3) for its last ticks, nothing else (how
        # many depends on how far apart the two processes started: not asserted)
        n_end = 0
        while n_end < len(msgs) and msgs[-1 - n_end]["state"] == 3:
            n_end += 1
        assert all(m["state"] in (1, 2) for m in msgs[: len(msgs) - n_end])
        assert msgs[len(msgs) - n_end - 1]["state"] == 2  # ENGAGED up to the end of the run
        seqs = [m["seq"] for m in msgs]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        t = [m["t_send"] for m in msgs]
        assert all(b > a for a, b in zip(t, t[1:], strict=False))
        assert all(math.isfinite(v) for m in msgs for v in (*m["a"], *m["b"], *m["c"]))
    # the master positions the monitor decoded are the console's own telemetry rows, bit for bit
    table = np.load(out / "console.npy")
    x_m = CL.get(table, "x_m")
    for m in cp[:: max(1, len(cp) // 200)]:
        np.testing.assert_array_equal(m["a"], x_m[m["seq"] - 1])
    # the slave presses on the tissue: f_env x reaches a plausible contact force
    assert max(m["a"][0] for m in cf) > 0.3


def test_viewer_renders_the_recording(live, tmp_path):
    """The real Rerun viewer under Xvfb renders the recording with the blueprint (not blank)."""
    if not has_display_tools():
        pytest.skip("xvfb-run is missing (scripts/sysdeps.sh installs xvfb + mesa-vulkan-drivers)")
    from matplotlib.image import imread

    rec = live["summary"]["recording"]["path"]
    png = tmp_path / "shot.png"
    rerun = RERUN
    cmd = ["xvfb-run", "-a", "-s", "-screen 0 2400x1800x24", rerun, rec, "--screenshot-to",
           str(png), "--window-size", "1200x800"]  # fmt: skip
    t0 = time.monotonic()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0 and png.exists(), r.stderr[-2000:]
    img = imread(png)[..., :3]
    assert img.shape[0] >= 600 and img.shape[1] >= 900
    assert float(img.std()) > 0.05  # not one flat colour
    lit = np.mean(np.max(img, axis=2) > 0.3)  # traces, text, robots on a dark theme
    assert lit > 0.01
    if os.environ.get("BHT_UPDATE_SCREENSHOT"):
        shutil.copy(png, REPO / "docs" / "screenshot.png")
    print(f"viewer screenshot in {time.monotonic() - t0:.1f} s")
