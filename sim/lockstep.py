"""Lockstep runner: both stations and both simulated devices stepped together in one process.

Two `runtime.loop.StationLoop`s, the very loop the real-time processes run, over the in-process
transport (runtime.transport.InProcessTransport): the samples travel as wire bytes through the
codec and the receive filters, with an optional delay of N control periods (at least one: a
sample published at tick i is first seen at tick i + 1, as over a real link), authenticated
with keys derived from an ephemeral session key as the real stations' are. Simulated time
starts at t = 0; on the wire it is offset by WIRE_OFFSET_S, as a zero send time is invalid there.
Deterministic for a seed (the key and the stations' wire epochs are random, and change no
result).
"""

from __future__ import annotations

import math
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common import auth, linkmodel, wire
from console.role import CONSOLE
from runtime.loop import StationLoop, bind_pair
from runtime.transport import InProcessTransport
from sim.metrics import compute_metrics
from sim.replay import InputRecorder
from sim.scenario import ExperimentConfig, build_console, build_slave, build_station
from slave_station.role import SLAVE
from slave_station.station import LAYOUT as SLAVE_LAYOUT

TRUTH_FIELDS = ("heart_x", "contact_fx", "contact_fy", "surface_x", "heart_rate_bpm")
WIRE_OFFSET_S = 1.0  # [s] simulated time 0 is 1 s on the wire (send times must be > 0)
SESSION = "lockstep"  # the session name the in-process stations' keys are derived for


def ephemeral_keys() -> dict[str, auth.SenderKey]:
    """Sender keys of both stations and of their operator commands ("console-operator",
    "slave-operator": common.wire.operator_role) from a new random session key (common.auth)."""
    session_key = secrets.token_bytes(auth.KEY_SIZE)
    roles = ("console", "slave", *(wire.operator_role(r) for r in ("console", "slave")))
    return {r: auth.SenderKey(auth.sender_key(session_key, SESSION, r)) for r in roles}


@dataclass
class RunResult:
    config: ExperimentConfig
    console: np.ndarray  # (T, CONSOLE_LAYOUT.width)
    slave: np.ndarray  # (T, SLAVE_LAYOUT.width)
    truth: np.ndarray  # (T, len(TRUTH_FIELDS))
    hold_window: tuple[float, float] | None
    wall_s: float
    interrupted: bool = False  # Ctrl-C: the tables hold the ticks completed before it
    f_sur_true: np.ndarray | None = None  # (T, 3) the master plant's f_sur before its sensor
    hold_windows: tuple[tuple[float, float], ...] = ()  # every hold of the surgeon (a session)

    @property
    def ticks(self) -> int:
        return len(self.console)

    @property
    def simulated_s(self) -> float:
        return self.ticks * self.config.dt

    @property
    def registration(self) -> np.ndarray:
        """Where k_p x_m = 0 maps in the slave's workspace: the slave's reference at t = 0 (k,)."""
        return SLAVE_LAYOUT.get(self.slave, "kp_x_m")[0]

    @property
    def realtime_factor(self) -> float:
        return self.simulated_s / self.wall_s if self.wall_s > 0 else float("inf")

    def metrics(self, realtime_factor: float | None = None) -> dict[str, object]:
        """The run's metrics.json (sim.metrics); realtime_factor: this run's, rounded, if None."""
        cfg = self.config
        rtf = round(self.realtime_factor, 2) if realtime_factor is None else realtime_factor
        return compute_metrics(
            cfg.scenario,
            cfg.heart.rate_bpm,
            cfg.scaling.k_f,
            self.console,
            self.slave,
            self.hold_window,
            rtf,
            cfg.dt,
            contact_fx_true=self.truth[:, TRUTH_FIELDS.index("contact_fx")],
            f_sur_x_true=None if self.f_sur_true is None else self.f_sur_true[:, 0],
            truth_rate_bpm=self.truth[:, TRUTH_FIELDS.index("heart_rate_bpm")],
        )


def link_pair(cfg: ExperimentConfig) -> tuple[InProcessTransport, InProcessTransport]:
    """The in-process link of `cfg.link` (common.linkmodel): a constant delay of whole periods,
    or, with jitter or loss, a model per direction seeded from cfg.seed."""
    p = cfg.link.params()
    if not p.impaired:
        return InProcessTransport.pair("console", "slave", delay_ticks(cfg))
    return InProcessTransport.pair("console", "slave", links=linkmodel.pair(p, cfg.seed), dt=cfg.dt)


