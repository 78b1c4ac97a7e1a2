"""`bht console` and `bht slave`: one station per process, 1 kHz over Zenoh, telemetry to Rerun.

    bht console (--key-file FILE | --insecure) [--config table1] [--set k=v ...] [--duration S]
                [--session NAME] [--zenoh-config FILE] [--connect URL] [--save FILE.rrd]
                [--recording-id ID] [--out DIR]
    bht slave   (the same options)

Every wire message is authenticated (common.auth) with keys derived from the session key file;
without one a station refuses to start unless --insecure is given (logged as a warning).

Each process builds its station and simulated device with sim.scenario (the same classes the
lockstep runner steps), declares its Zenoh publishers, subscribers and liveliness token, waits
for the peer's token (`--wait-peer`), then runs the loop of bht.realtime at 1/dt on absolute
deadlines of time.monotonic. One tick:

    take the newest peer payload (if any) -> decode + validate (common.wire) -> read the device
    -> station.step(now, reading, sample) -> publish own sample -> device.write(tau)
    -> telemetry row to the tables and to the Rerun sink (a ring read by a logger process)

`now` (time.monotonic) is the station clock: it stamps the outgoing sample, and the peer measures
one-way latency as its receive time minus that stamp (monotonic clocks of processes on one host are
the same clock; across hosts the figure is meaningless unless the clocks are synchronised).

SIGINT, SIGTERM and the end of --duration all stop the loop at a tick boundary; the Rerun sink is
flushed, the Zenoh session closed and --out written on every exit path. Exit status 0 after the
full duration, 130 / 143 after SIGINT / SIGTERM (outputs still written), 2 on a configuration
error, 3 if the peer never appeared.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import secrets
import signal
import sys
import threading
import uuid
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bht.configio import add_override_argument, check_duration
from bht.keys import read_key_file
from bht.paths import check_output_dir, output_dir, output_file
from bht.realtime import Ticker, raise_thread_priority, tune_process_for_realtime
from common import auth, wire
from common.errors import BhtError
from common.linkfilter import LinkBounds, LinkFilter
from common.messages import OperatingState
from common.telemetry import Layout

DEFAULT_IDS = {"console": 1, "slave": 2}
STATE_PERIOD_TICKS = 100  # operating_state is announced every 100 ms
SCENE_PERIOD_TICKS = 40  # 3-D scene at 25 Hz
MASTER_OFFSET = np.array([0.0, 0.45, 0.0])  # where the master is drawn in the shared 3-D view [m]

# Link and loop telemetry appended to the station's own row (the station rows carry `latency`,
# the age of the latest peer sample at the tick; `link/latency_ms` is the one-way transport latency
# of the sample taken this tick: receive time minus send time, NaN when none arrived).
LINK_FIELDS = (
    ("link/up", 1),  # 1 while the peer's liveliness token exists
    ("link/latency_ms", 1),
    ("link/rejected", 1),  # cumulative count of rejected messages
    ("link/peer_state", 1),  # last operating state announced by the peer (-1: none)
    ("loop/lateness_us", 1),  # tick start minus its deadline
    ("loop/work_us", 1),  # read -> step -> publish -> write
)
LINK_LAYOUT = Layout([("t", 1), *LINK_FIELDS])


def add_arguments_for(role: str):
    """argparse setup for `bht console` / `bht slave` (returns the run function)."""

    def add(p: argparse.ArgumentParser):
        add_station_arguments(p, role)
        return lambda args: run_station(role, args)

    return add


def add_station_arguments(p: argparse.ArgumentParser, role: str) -> None:
    p.add_argument(
        "--config",
        "--scenario",
        dest="config",
        default="table1",
        help="scenario name or TOML file for sim.scenario.load_config (default table1)",
    )
    add_override_argument(p)
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="run time [s] (default: the config's duration_s)",
    )
    p.add_argument("--session", default="demo", help="session name, the <session> of the keys")
    p.add_argument(
        "--zenoh-config",
        type=Path,
        default=None,
        metavar="FILE",
        help="Zenoh JSON5 config (default: built-in peer on loopback, see deploy/zenoh)",
    )
    p.add_argument(
        "--zenoh-listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="replace the config's listen endpoints (repeatable)",
    )
    p.add_argument(
        "--zenoh-connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="replace the config's connect endpoints (repeatable)",
    )
    p.add_argument(
        "--station-id",
        type=int,
        default=DEFAULT_IDS[role],
        help=f"this station's wire id (default {DEFAULT_IDS[role]})",
    )
    peer = "slave" if role == "console" else "console"
    p.add_argument(
        "--peer-id",
        type=int,
        default=DEFAULT_IDS[peer],
        help=f"the only {peer} wire id accepted (default {DEFAULT_IDS[peer]})",
    )
    p.add_argument(
        "--wait-peer",
        type=float,
        default=30.0,
        metavar="S",
        help="wait up to S seconds for the peer's liveliness token (0: do not wait)",
    )
    p.add_argument(
        "--connect",
        default=None,
        metavar="URL",
        help="stream to a live Rerun viewer (e.g. rerun+http://127.0.0.1:9876/proxy)",
    )
    p.add_argument(
        "--save",
        type=Path,
        default=None,
        metavar="FILE.rrd",
        help="write this station's part of the recording to a file",
    )
    p.add_argument(
        "--recording-id",
        default=None,
        help="shared Rerun recording id (give both stations the same one)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help=f"write {role}.npy (telemetry), {role}_link.npy and {role}.json (stats)",
    )
    p.add_argument(
        "--rt-priority",
        type=_rt_priority,
        default=10,
        metavar="N",
        help="SCHED_FIFO priority of the control thread when permitted, 1-99 (0: off)",
    )
    p.add_argument(
        "--spin-wait",
        action="store_true",
        help="busy-wait the whole control period instead of sleeping: tick work as fast as "
        "back-to-back (about half the time after a sleep, scripts/tick_wake_cost.py) but one "
        "core 100%% busy; for a core reserved for the station (isolcpus), not a shared one",
    )
    p.add_argument(
        "--key-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="session key (0600 file, `bht certs` writes session.key): every message is "
        "authenticated with a key derived from it for the session and sender",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="run without --key-file: messages are neither authenticated nor checked "
        "(any process that reaches the session can forge samples); logged as a warning",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


@dataclass
class LinkCounters:
    rejected: Counter = field(default_factory=Counter)
    accepted: int = 0
    peer_state: int = -1

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


class _Stop:
    """SIGINT/SIGTERM set a flag; the loop stops at the next tick boundary."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum: int | None = None

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum, _frame) -> None:
        self.signum = signum
        self.event.set()

    @property
    def code(self) -> int:
        return 0 if self.signum is None else 128 + self.signum


