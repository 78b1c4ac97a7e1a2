"""runtime.rerun_sink: every pushed row reaches the file, overflow is counted, the ring is removed."""

import collections
import os
import subprocess
from pathlib import Path

import numpy as np
import rerun as rr

from bht.procs import rerun_exe
from runtime.rerun_sink import APP_ID, TelemetrySink, blueprint

FIELDS = [("t", 1), ("x_m", 3), ("mu_m", 1), ("link/latency_ms", 1)]


def rows_per_entity(path: Path) -> collections.Counter:
    counts: collections.Counter = collections.Counter()
    for chunk in rr.chunk.RrdReader(path).stream():
        if not chunk.is_static:
            counts[chunk.entity_path] += chunk.num_rows
    return counts


def test_the_ring_is_the_owners_only_and_the_logger_command_line_carries_no_spec(tmp_path: Path):
    """Other local users can neither read the telemetry ring nor learn the recording id (from
    /proc/PID/cmdline) to inject traces into the recording."""
    sink = TelemetrySink("s1", "console", FIELDS, recording_id="secret-rid-123",
                         save=tmp_path / "c.rrd")  # fmt: skip
    try:
        assert sink.wait_ready()
        assert sink.path.stat().st_mode & 0o777 == 0o600
        cmdline = Path(f"/proc/{sink.proc.pid}/cmdline").read_bytes().split(b"\0")
        assert not any(b"secret-rid-123" in a or str(sink.path).encode() in a for a in cmdline)
    finally:
        sink.close()


def test_every_row_reaches_the_recording(tmp_path: Path):
    out = tmp_path / "c.rrd"
    sink = TelemetrySink("s1", "console", FIELDS, recording_id="rid", save=out,
                         send_blueprint=True, scene=[("world/master", 2)], poll_s=0.02)  # fmt: skip
    assert sink.wait_ready()
    sink.set_epoch(10.0)
    n = 2500
    for k in range(n):
        scene = np.arange(6.0) if k % 100 == 0 else None
        sink.push(10.0 + k * 1e-3, np.array([k, 1.0, 2.0, 3.0, 0.5, 0.7]), scene)
    stats = sink.close()
    assert stats["rows_pushed"] == stats["rows_sent"] == n
    assert stats["rows_dropped"] == 0 and stats["scenes_sent"] == n // 100
    assert stats["logger_exit_code"] == 0
    assert not sink.path.exists()
    counts = rows_per_entity(out)
    for e in ("x_m/x", "x_m/y", "x_m/z", "mu_m", "link/latency_ms"):
        assert counts[f"/bht/s1/console/{e}"] == n, e
    assert counts["/bht/s1/world/master"] == n // 100
    reader = rr.chunk.RrdReader(out)
    assert reader.recordings()[0].application_id == APP_ID
    assert reader.recordings()[0].recording_id == "rid"
    assert len(reader.blueprints()) == 1
    assert (
        subprocess.run([rerun_exe(), "rrd", "verify", str(out)], capture_output=True).returncode
        == 0
    )


def test_overflow_is_counted_not_blocking(tmp_path: Path):
    sink = TelemetrySink("s1", "slave", FIELDS, recording_id="rid", save=tmp_path / "s.rrd",
                         capacity=64, poll_s=2.0)  # fmt: skip
    assert sink.wait_ready()
    sink.set_epoch(0.0)
    for k in range(1000):  # far faster than a 2 s poll: the ring wraps many times
        sink.push(1.0 + k * 1e-3, np.zeros(6))
    stats = sink.close()
    assert stats["rows_sent"] + stats["rows_dropped"] == 1000
    assert stats["rows_sent"] <= 2 * 64  # at most one ring's worth per drain (start, close)
    assert stats["rows_dropped"] >= 1000 - 2 * 64


def test_blueprint_names_the_panels():
    bp = blueprint("s1")
    assert bp is not None  # builds without a recording; its content is checked by the screenshot


def test_orphan_rings_are_removed(tmp_path: Path):
    from runtime.rerun_sink import _remove_orphan_rings

    dead = tmp_path / "bht-ring-999999999-console-abc"  # no such pid
    mine = tmp_path / f"bht-ring-{os.getpid()}-slave-def"
    dead.write_bytes(b"x")
    mine.write_bytes(b"x")
    _remove_orphan_rings(tmp_path)
    assert not dead.exists() and mine.exists()
