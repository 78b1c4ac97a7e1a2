"""`bht console` and `bht slave`: one station per process, 1 kHz over Zenoh, telemetry to Rerun.

    bht console (--key-file FILE | --insecure) [--config table1] [--set k=v ...] [--duration S]
                [--session NAME] [--zenoh-config FILE] [--connect URL] [--save FILE.rrd]
                [--recording-id ID] [--out DIR] [--device NAME]
                [--record-input FILE] [--device replay --input FILE]   (console only)
    bht slave   (the same options)

Every wire message is authenticated (common.auth) with keys derived from the session key file;
without one a station refuses to start unless --insecure is given (logged as a warning).

Each process builds its station and simulated device with sim.scenario (the same classes the
lockstep runner steps), declares its Zenoh publishers, subscribers and liveliness token, waits
for the peer's token (`--wait-peer`), then runs the loop of runtime.realtime at 1/dt on absolute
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
import dataclasses
import gc
import json
import math
import os
import secrets
import signal
import sys
import threading
import uuid
from pathlib import Path

import numpy as np

from bht.cliutil import RECORDING_ID_ENV, OneLineParser, report_errors, write_line
from bht.configio import add_override_argument, check_duration
from bht.keys import read_key_file
from bht.paths import check_output_dir, output_dir, output_file
from common import auth, linkmodel, wire
from common.errors import BhtError
from console.role import CONSOLE
from runtime.devices import resolve as resolve_device
from runtime.loop import LINK_FIELDS, LINK_LAYOUT, StationLoop
from runtime.realtime import Ticker, raise_thread_priority, tune_process_for_realtime
from runtime.rerun_sink import TelemetrySink, viewer_reachable
from runtime.transport import EmulatedLink
from sim.scene import SceneSampler
from slave_station.role import SLAVE

ROLES = {"console": CONSOLE, "slave": SLAVE}
DEFAULT_IDS = {r: spec.station_id for r, spec in ROLES.items()}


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
        "--zenoh-samples-config",
        type=Path,
        default=None,
        metavar="FILE",
        help="a second Zenoh config for the 1 kHz sample keys only, e.g. a UDP link through the "
        "router (`bht certs --sample-link udp`, docs/deploy.md); default: the one session",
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
        help="shared Rerun recording id (give both stations the same one; the environment "
        f"variable {RECORDING_ID_ENV} does the same off the command line, which other local "
        "users can read)",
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
        "back-to-back (a tick after a sleep is slower: scripts/tick_wake_cost.py, "
        "docs/benchmarks.md) but one core 100%% busy; for a core reserved for the station "
        "(isolcpus), not a shared one",
    )
    p.add_argument(
        "--device",
        default="sim",
        help="the device this station drives: a name registered under the entry points of group "
        "bht.devices (built in: sim, the MuJoCo robot of sim/; for the console also replay, "
        "viewer, spacemouse, spacemouse-position, geomagic, forcedimension) or module:factory "
        "(docs/devices.md; default sim)",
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
        help="run without --key-file: messages and operator commands are neither authenticated "
        "nor checked (any process that reaches the session can forge samples or press the "
        "pedal); logged as a warning",
    )
    if role == "console":
        p.add_argument(
            "--record-input",
            type=Path,
            default=None,
            metavar="FILE",
            help="save the surgeon force and presence the console received, once per period, "
            "to FILE (.npz, sim.replay; replay it with --device replay --input FILE)",
        )
        p.add_argument(
            "--input",
            type=Path,
            default=None,
            metavar="FILE",
            help="with --device replay: the recorded surgeon input to replay",
        )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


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


def _rt_priority(text: str) -> int:
    """--rt-priority: 0 (off) or a Linux SCHED_FIFO priority 1-99."""
    try:
        n = int(text)
    except ValueError:
        n = -1
    if not 0 <= n <= 99:
        raise argparse.ArgumentTypeError(f"must be an integer 0-99 (0: off), got {text!r}")
    return n


Keys = tuple[
    auth.SenderKey | None, auth.SenderKey | None, auth.SenderKey | None, auth.Signer | None
]


def wire_keys(role: str, args: argparse.Namespace) -> Keys:
    """(own sending key, the peer's key, the key of this station's operator commands, its
    operating_state's Ed25519 signer) from --key-file, or four Nones with --insecure."""
    if args.key_file is None:
        if not args.insecure:
            raise BhtError(
                "no --key-file: refusing to run unauthenticated (give a session key file, "
                "e.g. from `bht certs`, or --insecure to run without authentication)"
            )
        write_line(
            f"bht {role}: WARNING: --insecure: wire messages are NOT authenticated; any process "
            "that reaches this Zenoh session can forge, replay or inject samples and operator "
            "commands"
        )
        return None, None, None, None
    if args.insecure:
        raise BhtError("--key-file and --insecure exclude each other")
    session_key = read_key_file(args.key_file)
    peer = ROLES[role].peer
    wire.validate_session(args.session)
    return (
        auth.SenderKey(auth.sender_key(session_key, args.session, role)),
        auth.SenderKey(auth.sender_key(session_key, args.session, peer)),
        auth.SenderKey(auth.sender_key(session_key, args.session, wire.operator_role(role))),
        auth.Signer(auth.signing_seed(session_key, role), args.session, role),
    )


def run_station(role: str, args: argparse.Namespace) -> int:
    """Process main of one station (see the module docstring)."""
    if args.out is not None:  # checked first: the results are written only when the run ends
        check_output_dir(args.out, "--out")
    if args.save is not None:
        output_file(args.save, "--save")
    record = getattr(args, "record_input", None)
    if record is not None:
        output_file(record, "--record-input")
    overrides = [*args.overrides, *_replay_override(args)]
    keys = wire_keys(role, args)  # then the key, before anything is created
    if args.out is not None:
        output_dir(args.out, "--out")
    stop = _Stop()
    stop.install()
    tune_process_for_realtime()
    # heavy (Zenoh, MuJoCo, Pinocchio): imported only once a station is really started
    from runtime.zenoh_transport import StationTransport, make_config
    from sim.scenario import build_station, load_config

    make_device = resolve_device(args.device)
    cfg = load_config(args.config, overrides)
    duration = cfg.duration_s if args.duration is None else args.duration
    check_duration(duration)
    device = make_device(role, cfg)
    if record is not None:
        from sim.replay import InputRecorder

        device = InputRecorder(device, cfg.dt, cfg.scenario, cfg.seed)
    station = build_station(role, cfg, device)
    zcfg = make_config(role, args.zenoh_config, args.zenoh_listen, args.zenoh_connect)
    samples = args.zenoh_samples_config
    scfg = None if samples is None else make_config(role, samples)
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
        "device": {"name": args.device},
        "authenticated": keys[0] is not None,
    }
    run: _Run | None = None
    connect = live_view(role, args.connect, args.save)
    sink = _open_sink(role, args, connect, station, device) if (connect or args.save) else None
    # After the logger process is started (it must not inherit it) and before Zenoh starts its
    # threads (they must): a receive thread holding the GIL must not be preempted by other load.
    result["rt_policy"] = raise_thread_priority(args.rt_priority)
    try:
        with StationTransport(role, args.session, zcfg, scfg) as tp:
            link = emulated_link(role, cfg)
            if link is not None:
                tp.emulate_link(link)
                result["link_emulated"] = dataclasses.asdict(link.params)
                _log(args, f"{tag}: {describe_link(role, link)}")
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
            run.run(int(round(duration / cfg.dt)))
            stopped = "duration" if stop.signum is None else signal.Signals(stop.signum).name
            result["stopped_by"] = stopped
            result.update(run.summary())
            if link is not None:
                result["link_emulated"]["lost"] = link.lost
            if hasattr(device, "summary"):
                result["device"].update(device.summary())
        return stop.code
    except BaseException as exc:
        result["error"] = repr(exc)
        raise
    finally:
        if sink is not None:
            result["rerun"] = sink.close()
        if record is not None:
            device.save(record)
        close = getattr(device, "close", None)  # a device with a window or an SDK session
        if callable(close):
            close()
        if "loop" in result:
            _log(args, f"{tag}: {_one_line(result)}")
        if args.out is not None:
            _write_out(args.out, role, result, run)