def _log(args, msg: str) -> None:
    if not getattr(args, "quiet", False):
        write_line(msg)


def write_line(msg: str) -> None:
    """One line to stderr in a single write: the two stations of `bht demo` share the terminal,
    and print's separate write of the newline let their lines run into each other."""
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def _rt_priority(text: str) -> int:
    """--rt-priority: 0 (off) or a Linux SCHED_FIFO priority 1-99."""
    try:
        n = int(text)
    except ValueError:
        n = -1
    if not 0 <= n <= 99:
        raise argparse.ArgumentTypeError(f"must be an integer 0-99 (0: off), got {text!r}")
    return n


def wire_keys(
    role: str, args: argparse.Namespace
) -> tuple[auth.SenderKey | None, auth.SenderKey | None]:
    """(own sending key, the peer's key) from --key-file, or (None, None) with --insecure."""
    if args.key_file is None:
        if not args.insecure:
            raise BhtError(
                "no --key-file: refusing to run unauthenticated (give a session key file, "
                "e.g. from `bht certs`, or --insecure to run without authentication)"
            )
        write_line(
            f"bht {role}: WARNING: --insecure: wire messages are NOT authenticated; any process "
            "that reaches this Zenoh session can forge, replay or inject samples"
        )
        return None, None
    if args.insecure:
        raise BhtError("--key-file and --insecure exclude each other")
    session_key = read_key_file(args.key_file)
    peer = "slave" if role == "console" else "console"
    wire.validate_session(args.session)
    return (
        auth.SenderKey(auth.sender_key(session_key, args.session, role)),
        auth.SenderKey(auth.sender_key(session_key, args.session, peer)),
    )


