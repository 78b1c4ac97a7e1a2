"""Lockstep across two processes: the console side and the slave side step at once, same results.

`sim.lockstep.run` steps both sides in one process. A message sent at tick i is first seen at
tick i + d (d >= 1, the link delay), so tick i of one side needs only ticks <= i - d of the other:
the two sides can run concurrently, each on its own core, d ticks apart at most. This module does
that with the very same station loop (runtime.loop.StationLoop), station and device classes: the
parent process runs the master and the console station, a forked child the slave device and the
slave station. Each side publishes its sample for tick i, as wire bytes, into a slot of a
shared-memory ring and then its tick counter; the other side waits (spins, then yields) until the
counter shows the tick it needs. Every random stream is the component's own (sim.scenario seeds
each from cfg.seed), so the tables are bit-identical to `sim.lockstep.run`
(tests/sim/test_parallel.py checks it). Operating-state announcements are not carried: they feed
only the link telemetry, which a RunResult does not hold.

Ordering: a sample is written before the counter that announces it. x86-64 keeps stores in
order, which this relies on; on other architectures `available()` is False and callers use the
one-process runner. A child that dies or raises stops the parent with its error; Ctrl-C stops both.
"""

from __future__ import annotations

import mmap
import multiprocessing as mp
import os
import platform
import secrets
import signal
import time
import traceback
from collections.abc import Callable

import numpy as np

from common import wire
from common.errors import ConfigError
from console.role import CONSOLE
from runtime.loop import StationLoop
from runtime.transport import CommandQueue, Mailbox
from sim.lockstep import TRUTH_FIELDS, WIRE_OFFSET_S, RunResult, delay_ticks, ephemeral_keys
from sim.scenario import ExperimentConfig, build_console, build_slave
from slave_station.role import SLAVE
from slave_station.station import LAYOUT as SLAVE_LAYOUT

SLOT = max(wire.MASTER.size, wire.SLAVE.size)  # bytes per ring slot (a sample's wire bytes)
_SPIN = 2000  # polls before yielding the CPU
_CHILD_CHECK_S = 0.5  # how often a waiting parent checks that the child is alive
_STALL_S = 60.0  # a side waiting this long for the other gives up


def available() -> bool:
    """Two processes only help on a machine with two cores, and need x86-64 store ordering."""
    return (
        platform.machine() in ("x86_64", "AMD64")
        and (os.cpu_count() or 1) >= 2
        and "fork" in mp.get_all_start_methods()
    )


class _Shared:
    """Anonymous shared mapping (inherited across fork): counters, two rings, the slave's tables."""

    def __init__(self, n: int, cap: int) -> None:
        self.cap = cap
        sizes = {
            "ctrl": 4,  # done ticks of console, slave; error flag of the child; spare
            "to_slave": cap * SLOT // 8,
            "to_console": cap * SLOT // 8,
            "to_slave_len": cap,
            "to_console_len": cap,
            "slave": n * SLAVE_LAYOUT.width,
            "truth": n * len(TRUTH_FIELDS),
        }
        self._mm = mmap.mmap(-1, 8 * sum(sizes.values()))
        flat = np.frombuffer(self._mm, dtype=np.float64)
        self.views: dict[str, np.ndarray] = {}
        i = 0
        for name, size in sizes.items():
            self.views[name] = flat[i : i + size]
            i += size
        self.ctrl = self.views["ctrl"]
        self.to_slave = self.views["to_slave"].view(np.uint8).reshape(cap, SLOT)
        self.to_console = self.views["to_console"].view(np.uint8).reshape(cap, SLOT)
        self.to_slave_len, self.to_console_len = (
            self.views["to_slave_len"],
            self.views["to_console_len"],
        )
        self.slave = self.views["slave"].reshape(n, SLAVE_LAYOUT.width)
        self.truth = self.views["truth"].reshape(n, len(TRUTH_FIELDS))

    def close(self) -> None:
        del self.ctrl, self.to_slave, self.to_console, self.slave, self.truth
        del self.to_slave_len, self.to_console_len
        self.views.clear()
        try:
            self._mm.close()
        except BufferError:  # a view is still referenced (e.g. by a traceback): unmapped with it
            pass


