"""A 1 kHz loop on absolute deadlines of a monotonic clock, with loop statistics.

Tick k is due at ``d_k = t0 + k*dt`` (absolute deadlines: errors do not accumulate as they would
with ``sleep(dt)`` after each tick). The loop sleeps until ``d_k - spin_s`` and busy-waits the
rest, so the kernel's sleep overshoot (tens of µs, more with the default 50 µs timer slack than
with the 1 µs the stations set) does not add to the period. A late tick runs at once (catch-up), so a
simulated device keeps real time; a tick more than ``max_lag_s`` late re-bases the schedule on
the current time and counts the periods it skipped (``skipped``): the device's time then falls
behind the wall clock by that much.

Definitions (reported by `LoopStats`):

* lateness ``L_k = s_k - d_k`` with ``s_k`` the clock when tick k starts;
* a **deadline miss** is a tick with ``L_k > dt``: it started after the next tick's deadline, so a
  whole control period passed without its tick;
* **period jitter** ``J_k = |(s_k - s_{k-1}) - dt|`` for k >= 1; p50 and p99 in µs.

The clock and the sleep function are injected, so tests drive the loop with a fake clock.
"""

from __future__ import annotations

import ctypes
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

Clock = Callable[[], float]
Sleep = Callable[[float], None]


@dataclass(frozen=True)
class LoopStats:
    """Summary of a run of the loop (times in µs)."""

    cycles: int
    deadline_misses: int
    skipped: int  # periods dropped by re-basing after a lag above max_lag_s
    period_jitter_p50_us: float
    period_jitter_p99_us: float
    period_jitter_max_us: float
    lateness_p50_us: float
    lateness_p99_us: float
    lateness_max_us: float
    work_p50_us: float  # time from tick start to `done()` (the control work)
    work_p99_us: float

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def miss_fraction(self) -> float:
        return self.deadline_misses / self.cycles if self.cycles else 0.0


class Ticker:
    """Yields control ticks on absolute deadlines; records start and work times per tick."""

    def __init__(
        self,
        dt: float,
        clock: Clock = time.monotonic,
        sleep: Sleep = time.sleep,
        spin_s: float = 50e-6,
        max_lag_s: float = 0.05,
        capacity: int = 1 << 16,
    ) -> None:
        if dt <= 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.dt, self.clock, self.sleep = dt, clock, sleep
        self.spin_s, self.max_lag_s = spin_s, max_lag_s
        self.k = 0  # index of the next tick
        self.t0 = float("nan")  # schedule origin
        self.skipped = 0
        self._starts = _Grow(capacity)
        self._lateness = _Grow(capacity)
        self._work = _Grow(capacity)
        self._s = float("nan")

    def start(self, t0: float | None = None) -> float:
        """Fix the schedule origin (default: now); tick 0 is due at t0."""
        self.t0 = self.clock() if t0 is None else float(t0)
        self.k = 0
        return self.t0

    def wait(self) -> float:
        """Block until the next tick is due and return its start time s_k (clock seconds)."""
        due = self.t0 + self.k * self.dt
        now = self.clock()
        if now - due > self.max_lag_s:  # re-base: skip the periods we cannot catch up
            lost = int((now - due) // self.dt)
            self.skipped += lost
            self.t0 += lost * self.dt
            due += lost * self.dt
        elif now < due:
            rest = due - now - self.spin_s
            if rest > 0:
                self.sleep(rest)
            now = self.clock()
            while now < due:
                now = self.clock()
        self._s = now
        self._starts.append(now)
        self._lateness.append(now - due)
        self.k += 1
        return now

    def done(self) -> None:
        """Mark the end of the current tick's work (optional; feeds work_p50/p99)."""
        self._work.append(self.clock() - self._s)

    def stats(self) -> LoopStats:
        starts, late, work = self._starts.view(), self._lateness.view(), self._work.view()
        jitter = np.abs(np.diff(starts) - self.dt) * 1e6 if starts.size > 1 else np.zeros(1)
        late_us = late * 1e6 if late.size else np.zeros(1)
        work_us = work * 1e6 if work.size else np.zeros(1)
        return LoopStats(
            cycles=int(starts.size),
            deadline_misses=int(np.count_nonzero(late > self.dt)),
            skipped=self.skipped,
            period_jitter_p50_us=_pct(jitter, 50),
            period_jitter_p99_us=_pct(jitter, 99),
            period_jitter_max_us=float(jitter.max()),
            lateness_p50_us=_pct(late_us, 50),
            lateness_p99_us=_pct(late_us, 99),
            lateness_max_us=float(late_us.max()),
            work_p50_us=_pct(work_us, 50),
            work_p99_us=_pct(work_us, 99),
        )

    @property
    def last_lateness(self) -> float:
        """Lateness of the current tick [s]."""
        return self._lateness.last()


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q))


class _Grow:
    """Append-only float64 buffer that doubles when full (amortised O(1), no per-tick objects)."""

    def __init__(self, capacity: int) -> None:
        self._a = np.empty(max(capacity, 16))
        self._n = 0

    def append(self, x: float) -> None:
        if self._n == self._a.size:
            self._a = np.concatenate([self._a, np.empty(self._a.size)])
        self._a[self._n] = x
        self._n += 1

    def last(self) -> float:
        return float(self._a[self._n - 1]) if self._n else float("nan")

    def view(self) -> np.ndarray:
        return self._a[: self._n]


def tune_process_for_realtime(switch_interval_s: float = 5e-3) -> None:
    """Best-effort settings for a soft real-time Python process on Linux.

    * timer slack 1 µs (prctl PR_SET_TIMERSLACK): sleeps end closer to their deadline;
    * a shorter GIL switch interval: when the control thread wakes while a logging or receive
      thread holds the GIL, it waits at most about this long (the default is 5 ms).
    """
    sys.setswitchinterval(switch_interval_s)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK = 29, in ns
        except (OSError, AttributeError):  # pragma: no cover - exotic libc
            pass


def raise_thread_priority(rt_priority: int) -> str:
    """Give the calling thread a real-time policy (Linux SCHED_FIFO at `rt_priority`), best effort.

    On Linux, threads and child processes inherit the policy of the thread that creates them: call
    it from the control thread after starting helper processes that should not have it, and before
    starting threads that should (Zenoh's receive threads run the Python callbacks: if one holding
    the GIL were preempted by unrelated load, the control thread would wait for it — measured here
    as 10 ms stalls with two CPU-bound processes beside the stations). Falls back to a nice value
    of -10, then to nothing, when not permitted (no CAP_SYS_NICE). Returns what was applied. The
    kernel's RT throttling (sched_rt_runtime_us, default 95 %) keeps the machine responsive.
    """
    if rt_priority <= 0:
        return "none"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
        return f"SCHED_FIFO {rt_priority}"
    except (AttributeError, PermissionError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), -10)
        return "nice -10"
    except (AttributeError, PermissionError, OSError):
        return "none (not permitted)"
