"""The two-process lockstep (sim.parallel) gives the very tables of the one-process runner, bit for
bit, with and without link delay; a failing slave side stops the run with an error and leaves no
process behind."""

import os
import time

import numpy as np
import psutil
import pytest

from sim import lockstep, parallel
from sim.scenario import load_config

pytestmark = pytest.mark.skipif(not parallel.available(), reason="needs x86-64, 2 cores, fork")


@pytest.mark.parametrize("extra", [[], ["link.delay_ms=5"]])
def test_tables_are_bit_identical_to_the_one_process_runner(extra):
    cfg = load_config("table1", ["duration_s=2.5", *extra])
    a, b = lockstep.run(cfg), parallel.run_parallel(cfg)
    for name in ("console", "slave", "truth"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape
        assert np.array_equal(x, y, equal_nan=True), name
    assert a.hold_window == b.hold_window


def test_a_failing_slave_side_raises_and_leaves_no_child(monkeypatch):
    def boom(cfg):
        raise ValueError("slave device unavailable")

    monkeypatch.setattr(parallel, "build_slave", boom)
    # the child's death is seen (that message), not the parent's stall timeout ("made no progress")
    with pytest.raises(RuntimeError, match="slave-side process"):
        parallel.run_parallel(load_config("table1", ["duration_s=2"]))
    # (multiprocessing's resource tracker, started by any earlier spawn in this process, e.g.
    # tests/cli/test_sweep.py's pool, lives as long as the process: not a child of this run)
    alive = [p for p in psutil.Process().children() if p.status() != psutil.STATUS_ZOMBIE
             and "resource_tracker" not in " ".join(p.cmdline())]  # fmt: skip
    assert alive == []


def test_experiment_parallel_writes_the_same_metrics(tmp_path):
    import json
    import subprocess
    import sys

    out = {}
    for flag in ([], ["--parallel"]):
        d = tmp_path / ("par" if flag else "one")
        cmd = [sys.executable, "-m", "bht.cli", "experiment", "table1", "--set", "duration_s=3"]
        cmd += ["--out", str(d), "--no-plots", "--no-rrd", "--no-progress", *flag]
        subprocess.run(cmd, check=True, capture_output=True, timeout=120)
        m = json.loads((d / "metrics.json").read_text())
        m.pop("realtime_factor")
        out[bool(flag)] = m
    assert out[True] == out[False]


def test_ctrl_c_stops_both_processes_quietly(tmp_path):
    import signal
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "bht.cli", "experiment", "table1", "--parallel", "--no-progress"]
    cmd += ["--out", str(tmp_path / "x"), "--no-plots", "--no-rrd"]
    # SIGINT back to its default in the child, as from a terminal, even if this test runs with it
    # ignored (a background job of a shell without job control)
    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    time.sleep(4.0)  # inside the 40 s run
    os_children = psutil.Process(p.pid).children(recursive=True)
    assert os_children, "the slave side runs in a child process"
    os.killpg(p.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130
    assert err.decode().count("Traceback") == 0, err.decode()[-2000:]
    gone, alive = psutil.wait_procs(os_children, timeout=10)
    assert alive == []
    # what was simulated before Ctrl-C is written (tests/sim/test_interrupt.py checks the rows)
    assert "interrupted at" in err.decode()
    rows = np.load(tmp_path / "x" / "console.npy").shape[0]
    assert 0 < rows < 40_000
    assert np.load(tmp_path / "x" / "slave.npy").shape[0] == rows