class _RingTransport:
    """runtime.transport.Transport over the shared rings: this side's sample of tick i goes into
    slot i % cap of its out ring; `receive(i)` waits for the other side's tick i - d and puts it
    into the mailbox, as the in-process transport delivers it d ticks late."""

    def __init__(self, peer, out_ring, out_len, in_ring, in_len, ctrl, peer_idx, d, alive) -> None:  # type: ignore[no-untyped-def]
        self.peer, self.peer_alive, self.sent = peer, True, 0
        self.sample_in, self.state_in, self.operator_in = Mailbox(), Mailbox(), CommandQueue()
        self.heart_in = Mailbox()
        self._out, self._out_len, self._in, self._in_len = out_ring, out_len, in_ring, in_len
        self._ctrl, self._peer_idx, self._d, self._alive = ctrl, peer_idx, d, alive
        self._cap, self._tick = len(out_ring), 0

    def receive(self, i: int, t_recv: float) -> None:
        self._tick = i
        if i >= self._d:
            _wait(self._ctrl, self._peer_idx, i - self._d + 1, self._alive)
            k = (i - self._d) % self._cap
            self.sample_in.put(self._in[k, : int(self._in_len[k])].tobytes(), t_recv)

    def publish(self, payload: bytes) -> None:
        k = self._tick % self._cap
        self._out[k, : len(payload)] = np.frombuffer(payload, dtype=np.uint8)
        self._out_len[k] = len(payload)
        self.sent += 1

    def publish_state(self, payload: bytes) -> None:
        pass  # not carried (see the module docstring)

    def publish_heart(self, payload: bytes) -> None:
        pass  # not carried, as the operating state


def _wait(ctrl: np.ndarray, idx: int, need: float, alive: Callable[[], bool]) -> None:
    """Until ctrl[idx] >= need: spin, then yield; raise if the other side is gone or stalls."""
    if ctrl[idx] >= need:
        return
    for _ in range(_SPIN):
        if ctrl[idx] >= need:
            return
    t0 = t_check = time.monotonic()
    while ctrl[idx] < need:
        os.sched_yield()
        now = time.monotonic()
        if now - t_check > _CHILD_CHECK_S:
            t_check = now
            if ctrl[2] != 0.0 or not alive():
                raise RuntimeError("the slave-side process stopped (see its error above)")
            if now - t0 > _STALL_S:
                raise RuntimeError(f"the other side made no progress for {_STALL_S:g} s")


