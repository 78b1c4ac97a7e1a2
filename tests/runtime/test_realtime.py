"""runtime.realtime: absolute deadlines, catch-up, re-basing and statistics, on an injected clock."""

import time

import numpy as np
import pytest

from runtime.realtime import Ticker


class FakeClock:
    """A clock that moves only when slept on or when work is simulated."""

    def __init__(self, t0: float = 100.0) -> None:
        self.t = t0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        self.t += 1e-6  # reading the clock takes 1 µs (so a spin ends)
        return self.t

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t += s + 20e-6  # every sleep overshoots by 20 µs

    def work(self, s: float) -> None:
        self.t += s


def run(ticker: Ticker, clock: FakeClock, works) -> list[float]:
    starts = []
    ticker.start()
    for w in works:
        starts.append(ticker.wait())
        clock.work(w)
        ticker.done()
    return starts


def test_ticks_on_absolute_deadlines():
    c = FakeClock()
    tk = Ticker(1e-3, clock=c, sleep=c.sleep, spin_s=50e-6)
    starts = np.array(run(tk, c, [300e-6] * 100))
    due = 100.0 + np.arange(100) * 1e-3
    # the 20 µs overshoot is absorbed by the spin margin: every tick starts exactly on time
    np.testing.assert_allclose(starts, due, atol=3e-6)  # clock reads take 1 µs
    s = tk.stats()
    assert s.cycles == 100 and s.deadline_misses == 0 and s.skipped == 0
    assert s.period_jitter_p99_us < 5.0
    assert s.work_p50_us == pytest.approx(300.0, abs=3.0)


def test_spin_wait_never_sleeps_and_keeps_the_deadlines():
    """--spin-wait is Ticker(dt, spin_s=dt): the whole wait is a busy-wait on the clock."""
    c = FakeClock()
    tk = Ticker(1e-3, clock=c, sleep=c.sleep, spin_s=1e-3)
    starts = np.array(run(tk, c, [300e-6] * 50))
    assert c.sleeps == []
    np.testing.assert_allclose(starts, 100.0 + np.arange(50) * 1e-3, atol=3e-6)


def test_late_tick_catches_up_and_counts_misses():
    c = FakeClock()
    tk = Ticker(1e-3, clock=c, sleep=c.sleep, spin_s=50e-6)
    works = [200e-6] * 10 + [3.5e-3] + [200e-6] * 10  # tick 10 overruns by 2.5 periods
    starts = np.array(run(tk, c, works))
    # ticks 11-14 run back to back (2.5, 1.7, 0.9, 0.1 ms late); tick 15 is on time again
    late = starts - (100.0 + np.arange(len(works)) * 1e-3)
    np.testing.assert_allclose(late[11:15], [2.5e-3, 1.7e-3, 0.9e-3, 0.1e-3], atol=10e-6)
    assert np.all(late[15:] < 3e-6)
    s = tk.stats()
    assert s.deadline_misses == 2  # more than one period late: ticks 11 and 12
    assert s.skipped == 0
    assert s.lateness_max_us == pytest.approx(2500.0, abs=10.0)


def test_long_stall_rebases_the_schedule():
    c = FakeClock()
    tk = Ticker(1e-3, clock=c, sleep=c.sleep, spin_s=50e-6, max_lag_s=0.05)
    works = [100e-6] * 5 + [0.2] + [100e-6] * 5  # a 200 ms stall
    run(tk, c, works)
    s = tk.stats()
    assert s.skipped >= 150
    assert s.cycles == len(works)
    assert s.deadline_misses <= 1  # after re-basing the loop is on time again


def test_real_clock_smoke():
    tk = Ticker(1e-3)
    tk.start()
    for _ in range(50):
        tk.wait()
        tk.done()
    s = tk.stats()
    assert s.cycles == 50
    assert s.to_dict()["cycles"] == 50
    assert 0.0 <= s.miss_fraction <= 1.0


def test_rejects_bad_period():
    with pytest.raises(ValueError):
        Ticker(0.0)


def test_monotonic_is_the_default_clock():
    assert Ticker(1e-3).clock is time.monotonic
