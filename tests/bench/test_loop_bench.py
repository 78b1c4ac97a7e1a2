"""bht.bench.loop: a short real two-station run and the per-tick logging cost, checked against
what they must be independently of the code (1 kHz for the run's length, sizes from bytes and
time), and a clean stop on Ctrl-C (no station or logger left, temp folders removed)."""

import _thread
import signal
import tempfile
import threading
import time
from pathlib import Path

import psutil
import pytest

from bht.bench import loop

pytestmark = pytest.mark.slow
DURATION_S = 3.0


def _live_children() -> list[psutil.Process]:
    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            if p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def _bench_dirs() -> set[Path]:
    return set(Path(tempfile.gettempdir()).glob("bht-bench-*"))


@pytest.fixture(scope="module")
def result():
    before = _bench_dirs()
    lp = loop.run_loop(duration_s=DURATION_S, runs=1)
    rec = loop.run_recording(quick=True, loop_result=lp, ticks=300)
    assert not _live_children()
    assert _bench_dirs() <= before  # its temp folders are gone
    return lp, rec


@pytest.mark.parametrize("role", loop.ROLES)
def test_loop_runs_at_1khz_for_its_duration(result, role):
    lp, _ = result
    s = lp["stations"][role]
    expected = DURATION_S * 1000
    for cycles in (s["cycles"]["median"], s["pooled"]["cycles"]):
        assert cycles == expected  # one tick per period of the run, late ones caught up
    assert s["wall_s"]["min"] >= DURATION_S  # the loop ran in real time, not faster
    p = s["pooled"]
    assert 0 <= p["deadline_misses"] <= p["cycles"]
    assert 0.0 <= p["miss_fraction"] <= 1.0
    assert (
        0.0 <= p["period_jitter_p50_us"] <= p["period_jitter_p99_us"] <= p["period_jitter_max_us"]
    )
    assert 0.0 <= s["period_jitter_p50_us"]["median"] <= s["period_jitter_p99_us"]["median"]
    assert s["rerun_rows_dropped"] == 0
    ok = s["targets"]
    assert ok["miss_fraction_ok"] == (p["miss_fraction"] <= 0.005)
    assert ok["period_jitter_p99_ok"] == (p["period_jitter_p99_us"] <= 300.0)
    assert ok["latency_p99_ok"] == (p["latency_p99_us"] <= 2000.0)
    assert 0.0 < p["latency_p50_us"] <= p["latency_p99_us"]
    assert len(lp["load_avg_start"]) == len(lp["load_avg_end"]) == 3


def test_recording_size_follows_bytes_and_time(result):
    lp, rec = result
    size, files = rec["size"], lp["recording_files"][0]
    total = 0.0
    for role in loop.ROLES:
        nbytes, loop_s = files[role]["bytes"], files[role]["loop_s"]
        assert nbytes > 0 and loop_s == pytest.approx(DURATION_S, rel=0.05)
        mb_min = nbytes / 1e6 * (60.0 / loop_s)
        assert size[f"{role}_mb_per_min"]["median"] == pytest.approx(mb_min, abs=0.01)
        total += mb_min
    assert size["total_mb_per_min"]["median"] == pytest.approx(total, abs=0.02)
    assert 0 < files["merged_optimized_bytes"]


def test_size_scales_to_a_minute():
    files = [{"merged_optimized_bytes": 3e6, "console": {"bytes": 2e6, "loop_s": 20.0},
              "slave": {"bytes": 1e6, "loop_s": 20.0}}]  # fmt: skip
    s = loop._size(files, "test")
    assert s["console_mb_per_min"]["median"] == 6.0  # 2 MB in 20 s
    assert s["slave_mb_per_min"]["median"] == 3.0
    assert s["total_mb_per_min"]["median"] == 9.0
    assert s["merged_optimized_mb_per_min"]["median"] == 9.0


@pytest.mark.parametrize("role", loop.ROLES)
def test_per_tick_cost_is_positive_and_ordered(result, role):
    # which way of logging is cheaper is the bench's figure (docs/benchmarks.md), not asserted
    _, rec = result
    t = rec["per_tick"][role]
    for name in ("sink", "rr_log", "send_columns_50"):
        f = {k: v["median"] for k, v in t[name].items()}
        assert 0.0 < f["p50_us"] <= f["p99_us"] <= f["max_us"]


def test_ctrl_c_stops_the_stations_and_cleans_up():
    before = _bench_dirs()
    duration_s = 30.0
    # Python's own Ctrl-C handler, even when this process was started with SIGINT ignored (a
    # background job of a shell without job control), where interrupt_main would do nothing
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(4.0, _thread.interrupt_main)
    timer.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            loop.run_loop(duration_s=duration_s, runs=1)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, old)
    assert time.monotonic() - t0 < duration_s  # stopped, not run to its end
    assert not _live_children()
    assert _bench_dirs() <= before
