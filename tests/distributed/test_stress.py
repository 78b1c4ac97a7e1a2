"""Under CPU stress (another process spinning on one core of this 2-core machine) the recording
still holds >= 99.9 % of both stations' 1 kHz control samples; and a killed slave is noticed by
the console (the other direction of test_safety_live)."""

import json
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import psutil
import pytest
import rerun as rr

from common.messages import OperatingState as S
from console.station import LAYOUT as CL

from .conftest import bht, free_ports
from .test_safety_live import LINK_TIMEOUT_S, WATCHDOG
from .test_signals import Lines

pytestmark = pytest.mark.slow
DURATION = 10.0


def test_recording_is_complete_under_cpu_stress(tmp_path, reaper):
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    reaper.append(psutil.Process(spinner.pid))
    try:
        ports = free_ports(2)
        out = tmp_path / "demo"
        proc = bht(
            "demo",
            "--duration",
            str(DURATION),
            "--out",
            str(out),
            "--session",
            "stress",
            "--ports",
            str(ports[0]),
            str(ports[1]),
            "--json",
            *WATCHDOG,
        )
        stdout, stderr = proc.communicate(timeout=DURATION + 150)
    finally:
        spinner.kill()
        spinner.wait(10)
    assert proc.returncode == 0, stderr[-3000:]
    summary = json.loads(stdout)
    rows: Counter = Counter()
    reader = rr.chunk.RrdReader(Path(summary["recording"]["path"]))
    for chunk in reader.stream():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    for role, field in (("console", "f_sur/x"), ("slave", "f_env/x")):
        cycles = summary[role]["cycles"]
        got = rows[f"/bht/stress/{role}/{field}"]
        print(
            f"{role}: {got} of {cycles} samples recorded, {summary[role]['deadline_misses']} "
            f"deadline misses under stress"
        )
        assert cycles == int(DURATION * 1000)  # the run completed
        assert got >= 0.999 * cycles


def test_killed_slave_is_noticed_by_the_console(tmp_path, reaper):
    pc, ps = free_ports(2)
    common = ["--duration", "60", "--session", "kills", "--insecure", *WATCHDOG]
    console = bht(
        "console",
        *common,
        "--out",
        str(tmp_path / "console"),
        "--zenoh-listen",
        f"tcp/127.0.0.1:{pc}",
    )
    slave = bht(
        "slave",
        *common,
        "--out",
        str(tmp_path / "slave"),
        "--zenoh-listen",
        f"tcp/127.0.0.1:{ps}",
        "--zenoh-connect",
        f"tcp/127.0.0.1:{pc}",
    )
    reaper.extend(psutil.Process(p.pid) for p in (console, slave))
    lc, ls = Lines(console), Lines(slave)
    assert lc.wait_for("running", 120) and ls.wait_for("running", 120)
    time.sleep(3.0)
    t_kill = time.monotonic()
    slave.kill()
    slave.wait(10)
    time.sleep(2.0)
    console.terminate()
    console.wait(30)
    tab = np.load(tmp_path / "console" / "console.npy")
    t, state = CL.get(tab, "t")[:, 0], CL.get(tab, "state")[:, 0]
    refl = CL.get(tab, "reflection")[:, 0]
    assert np.any((t < t_kill) & (state == S.ENGAGED)), "never engaged before the kill"
    i = int(np.argmax((t >= t_kill) & (state == S.PAUSED)))
    assert state[i] == S.PAUSED and np.all(state[i:] == S.PAUSED)
    print(f"console noticed the killed slave after {1e3 * (t[i] - t_kill):.1f} ms")
    age = CL.get(tab, "slave_age")[:, 0]
    # the watchdog's invariant, from the first slave sample on (the console engages before it)
    heard = np.isfinite(age)
    assert heard.any() and np.all(age[heard & (state == S.ENGAGED)] <= LINK_TIMEOUT_S)
    info = json.loads((tmp_path / "console" / "console.json").read_text())
    assert info["link"]["peer_losses"] >= 1  # the liveliness token's loss was seen
    assert refl[-1] == 0.0 and np.max(np.abs(np.diff(refl))) <= 1e-3 / 0.5 + 1e-12  # ramped out