def run_station(role: str, args: argparse.Namespace) -> int:
    """Process main of one station (see the module docstring)."""
    if args.out is not None:  # checked first: the results are written only when the run ends
        check_output_dir(args.out, "--out")
    if args.save is not None:
        output_file(args.save, "--save")
    keys = wire_keys(role, args)  # then the key, before anything is created
    if args.out is not None:
        output_dir(args.out, "--out")
    stop = _Stop()
    stop.install()
    tune_process_for_realtime()
    from bht.transport import StationTransport, make_config
    from sim.scenario import build_console, build_slave, load_config

    cfg = load_config(args.config, args.overrides)
    duration = cfg.duration_s if args.duration is None else args.duration
    check_duration(duration)
    station, device = (build_console if role == "console" else build_slave)(cfg)
    zcfg = make_config(role, args.zenoh_config, args.zenoh_listen, args.zenoh_connect)
    tag = f"bht {role}[{os.getpid()}]"
    result: dict = {
        "role": role,
        "pid": os.getpid(),
        "session": args.session,
        "config": args.config,
        "overrides": list(args.overrides),
        "dt": cfg.dt,
        "duration_s": duration,
        "station_id": args.station_id,
        "peer_id": args.peer_id,
        "spin_wait": args.spin_wait,
        "authenticated": keys[0] is not None,
    }
    run: _Run | None = None
    sink = _open_sink(role, args, station, device) if (args.connect or args.save) else None
    # After the logger process is started (it must not inherit it) and before Zenoh starts its
    # threads (they must): a receive thread holding the GIL must not be preempted by other load.
    result["rt_policy"] = raise_thread_priority(args.rt_priority)
    try:
        with StationTransport(role, args.session, zcfg) as tp:
            _log(args, f"{tag}: session {args.session!r} open; waiting for the peer")
            if args.wait_peer > 0 and not tp.wait_for_peer(args.wait_peer, stop.event):
                if stop.event.is_set():
                    result["stopped_by"] = signal.Signals(stop.signum).name
                    return stop.code
                _log(args, f"{tag}: error: no peer within {args.wait_peer:g} s")
                result["stopped_by"] = "no peer"
                return 3
            run = _Run(role, args, cfg, station, device, tp, stop.event, sink, keys)
            _log(args, f"{tag}: running {duration:g} s at {1 / cfg.dt:g} Hz")
            run.loop(int(round(duration / cfg.dt)))
            stopped = "duration" if stop.signum is None else signal.Signals(stop.signum).name
            result["stopped_by"] = stopped
            result.update(run.summary(tp))
            if role == "console":
                hw = getattr(device, "hold_window", None)
                result["hold_window"] = None if hw is None else [float(hw[0]), float(hw[1])]
        return stop.code
    except BaseException as exc:
        result["error"] = repr(exc)
        raise
    finally:
        if sink is not None:
            result["rerun"] = sink.close()
        if "loop" in result:
            _log(args, f"{tag}: {_one_line(result)}")
        if args.out is not None:
            _write_out(args.out, role, result, run)


def _one_line(r: dict) -> str:
    lp, lk = r["loop"], r["link"]
    return (
        f"{lp['cycles']} cycles, {lp['deadline_misses']} deadline misses, jitter p99 "
        f"{lp['period_jitter_p99_us']:.0f} us; latency p50/p99 {lk['latency_p50_us']:.0f}/"
        f"{lk['latency_p99_us']:.0f} us; sent {lk['messages_sent']}, received "
        f"{lk['messages_received']}, rejected {lk['rejected_total']}"
    )


