"""`bht metrics DIR` (issue 34): the paper's metrics of a pair run by hand, from the files both
stations wrote with --out DIR, the same computation as `bht demo`'s summary."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sim.metrics import KEYS

from .conftest import bht, free_ports

pytestmark = [pytest.mark.slow, pytest.mark.live]


def test_a_by_hand_pair_gets_its_metrics_and_a_short_run_says_why_hold_metrics_are_na(tmp_path):
    pc, ps = free_ports(2)
    common = ["--session", "bymetrics", "--insecure", "--duration", "3", "--wait-peer", "60",
              "--out", str(tmp_path), "--set", "plant.profile=ideal"]  # fmt: skip
    procs = [
        bht("console", *common, "--zenoh-listen", f"tcp/127.0.0.1:{pc}"),
        bht("slave", *common, "--zenoh-listen", f"tcp/127.0.0.1:{ps}",
            "--zenoh-connect", f"tcp/127.0.0.1:{pc}"),
    ]  # fmt: skip
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err[-2000:]
    r = subprocess.run([sys.executable, "-m", "bht.cli", "metrics", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m) == set(KEYS) and m["scenario"] == "table1"
    assert m["tracking_error_slave_max_mm"] is not None and m["tracking_error_slave_max_mm"] > 0
    lines = r.stdout.splitlines()
    assert any(ln.startswith("tracking_error_slave_max_mm") for ln in lines)
    assert any(ln.startswith("n/a: the hold metrics") for ln in lines)  # 3 s: before the hold
    missing = subprocess.run([sys.executable, "-m", "bht.cli", "metrics", str(tmp_path / "no")],
                             capture_output=True, text=True, timeout=60)  # fmt: skip
    assert missing.returncode == 2 and len(missing.stderr.strip().splitlines()) == 1
    assert "run both stations with --out" in missing.stderr