def delay_ticks(cfg: ExperimentConfig) -> int:
    """link.delay_ms in whole control periods (at least one)."""
    return max(1, math.ceil(cfg.link.delay_ms * 1e-3 / cfg.dt - 1e-9))


def run(
    cfg: ExperimentConfig,
    progress: Callable[[int, int], None] | None = None,
    observe: Callable[[int, Any, Any], None] | None = None,
    record_input: str | Path | None = None,
    console_device: Any = None,
    tick_hook: Callable[[int, Any, Any], None] | None = None,
) -> RunResult:
    """Run one experiment; `progress(done_ticks, total_ticks)` is called every 500 ticks, and
    `observe(done_ticks, console_station, slave_station)` too (for tests that follow controller
    state the telemetry does not carry, such as beta_hat). `record_input`: write the surgeon input
    the console received to this file (sim.replay), also after Ctrl-C. `console_device`: the
    master to use instead of cfg's simulated one (e.g. sim.viewer's); `tick_hook(i,
    console_loop, slave_loop)` is called before each tick (scripts that act or pace the run).

    Ctrl-C (KeyboardInterrupt) ends the run early: the result then holds the ticks completed
    before it, with ``interrupted`` set, so that a long run is not lost.
    """
    if console_device is None:
        console, mdev = build_console(cfg)
    else:
        mdev = console_device
        console = build_station("console", cfg, mdev)
    if record_input is not None:
        mdev = InputRecorder(mdev, cfg.dt, cfg.scenario, cfg.seed)
    slave, sdev = build_slave(cfg)
    n = int(round(cfg.duration_s / cfg.dt))
    to_c, to_s = link_pair(cfg)
    keys = ephemeral_keys()
    op_key = keys[wire.operator_role("console")]
    cl = StationLoop(CONSOLE, console, mdev, to_c, n, wire_offset_s=WIRE_OFFSET_S,
                     key=keys["console"], peer_key=keys["slave"],
                     operator_key=op_key)  # fmt: skip
    sl = StationLoop(SLAVE, slave, sdev, to_s, n, wire_offset_s=WIRE_OFFSET_S,
                     key=keys["slave"], peer_key=keys["console"])  # fmt: skip
    bind_pair(cl, sl)
    truth = np.empty((n, len(TRUTH_FIELDS)))
    f_sur_true = np.empty((n, 3))
    s_truth, m_truth, dt = sdev.truth, mdev.true_force, cfg.dt
    pedal_of = getattr(mdev, "surgeon", None)  # the simulated surgeon's clutch pedal
    pedal, pedal_seq, pedal_epoch = False, 0, secrets.randbits(64) or 1
    t0 = time.perf_counter()
    done, interrupted = 0, False  # done: ticks whose three rows are written
    try:
        for i in range(n):
            t = i * dt
            t_wire = t + WIRE_OFFSET_S
            if tick_hook is not None:
                tick_hook(i, cl, sl)
            to_c.deliver(i, t_wire)
            to_s.deliver(i, t_wire)
            if pedal_of is not None and pedal_of.pedal != pedal:  # pressed: clutch, up: engage
                pedal, pedal_seq = pedal_of.pedal, pedal_seq + 1
                cmd = wire.encode_operator("clutch" if pedal else "engage", "console", pedal_seq,
                                           t_wire, cl.station_id, pedal_epoch, cl.wire_epoch,
                                           op_key)  # fmt: skip
                to_c.operator_in.put(cmd, t_wire)
            tau_m = cl.sense(i, t)
            tau_s = sl.sense(i, t)
            truth[i] = s_truth()  # TRUTH_FIELDS
            f_sur_true[i] = m_truth()  # the plant's f_sur at the reading's instant
            done = i + 1
            cl.actuate(tau_m)
            sl.actuate(tau_s)
            if done % 500 == 0:
                if progress is not None:
                    progress(done, n)
                if observe is not None:
                    observe(done, console, slave)
    except KeyboardInterrupt:
        interrupted = True
    wall = time.perf_counter() - t0
    if isinstance(mdev, InputRecorder):
        mdev.save(record_input)  # type: ignore[arg-type]
    c_tab, s_tab = cl.table[:done], sl.table[:done]
    return RunResult(
        cfg, c_tab, s_tab, truth[:done], mdev.hold_window, wall, interrupted, f_sur_true[:done],
        tuple(getattr(mdev, "hold_windows", ())),
    )  # fmt: skip