class _Run:
    """The control loop of one station and everything it records."""

    def __init__(
        self, role, args, cfg, station, device, tp, stop: threading.Event, sink, keys=(None, None)
    ) -> None:
        self.role, self.args, self.cfg = role, args, cfg
        self.station, self.device, self.tp, self.stop = station, device, tp, stop
        self.sink = sink
        self.dt = cfg.dt
        if role == "console":
            self.decode, self.encode = wire.decode_slave, wire.encode_master
        else:
            self.decode, self.encode = wire.decode_master, wire.encode_slave
        self.filter = LinkFilter(LinkBounds.of(station.safety))
        # this run's wire epoch: a receiver rejects the messages of earlier runs (replay) and
        # takes a restarted peer's new epoch once consecutive samples confirm it
        self.wire_epoch = secrets.randbits(64) or 1
        self.key, self.peer_key = keys  # sender keys (None, None: --insecure)
        self.counters = LinkCounters()
        # --spin-wait: spin the whole period (a tick after a sleep runs 1.7-2.3x slower)
        self.ticker = Ticker(cfg.dt, spin_s=cfg.dt) if args.spin_wait else Ticker(cfg.dt)
        self.layout = Layout([*station.layout.fields, *LINK_FIELDS])
        self.n_station = station.layout.width
        self.row = self.layout.row()
        self.table: np.ndarray = np.empty((0, station.layout.width))
        self.link: np.ndarray = np.empty((0, LINK_LAYOUT.width))
        self.epoch = float("nan")
        self.state_seq = 0
        self._peer_alive = False
        self._logged: dict[str, float] = {}  # reason -> last log time [s]
        self._logged_count: dict[str, int] = {}
        self.peer_losses = 0
        self.commands: list[str] = []

    def loop(self, n: int) -> None:
        self.table = np.full((n, self.n_station), np.nan)
        self.link = np.full((n, LINK_LAYOUT.width), np.nan)
        tp, st, dev, tk, row = self.tp, self.station, self.device, self.ticker, self.row
        nst = self.n_station
        sample_scene = SceneSampler(self.role, dev)
        gc.collect()
        gc.freeze()  # setup objects leave the collector's view: collections stay short
        self.epoch = tk.start()
        if self.sink is not None:
            self.sink.set_epoch(self.epoch)
        done = 0
        for k in range(n):
            if self.stop.is_set():
                break
            now = tk.wait()
            sample, lat = self._receive()
            self._supervise_peer()
            reading = dev.read()
            tau, out, srow = st.step(now, reading, sample)
            tp.publish(self.encode(out, self.args.station_id, self.wire_epoch, self.key))
            dev.write(tau)
            if k % STATE_PERIOD_TICKS == 0:
                self._announce(now, out.state)
            work = tk.clock() - now
            self.table[k] = srow
            lr = self.link[k]
            lr[0] = now
            lr[1] = 1.0 if tp.watch.alive else 0.0
            lr[2] = lat * 1e3
            lr[3] = self.counters.rejected_total
            lr[4] = self.counters.peer_state
            lr[5] = tk.last_lateness * 1e6
            lr[6] = work * 1e6
            if self.sink is not None:
                row[:nst] = srow
                row[nst:] = lr[1:]
                scene = sample_scene() if k % SCENE_PERIOD_TICKS == 0 else None
                self.sink.push(now, row, scene)
            tk.done()
            done = k + 1
        gc.unfreeze()
        self.table, self.link = self.table[:done], self.link[:done]

    def _receive(self):
        got = self.tp.sample_in.take()
        self._receive_state()
        if got is None:
            return None, math.nan
        buf, t_recv = got
        try:
            sample = self.decode(buf, self.args.peer_id, key=self.peer_key)
            self.filter.check(wire.epoch_of(buf), sample.seq, sample.t_send, t_recv)
        except wire.WireError as exc:
            self._reject(exc, t_recv)
            return None, math.nan
        self.counters.accepted += 1
        return sample, t_recv - sample.t_send

    def _reject(self, exc: wire.WireError, now: float) -> None:
        """Count a rejected message by reason; log it at most once per second per reason."""
        c = self.counters
        c.rejected[exc.reason] += 1
        if now - self._logged.get(exc.reason, -math.inf) >= 1.0:
            n = c.rejected[exc.reason] - self._logged_count.get(exc.reason, 0)
            self._logged[exc.reason], self._logged_count[exc.reason] = now, c.rejected[exc.reason]
            # a warning, not progress: printed even with --quiet
            write_line(f"bht {self.role}: rejected {n} message(s) ({exc.reason}): {exc}")

    def _supervise_peer(self) -> None:
        """Liveliness loss (peer killed) -> the station treats the link as stale at once;
        operator commands (pedal / buttons) -> engage, clutch, reset."""
        alive = self.tp.watch.alive
        if self._peer_alive and not alive:
            self.station.peer_lost()
            self.peer_losses += 1
        self._peer_alive = alive
        got = self.tp.operator_in.take()
        if got is None:
            return
        try:
            cmd = wire.decode_operator(got[0], self.role)
        except wire.WireError as exc:
            self._reject(exc, got[1])
            return
        getattr(self.station, cmd)()
        self.commands.append(cmd)
        if cmd == "engage" and getattr(self.station, "presence", None) is False:
            _log(
                self.args, "engage refused: the hand-presence sensor reports no hand on the handle"
            )

    def _receive_state(self) -> None:
        got = self.tp.state_in.take()
        if got is None:
            return
        try:
            msg = wire.decode_state(got[0], self.tp.peer, self.args.peer_id, self.peer_key)
        except wire.WireError as exc:
            self._reject(exc, got[1])
            return
        self.counters.peer_state = int(msg.state)

    def _announce(self, now: float, state: OperatingState) -> None:
        self.state_seq += 1
        self.tp.publish_state(
            wire.encode_state(
                self.state_seq, now, state, self.args.station_id, self.wire_epoch, self.key
            )
        )

    def summary(self, tp) -> dict:
        stats = self.ticker.stats()
        lat = self.link[:, 2] if self.link.size else np.zeros(0)
        lat = lat[np.isfinite(lat)] * 1e3  # [us]
        pct = (lambda q: float(np.percentile(lat, q))) if lat.size else (lambda q: math.nan)
        c = self.counters
        out = {
            "epoch": self.epoch,
            "wire_epoch": f"{self.wire_epoch:#018x}",
            "loop": stats.to_dict(),
            "link": {
                "latency_p50_us": pct(50),
                "latency_p99_us": pct(99),
                "latency_max_us": float(lat.max()) if lat.size else math.nan,
                "messages_sent": tp.sent,
                "messages_received": tp.sample_in.received,
                "messages_accepted": c.accepted,
                "messages_overwritten": tp.sample_in.overwritten,
                "seq_gaps": self.filter.gaps,
                "streams_adopted": self.filter.adopted,
                "rejected_total": c.rejected_total,
                "rejected": dict(c.rejected),
                "peer_alive_at_end": tp.watch.alive,
                "peer_liveliness_changes": tp.watch.changes,
                "peer_losses": self.peer_losses,
                "operator_commands": list(self.commands),
                "link_up_fraction": float(np.mean(self.link[:, 1])) if self.link.size else 0.0,
            },  # fmt: skip
            "station": _station_summary(self.station, self.table),
            "fields": self.station.layout.names(),
            "link_fields": LINK_LAYOUT.names(),
        }
        return out


