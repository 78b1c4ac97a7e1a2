"""SIGINT / SIGTERM to either station or to `bht demo`: every process of the run exits,
outputs written, nothing left behind (checked on the process tree with psutil)."""

import json
import signal
import threading
import time
from pathlib import Path

import psutil
import pytest

from .conftest import alive, bht, descendants, free_ports, wait_gone

pytestmark = pytest.mark.slow


class Lines:
    """Collect a child's stderr lines in the background (so its pipe never fills)."""

    def __init__(self, proc) -> None:
        self.lines: list[str] = []
        self.thread = threading.Thread(target=self._read, args=(proc.stderr,), daemon=True)
        self.thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            self.lines.append(line)

    def wait_for(self, text: str, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(text in line for line in self.lines):
                return True
            time.sleep(0.05)
        return False


def _start_pair(tmp: Path, session: str, reaper):
    pc, ps = free_ports(2)
    common = ["--duration", "60", "--session", session, "--recording-id", session, "--out",
              str(tmp), "--insecure"]  # fmt: skip
    console = bht("console", *common, "--zenoh-listen", f"tcp/127.0.0.1:{pc}",
                  "--save", str(tmp / "console.rrd"))  # fmt: skip
    slave = bht("slave", *common, "--zenoh-listen", f"tcp/127.0.0.1:{ps}",
                "--zenoh-connect", f"tcp/127.0.0.1:{pc}", "--save", str(tmp / "slave.rrd"))  # fmt: skip
    reaper.extend(psutil.Process(p.pid) for p in (console, slave))
    logs = {"console": Lines(console), "slave": Lines(slave)}
    for role, lg in logs.items():
        assert lg.wait_for("running", 120), f"{role} never started: {''.join(lg.lines)}"
    return {"console": console, "slave": slave}, logs


@pytest.mark.parametrize(
    ("first", "sig_first", "sig_second"),
    [("console", signal.SIGTERM, signal.SIGINT), ("slave", signal.SIGINT, signal.SIGTERM)],
)
def test_signal_to_a_station(tmp_path, reaper, first, sig_first, sig_second):
    procs, logs = _start_pair(tmp_path, f"sig{first}", reaper)
    time.sleep(1.0)
    second = "slave" if first == "console" else "console"
    tree = {r: [psutil.Process(p.pid), *descendants(p.pid)] for r, p in procs.items()}
    assert all(len(t) == 2 for t in tree.values()), "each station runs one Rerun logger process"

    # the waits below guard against a hang; how fast a station stops is not asserted
    procs[first].send_signal(sig_first)
    assert procs[first].wait(60) == 128 + sig_first, "".join(logs[first].lines)
    assert wait_gone(tree[first], 10) == [], "the station left a process behind"
    info = json.loads((tmp_path / f"{first}.json").read_text())
    assert info["stopped_by"] == signal.Signals(sig_first).name
    assert 0 < info["loop"]["cycles"] < 60000 and info["rerun"]["rows_dropped"] == 0
    assert info["rerun"]["rows_sent"] == info["loop"]["cycles"]

    # the peer notices the lost liveliness token and keeps running until told to stop
    assert procs[second].poll() is None
    procs[second].send_signal(sig_second)
    assert procs[second].wait(60) == 128 + sig_second, "".join(logs[second].lines)
    assert wait_gone(tree[second], 10) == []
    info2 = json.loads((tmp_path / f"{second}.json").read_text())
    assert info2["link"]["peer_liveliness_changes"] >= 2  # seen alive, then lost
    assert info2["link"]["link_up_fraction"] < 1.0
    assert not list(Path("/dev/shm").glob(f"bht-ring-{procs[first].pid}-*"))


def test_sigint_to_demo(tmp_path, reaper):
    proc = bht("demo", "--duration", "60", "--out", str(tmp_path), "--session", "sigdemo")
    reaper.append(psutil.Process(proc.pid))
    logs = Lines(proc)
    end = time.monotonic() + 120  # start-up is CPU-bound: slow when other work shares the cores
    # counted in the text, not per line: two processes share the pipe
    while time.monotonic() < end and "".join(logs.lines).count("running") < 2:
        time.sleep(0.1)
    assert "".join(logs.lines).count("running") == 2, "".join(logs.lines)
    tree = [psutil.Process(proc.pid), *descendants(proc.pid)]
    assert len(tree) >= 5  # demo, 2 stations, 2 loggers
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    proc.wait(180)  # a hang guard: stations flush, the recording is merged, metrics computed
    assert proc.returncode == 130, "".join(logs.lines)[-3000:]
    assert wait_gone(tree, 10) == [], [p.cmdline() for p in alive(tree)]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["console"]["stopped_by"] in ("SIGTERM", "SIGINT")
    assert summary["recording"]["verified"] is True