def _replay_override(args: argparse.Namespace) -> list[str]:
    """--device replay --input FILE is the simulated master with surgeon.replay=FILE."""
    given = getattr(args, "input", None)
    if args.device != "replay":
        if given is not None:
            raise BhtError("--input FILE is for --device replay")
        return []
    if given is None:
        raise BhtError("--device replay needs --input FILE (a file from --record-input)")
    return [f"surgeon.replay={given}"]


def _one_line(r: dict) -> str:
    lp, lk = r["loop"], r["link"]
    return (
        f"{lp['cycles']} cycles, {lp['deadline_misses']} deadline misses, jitter p99 "
        f"{lp['period_jitter_p99_us']:.0f} us; latency p50/p99 {lk['latency_p50_us']:.0f}/"
        f"{lk['latency_p99_us']:.0f} us; sent {lk['messages_sent']}, received "
        f"{lk['messages_received']}, rejected {lk['rejected_total']}"
    )


class _Run:
    """The station's StationLoop paced by the real-time Ticker, and what the process reports."""

    def __init__(
        self, role, args, cfg, station, device, tp, stop: threading.Event, sink, keys=(None,) * 4
    ) -> None:
        self.spec, self.args, self.tp, self.stop = ROLES[role], args, tp, stop
        self.keys = keys  # (own sender key, the peer's, the operator's, signer), Nones: --insecure
        self.station, self.device, self.sink = station, device, sink
        # --spin-wait: spin the whole period instead of sleeping (docs/benchmarks.md)
        self.ticker = Ticker(cfg.dt, spin_s=cfg.dt) if args.spin_wait else Ticker(cfg.dt)
        self.epoch = float("nan")
        self.loop: StationLoop | None = None

    def run(self, n: int) -> None:
        tk, stop = self.ticker, self.stop
        self.loop = loop = StationLoop(
            self.spec, self.station, self.device, self.tp, n,
            station_id=self.args.station_id, peer_id=self.args.peer_id, clock=tk.clock,
            key=self.keys[0], peer_key=self.keys[1], operator_key=self.keys[2], signer=self.keys[3],
            sink=self.sink, scene=SceneSampler(self.spec.name, self.device) if self.sink else None,
            warn=write_line, info=lambda m: _log(self.args, m),
        )  # fmt: skip
        attach = getattr(self.device, "attach", None)  # a device with keys (--device viewer)
        if callable(attach):
            attach(loop, local_operator(self.tp, loop, self.keys[2], tk.clock))
        gc.collect()
        gc.freeze()  # setup objects leave the collector's view: collections stay short
        self.epoch = tk.start()
        if self.sink is not None:
            self.sink.set_epoch(self.epoch)
        tick = loop.tick
        for k in range(n):
            if stop.is_set():
                break
            now = tk.wait()
            tick(k, now, tk.last_lateness)
            tk.done()
        gc.unfreeze()

    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        if self.loop is None:
            return np.empty((0, self.spec.layout.width)), np.empty((0, LINK_LAYOUT.width))
        return self.loop.tables()

    def summary(self) -> dict:
        assert self.loop is not None
        link = self.loop.link_summary()
        link["peer_liveliness_changes"] = self.tp.watch.changes
        return {
            "epoch": self.epoch,
            "wire_epoch": f"{self.loop.wire_epoch:#018x}",
            "loop": self.ticker.stats().to_dict(),
            "link": link,
            "station": self.loop.station_summary(),
            "fields": self.spec.layout.names(),
            "link_fields": LINK_LAYOUT.names(),
            **self.spec.summary_extras(self.station, self.device),
        }