def _station_summary(station, table: np.ndarray) -> dict:
    """Safety counters of the station and the share of ticks spent in each operating state."""
    out = {k: getattr(station, k) for k in ("link_losses", "alarm_events") if hasattr(station, k)}
    out["final_state"] = OperatingState(int(station.state)).name
    if "state" in station.layout.slices and len(table):
        states = station.layout.get(table, "state")[:, 0]
        out["state_fraction"] = {
            OperatingState(int(v)).name: float(np.mean(states == v)) for v in np.unique(states)
        }
    return out


def _open_sink(role: str, args, station, device):
    from bht.rerun_sink import TelemetrySink

    offsets = {}
    if role == "slave":
        reg = np.asarray(station.registration)
        offsets = {"x_s": reg, "x_imp_s": reg, "kp_x_m": reg}
    scene = SceneSampler(role, device).layout
    sink = TelemetrySink(
        args.session, role, [*station.layout.fields, *LINK_FIELDS],
        recording_id=args.recording_id or str(uuid.uuid4()), connect=args.connect,
        save=args.save, send_blueprint=role == "console", offsets=offsets, scene=scene,
    )  # fmt: skip
    if not sink.wait_ready():
        sink.close()
        raise BhtError(f"the Rerun logger process of the {role} did not start")
    return sink


