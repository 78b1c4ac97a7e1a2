"""`--spin-wait`: the station's control thread busy-waits the whole period instead of sleeping.

Shown on a real station process by its CPU time (the kernel's rusage of the finished child, which
the station does not report itself): spinning costs more CPU than the default sleep (on a quiet
machine about one core for the run's duration). Both runs pay the same start-up."""

from __future__ import annotations

import json
import os
import subprocess

from .conftest import bht, free_ports

DURATION = 3.0


def _console_cpu_s(tmp_path, tag: str, *extra: str) -> tuple[float, dict]:
    listen, nobody = free_ports(2)
    out = tmp_path / tag
    p = bht("console", "--duration", str(DURATION), "--wait-peer", "0", "--quiet", "--session",
            f"spin{tag}", "--zenoh-listen", f"tcp/127.0.0.1:{listen}", "--zenoh-connect",
            f"tcp/127.0.0.1:{nobody}", "--out", str(out), "--insecure", *extra,
            stdout=subprocess.DEVNULL)  # fmt: skip
    try:
        _, status, usage = os.wait4(p.pid, 0)
    finally:
        if p.poll() is None:
            p.kill()
    p.returncode = os.waitstatus_to_exitcode(status)
    assert p.returncode == 0, p.stderr.read()[-2000:]
    info = json.loads((out / "console.json").read_text())
    return usage.ru_utime + usage.ru_stime, info


def test_spin_wait_keeps_the_control_thread_on_its_core(tmp_path):
    cpu_sleep, info_sleep = _console_cpu_s(tmp_path, "sleep")
    cpu_spin, info_spin = _console_cpu_s(tmp_path, "spin", "--spin-wait")
    print(f"console CPU over a {DURATION:g} s run: sleeping {cpu_sleep:.2f} s, spinning "
          f"{cpu_spin:.2f} s")  # fmt: skip
    assert info_sleep["spin_wait"] is False and info_spin["spin_wait"] is True
    assert info_spin["loop"]["cycles"] == info_sleep["loop"]["cycles"] == int(DURATION * 1000)
    # a spinning thread is always runnable, so it gets at least the CPU of the sleeping one plus
    # its waits (on a quiet machine most of a core-second per second; how much is this machine's
    # figure, printed above; tests/distributed/test_realtime.py shows the spin never sleeps)
    assert cpu_spin > cpu_sleep