def run_parallel(
    cfg: ExperimentConfig, progress: Callable[[int, int], None] | None = None
) -> RunResult:
    """Like sim.lockstep.run, with the slave side in a forked child process.

    Ctrl-C, as in sim.lockstep.run, ends the run with the ticks both sides completed.
    """
    if not available():
        raise RuntimeError("two-process lockstep needs x86-64, two cores and fork")
    n = int(round(cfg.duration_s / cfg.dt))
    if cfg.link.params().impaired:
        raise ConfigError("--parallel carries only link.delay_ms: run link.jitter_ms / link.loss "
                          "in one process (without --parallel)")  # fmt: skip
    d = delay_ticks(cfg)
    sh = _Shared(n, 2 * d + 2)  # a slot is rewritten only after its reader took it (skew <= d)
    keys = ephemeral_keys()  # before the fork: both sides hold them, and know each other's run
    keys["epochs"] = (secrets.randbits(64) or 1, secrets.randbits(64) or 1)  # console, slave
    ctx = mp.get_context("fork")
    child = ctx.Process(target=_slave_side, args=(cfg, sh, n, d, keys), daemon=True)
    console, mdev = build_console(cfg)
    c_tab = np.empty((n, CONSOLE.layout.width))
    f_true = np.empty((n, 3))  # the master plant's f_sur before its sensor, as sim.lockstep
    child.start()
    try:
        t0 = time.perf_counter()
        try:
            _console_side(
                cfg, sh, n, d, console, mdev, c_tab, child.is_alive, progress, keys, f_true
            )
            _wait(sh.ctrl, 1, n, child.is_alive)  # the slave side's last tick
        except KeyboardInterrupt:  # the child ignores SIGINT; `finally` stops it
            wall = time.perf_counter() - t0
            k = int(min(sh.ctrl[0], sh.ctrl[1]))  # ticks both sides finished: their rows are whole
            return RunResult(
                cfg, c_tab[:k].copy(), sh.slave[:k].copy(), sh.truth[:k].copy(),
                mdev.hold_window, wall, True, f_true[:k].copy(),
            )  # fmt: skip
        wall = time.perf_counter() - t0
        child.join(timeout=30)
        if child.exitcode != 0:
            raise RuntimeError(f"the slave-side process exited with code {child.exitcode}")
        return RunResult(
            cfg, c_tab, sh.slave.copy(), sh.truth.copy(), mdev.hold_window, wall, False, f_true
        )
    finally:
        if child.is_alive():
            child.terminate()
            child.join(timeout=5)
            if child.is_alive():
                child.kill()
                child.join()
        sh.close()


def _console_side(cfg, sh, n, d, console, mdev, c_tab, alive, progress, keys, f_true) -> None:  # type: ignore[no-untyped-def]
    tp = _RingTransport("slave", sh.to_slave, sh.to_slave_len, sh.to_console, sh.to_console_len,
                        sh.ctrl, 1, d, alive)  # fmt: skip
    own, peer = keys["epochs"]
    loop = StationLoop(CONSOLE, console, mdev, tp, n, wire_offset_s=WIRE_OFFSET_S,
                       key=keys["console"], peer_key=keys["slave"], wire_epoch=own)  # fmt: skip
    loop.bind(peer)
    loop.table = c_tab  # rows land in the caller's table
    ctrl, dt = sh.ctrl, cfg.dt
    for i in range(n):
        t = i * dt
        tp.receive(i, t + WIRE_OFFSET_S)
        tau = loop.sense(i, t)
        f_true[i] = mdev.true_force()
        ctrl[0] = i + 1  # after the row: a run stopped by Ctrl-C keeps ctrl[0] whole rows
        loop.actuate(tau)
        if progress is not None and (i + 1) % 500 == 0:
            progress(i + 1, n)


def _slave_side(cfg: ExperimentConfig, sh: _Shared, n: int, d: int, keys: dict) -> None:
    ctrl = sh.ctrl
    # Ctrl-C reaches the whole process group: the parent handles it and stops this child
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        parent = os.getppid()
        slave, sdev = build_slave(cfg)

        def alive() -> bool:
            return os.getppid() == parent

        tp = _RingTransport("console", sh.to_console, sh.to_console_len, sh.to_slave,
                            sh.to_slave_len, ctrl, 0, d, alive)  # fmt: skip
        peer, own = keys["epochs"]
        loop = StationLoop(SLAVE, slave, sdev, tp, n, wire_offset_s=WIRE_OFFSET_S,
                           key=keys["slave"], peer_key=keys["console"], wire_epoch=own)  # fmt: skip
        loop.bind(peer)
        loop.table = sh.slave
        truth, t_tab, dt = sdev.truth, sh.truth, cfg.dt
        for i in range(n):
            t = i * dt
            tp.receive(i, t + WIRE_OFFSET_S)
            tau = loop.sense(i, t)
            t_tab[i] = truth()
            loop.actuate(tau)
            ctrl[1] = i + 1
    except BaseException:
        traceback.print_exc()
        ctrl[2] = 1.0
        os._exit(1)
    os._exit(0)