class SceneSampler:
    """The 3-D scene (line strips of the robot links and the tissue surface) from a MuJoCo device.

    The kinematic-tree walk and the name look-ups happen once here; a call copies the points by
    precomputed indices into one flat buffer (a few µs on the control thread, where building the
    scene by names cost about 150 µs every SCENE_PERIOD_TICKS). `layout` is (entity, points) per
    strip, in the order of the flat buffer. A device without MuJoCo data has no scene.
    """

    def __init__(self, role: str, device) -> None:
        from sim.robots import MASTER, SLAVE

        model, data = getattr(device, "model", None), getattr(device, "data", None)
        self.layout: list[tuple[str, int]] = []
        if model is None or data is None:
            return
        spec = MASTER if role == "console" else SLAVE
        self._site = model.site(spec.ee_site).id
        bodies, b = [], int(model.site_bodyid[self._site])
        while b > 0:
            bodies.append(b)
            b = int(model.body_parentid[b])
        self._bodies = np.array(bodies[::-1], dtype=int)  # root to tip
        self._xpos, self._site_xpos = data.xpos, data.site_xpos  # views (never move)
        n_arm = len(bodies) + 1  # the bodies' origins, then the site
        self._offset = MASTER_OFFSET if role == "console" else np.zeros(3)
        self._surface = getattr(device, "tissue_surface_x", None) if role == "slave" else None
        self.layout = [("world/master" if role == "console" else "world/slave", n_arm)]
        if self._surface is not None:
            self.layout.append(("world/tissue", 5))
        self._flat = np.empty(3 * sum(n for _, n in self.layout))
        self._arm = self._flat[: 3 * n_arm].reshape(n_arm, 3)
        self._tissue = self._flat[3 * n_arm :].reshape(-1, 3)

    def __call__(self) -> np.ndarray | None:
        if not self.layout:
            return None
        arm = self._arm
        arm[:-1] = self._xpos[self._bodies]
        arm[-1] = self._site_xpos[self._site]
        arm += self._offset
        if self._surface is not None:
            sx, y0, h = self._surface(), float(self._site_xpos[self._site, 1]), 0.04
            self._tissue[:] = [
                [sx, y0 - h, -h], [sx, y0 + h, -h], [sx, y0 + h, h], [sx, y0 - h, h], [sx, y0 - h, -h]
            ]  # fmt: skip
        return self._flat


def _write_out(out: Path, role: str, result: dict, run: _Run | None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    if run is not None:
        np.save(out / f"{role}.npy", run.table)
        np.save(out / f"{role}_link.npy", run.link)
    (out / f"{role}.json").write_text(json.dumps(_jsonable(result), indent=2) + "\n")


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, (np.floating, np.integer)):
        return _jsonable(x.item())
    return x


def main_console(argv: list[str] | None = None) -> int:
    """Entry point of `bht-console`."""
    return _main("console", argv)


def main_slave(argv: list[str] | None = None) -> int:
    """Entry point of `bht-slave`."""
    return _main("slave", argv)


def _main(role: str, argv) -> int:
    from bht.cli import OneLineParser, report_errors

    p = OneLineParser(prog=f"bht-{role}", description=__doc__.split("\n")[0])
    add_station_arguments(p, role)
    args = p.parse_args(argv)
    return report_errors(f"bht-{role}", lambda: run_station(role, args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(_main(sys.argv[1], sys.argv[2:]))