def local_operator(tp, loop: StationLoop, key: auth.SenderKey | None, clock):  # type: ignore[no-untyped-def]
    """send(kind): an operator command from this process (a viewer's key) into the station's
    command queue, as `bht operator` would send it (one sender epoch per press)."""

    def send(kind: str) -> None:
        t = clock()
        epoch = secrets.randbits(64) or 1
        cmd = wire.encode_operator(
            kind, loop.role.name, 1, t, loop.station_id, epoch, loop.wire_epoch, key
        )
        tp.operator_in.put(cmd, t)

    return send


def emulated_link(role: str, cfg) -> EmulatedLink | None:  # type: ignore[no-untyped-def]
    """The link model of cfg's `link.*` on this station's receive direction (peer -> role),
    seeded as the lockstep simulation seeds it; None when the config asks for no delay or
    impairment (the real link as it is)."""
    p = cfg.link.params()
    if p.delay_ms <= 0.0 and not p.impaired:
        return None
    to_slave, to_console = linkmodel.pair(p, cfg.seed)  # the lockstep's streams, one per way
    return EmulatedLink(to_slave if role == "slave" else to_console)


def describe_link(role: str, link: EmulatedLink) -> str:
    p = link.params
    loss = f", loss {100 * p.loss:g} %" + (f" in bursts of {p.burst_len:g}" if p.bursty else "")
    return (
        f"emulating link.* on what it receives from the {ROLES[role].peer}: "
        f"{p.delay_ms:g} ms ± {p.jitter_ms:g} ms one way{loss if p.loss else ''} (on top of "
        "the real link's latency)"
    )


def live_view(role: str, connect: str | None, save) -> str | None:  # type: ignore[no-untyped-def]
    """--connect if a Rerun viewer answers there; else one warning and None: the station runs
    without the live view (and without a logger process at all when nothing is saved either)
    rather than retrying for the whole run and waiting for the flush at its end."""
    if connect and not viewer_reachable(connect):
        keep = f"; --save {save} still records" if save is not None else ""
        write_line(
            f"bht {role}: WARNING: no Rerun viewer answers at {connect}: running without the live "
            f"view (start `bht viewer` first, or leave out --connect){keep}"
        )
        return None
    return connect


def _open_sink(role: str, args, connect: str | None, station, device):
    spec = ROLES[role]
    sink = TelemetrySink(
        args.session, role, [*spec.layout.fields, *LINK_FIELDS],
        recording_id=args.recording_id or os.environ.get(RECORDING_ID_ENV) or str(uuid.uuid4()),
        connect=connect,
        save=args.save, send_blueprint=spec.send_blueprint, offsets=spec.sink_offsets(station),
        scene=SceneSampler(role, device).layout,
    )  # fmt: skip
    if not sink.wait_ready():
        sink.close()
        raise BhtError(f"the Rerun logger process of the {role} did not start")
    return sink


def _write_out(out: Path, role: str, result: dict, run: _Run | None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    if run is not None:
        table, link = run.tables()
        np.save(out / f"{role}.npy", table)
        np.save(out / f"{role}_link.npy", link)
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
    p = OneLineParser(prog=f"bht-{role}", description=__doc__.split("\n")[0])
    add_station_arguments(p, role)
    args = p.parse_args(argv)
    return report_errors(f"bht-{role}", lambda: run_station(role, args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(_main(sys.argv[1], sys.argv[2:]))
