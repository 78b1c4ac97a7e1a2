"""`bht demo` (the main job), `bht viewer` and `bht router`.

    bht demo [--duration S] [--out DIR] [--viewer] [--config table1] [--set k=v ...] [--lockstep]
    bht viewer [--port 9876]
    bht router [--zenoh-config FILE] [--listen ENDPOINT]

`bht demo` starts the console and the slave station as two processes (`python -m bht.cli console`
and `... slave`, separate PIDs) on free loopback ports, with one Rerun recording id and one
ephemeral session key (bht.keys, removed when the demo ends) for both; with
--viewer (and a display) it first starts the Rerun viewer on loopback and both stations stream to
it. It waits for both, stops them cleanly (SIGTERM, bounded waits, SIGKILL as a last resort) on
SIGINT/SIGTERM or when one fails, merges the two stations' .rrd files into DIR/recording.rrd
(`rerun rrd optimize`: merges and compacts), aligns the two telemetry tables on the shared
monotonic clock (`align_tables`), computes the experiment metrics (sim.metrics) from the live run
and writes DIR/summary.json:

    {<metrics of sim.metrics.compute_metrics>, "console": {loop + link stats}, "slave": {...},
     "recording": {...}, "lockstep": {...} (with --lockstep)}
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import zenoh

from bht.cliutil import RECORDING_ID_ENV, write_line
from bht.configio import add_override_argument, check_duration
from bht.experiment import NO_HOLD
from bht.keys import write_key_file
from bht.paths import output_dir
from bht.procs import free_ports, rerun_exe
from common.errors import BhtError, ConfigError
from runtime.realtime import raise_thread_priority, tune_process_for_realtime
from runtime.zenoh_transport import ROUTER_DEFAULT, open_session, zenoh_message

# sim (MuJoCo, Pinocchio) is imported in the functions that run or score a scenario: `bht router`
# lives in this module too and starts without them.

ROLES = ("console", "slave")
LOOP_KEYS = ("cycles", "deadline_misses", "period_jitter_p50_us", "period_jitter_p99_us")
LINK_KEYS = ("latency_p50_us", "latency_p99_us", "messages_sent", "messages_received")
STOP_GRACE_S = 15.0  # a station gets this long to flush and exit after SIGTERM


# ----------------------------------------------------------------------------------------- demo


def add_demo_arguments(p: argparse.ArgumentParser):
    p.add_argument("--duration", type=float, default=40.0, help="run time [s] (default 40)")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument("--viewer", action="store_true", help="start the Rerun viewer (needs a display)")
    p.add_argument(
        "--connect",
        default=None,
        metavar="URL",
        help="stream to a Rerun viewer already running at URL",
    )
    p.add_argument(
        "--config",
        "--scenario",
        dest="config",
        default="table1",
        help="scenario name or TOML config (default table1)",
    )
    add_override_argument(p)
    p.add_argument("--session", default=None, help="Zenoh session name (default demo<pid>)")
    p.add_argument(
        "--ports",
        type=int,
        nargs=2,
        default=None,
        metavar=("CONSOLE", "SLAVE"),
        help="loopback TCP ports the stations listen on (default: two free ones)",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="also run the lockstep simulation and report both sets of metrics",
    )
    p.add_argument(
        "--spin-wait",
        action="store_true",
        help="both stations busy-wait their whole control period (bht console --spin-wait): "
        "tick work as fast as back-to-back, one core each 100%% busy (docs/benchmarks.md)",
    )
    p.add_argument("--json", action="store_true", help="print summary.json instead of text")
    return run_demo


class _Children:
    """The station processes of a demo, stopped on every exit path."""

    def __init__(self) -> None:
        self.procs: dict[str, subprocess.Popen] = {}

    def start(
        self, role: str, cmd: list[str], env: dict[str, str] | None = None
    ) -> subprocess.Popen:
        self.procs[role] = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, env=env)
        return self.procs[role]

    def running(self) -> list[str]:
        return [r for r, p in self.procs.items() if p.poll() is None]

    def stop(self, grace_s: float = STOP_GRACE_S) -> None:
        for role in self.running():
            self.procs[role].send_signal(signal.SIGTERM)
        end = time.monotonic() + grace_s
        for p in self.procs.values():
            try:
                p.wait(max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def run_demo(args: argparse.Namespace) -> int:
    check_duration(args.duration)
    from sim.scenario import load_config

    load_config(args.config, args.overrides)  # a bad key or value fails here, in one line
    out: Path = output_dir(args.out, "--out")
    for stale in ("console.rrd", "slave.rrd", "recording.rrd", "summary.json"):
        (out / stale).unlink(missing_ok=True)
    session = args.session or f"demo{os.getpid()}"
    recording_id = str(uuid.uuid4())
    stop = threading.Event()
    got_signal: list[int] = []

    def on_signal(signum, _frame):
        got_signal.append(signum)
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    children, viewer = _Children(), None
    connect = args.connect
    # an ephemeral session key for this run, in a 0700 folder removed at the end
    key_dir = Path(tempfile.mkdtemp(prefix="bht-demo-key-"))
    try:
        key_file = write_key_file(key_dir / "session.key")
        if args.viewer:
            viewer, connect = _start_viewer_if_display(connect)
        ports = args.ports or free_ports(2)
        cmds = station_commands(args, session, out, key_file, connect, ports)
        env = station_env(recording_id)
        for role, cmd in cmds.items():
            proc = children.start(role, cmd, env)
            write_line(f"bht demo: started {role} (pid {proc.pid})")
        deadline = time.monotonic() + args.duration + 120.0
        failed = _wait(children, stop, deadline)
        if failed or stop.is_set():
            children.stop()
    finally:
        children.stop()
        shutil.rmtree(key_dir, ignore_errors=True)
        for s, h in old.items():
            signal.signal(s, h)
    codes = {r: p.returncode for r, p in children.procs.items()}
    summary = _summarise(args, out, session, recording_id, codes, viewer is not None)
    if viewer is not None:
        print(f"bht demo: the viewer (pid {viewer.pid}) stays open", file=sys.stderr)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary))
    if got_signal:
        return 128 + got_signal[0]
    bad = {r: c for r, c in codes.items() if c != 0}
    if bad:
        raise BhtError(f"station(s) failed: {bad} (see their messages above)")
    return 0


def station_env(recording_id: str) -> dict[str, str]:
    """The stations' environment: this one, with the shared Rerun recording id (in the
    environment, not on the command line, where any local user's `ps` reads it)."""
    return {**os.environ, RECORDING_ID_ENV: recording_id}


def station_commands(
    args: argparse.Namespace,
    session: str,
    out: Path,
    key_file: Path,
    connect: str | None,
    ports: tuple[int, int],
) -> dict[str, list[str]]:
    """The two station processes' command lines (`bht console`, `bht slave`): the demo's
    options, the session, its key file and recordings, and each station's Zenoh endpoints (the
    slave connects to the console's port); the recording id goes in station_env."""
    pc, ps = ports
    common = [
        "--duration", str(args.duration), "--session", session, "--config", args.config,
        "--out", str(out), "--wait-peer", "60",
        "--key-file", str(key_file),
    ]  # fmt: skip
    for item in args.overrides:
        common += ["--set", item]
    if connect:
        common += ["--connect", connect]
    if args.spin_wait:
        common.append("--spin-wait")
    endpoints = {
        "console": ["--zenoh-listen", f"tcp/127.0.0.1:{pc}"],
        "slave": ["--zenoh-listen", f"tcp/127.0.0.1:{ps}",
                  "--zenoh-connect", f"tcp/127.0.0.1:{pc}"],
    }  # fmt: skip
    head = [sys.executable, "-m", "bht.cli"]
    save = {role: ["--save", str(out / f"{role}.rrd")] for role in ROLES}
    return {role: [*head, role, *common, *endpoints[role], *save[role]] for role in ROLES}


def _wait(children: _Children, stop: threading.Event, deadline: float) -> bool:
    """Wait for both stations; True if one failed (then the other is stopped)."""
    while children.running():
        if stop.wait(0.1):
            return False
        for role, p in children.procs.items():
            if p.poll() not in (None, 0):
                write_line(f"bht demo: {role} exited with {p.returncode}; stopping the other")
                return True
        if time.monotonic() > deadline:
            write_line("bht demo: stations overran their time; stopping them")
            return True
    return False


def _start_viewer_if_display(connect: str | None):
    if connect:
        return None, connect
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print(
            "bht demo: no display; not starting a viewer (open DIR/recording.rrd later with "
            "`bht viewer DIR/recording.rrd`)",
            file=sys.stderr,
        )
        return None, None
    (port,) = free_ports(1)
    viewer = subprocess.Popen(
        [rerun_exe(), "--bind", "127.0.0.1", "--port", str(port)],
        stdin=subprocess.DEVNULL,
        start_new_session=True,
    )
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    _wait_port(port, 20.0)
    return viewer, url


def _wait_port(port: int, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)


def merge_recordings(parts: list[Path], dst: Path) -> dict:
    """Merge the stations' files into one with `rerun rrd optimize` (a merge that also compacts
    ~10 000 small chunks into ~100, so the viewer loads the file quickly); then verify it."""
    parts = [p for p in parts if p.exists()]
    info: dict = {"path": str(dst), "parts": [str(p) for p in parts]}
    if not parts:
        info["error"] = "no station wrote a recording"
        return info
    r = subprocess.run(
        [rerun_exe(), "rrd", "optimize", *map(str, parts), "-o", str(dst)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if r.returncode != 0:
        info["error"] = f"rrd optimize (merge) failed: {r.stderr.strip()[-500:]}"
        return info
    v = subprocess.run(
        [rerun_exe(), "rrd", "verify", str(dst)], capture_output=True, text=True, timeout=300
    )
    info["verified"] = v.returncode == 0
    if v.returncode == 0:
        for p in parts:
            p.unlink()
        info["parts"] = []
    return info


def align_tables(
    console: np.ndarray, console_epoch: float, slave: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Put the slave's rows on the console's ticks, in the console device's time.

    Both tables' column 0 is the stations' monotonic clock (one clock on one host). The console's
    tick k is at device time k*dt; for each console row in the stretch where both ran, the slave row
    taken is the newest one at or before it. Returns (console, slave) with equal lengths and column
    0 rewritten: console k*dt (its device time, the time of the surgeon's hold window), slave its
    own clock minus the console epoch.
    """
    tc, ts = console[:, 0], slave[:, 0]
    if len(tc) == 0 or len(ts) == 0:
        raise BhtError("a station recorded no ticks; nothing to align")
    keep = (tc >= ts[0]) & (tc <= ts[-1] + dt)
    idx = np.searchsorted(ts, tc[keep], side="right") - 1
    c = console[keep].copy()
    c[:, 0] = np.flatnonzero(keep) * dt
    s = slave[idx].copy()
    s[:, 0] = ts[idx] - console_epoch
    return c, s


def _summarise(
    args, out: Path, session: str, recording_id: str, codes: dict, live_viewer: bool
) -> dict:
    summary: dict = {}
    infos = {}
    for role in ROLES:
        f = out / f"{role}.json"
        infos[role] = json.loads(f.read_text()) if f.exists() else {}
    try:
        summary.update(_live_metrics(args, out, infos))
    except (BhtError, FileNotFoundError, ImportError, ValueError) as exc:
        summary["metrics_error"] = str(exc)
    for role in ROLES:
        info = infos[role]
        block = {k: info.get("loop", {}).get(k) for k in LOOP_KEYS}
        block.update({k: info.get("link", {}).get(k) for k in LINK_KEYS})
        block.update(
            {
                "pid": info.get("pid"),
                "exit_code": codes.get(role),
                "stopped_by": info.get("stopped_by"),
                "deadline_miss_fraction": _frac(info.get("loop", {})),
                "loop": info.get("loop"),
                "link": info.get("link"),
                "rerun": info.get("rerun"),
                "station": info.get("station"),
                "rt_policy": info.get("rt_policy"),
            }
        )
        summary[role] = block
    summary["recording"] = merge_recordings(
        [out / "console.rrd", out / "slave.rrd"], out / "recording.rrd"
    )
    summary["recording"].update({"recording_id": recording_id, "live_viewer": live_viewer})
    summary["session"] = session
    summary["duration_s"] = args.duration
    if args.lockstep:
        summary["lockstep"] = lockstep_metrics(args.config, args.overrides, args.duration)
    (out / "summary.json").write_text(json.dumps(_clean(summary), indent=2) + "\n")
    return _clean(summary)


def _frac(loop: dict) -> float | None:
    if not loop.get("cycles"):
        return None
    return loop["deadline_misses"] / loop["cycles"]


def _live_metrics(args, out: Path, infos: dict) -> dict:
    return live_metrics(out, args.config, args.overrides, args.duration, infos)


def live_metrics(
    out: Path, config: str, overrides: list[str], duration: float, infos: dict
) -> dict:
    """The paper's metrics (sim.metrics) of a live pair whose stations wrote their --out files
    (console.npy, slave.npy and their JSON stats, `infos`) into `out`, the tables aligned on the
    stations' clocks."""
    from sim.metrics import compute_metrics
    from sim.scenario import load_config

    cfg = load_config(config, [*overrides, f"duration_s={duration}"])
    for role in ROLES:
        if "epoch" not in infos[role]:
            raise BhtError(
                f"the {role} did not run its loop ({infos[role].get('error', 'no stats')})"
            )
    console = np.load(out / "console.npy")
    slave = np.load(out / "slave.npy")
    c, s = align_tables(console, infos["console"]["epoch"], slave, cfg.dt)
    hw = infos["console"].get("hold_window")
    hold = None if hw is None else (float(hw[0]), float(hw[1]))
    wall = float(console[-1, 0] - console[0, 0]) + cfg.dt  # the loop's own clock
    rtf = round(len(console) * cfg.dt / wall, 3) if wall > 0 else None
    return compute_metrics(
        cfg.scenario, cfg.heart.rate_bpm, cfg.scaling.k_f, c, s, hold, rtf, cfg.dt
    )


def add_metrics_arguments(p: argparse.ArgumentParser):
    p.add_argument(
        "dir", type=Path, metavar="DIR",
        help="the folder both stations wrote with --out DIR (console.npy/.json, slave.npy/.json)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    return run_metrics


def run_metrics(args: argparse.Namespace) -> int:
    """`bht metrics DIR`: the paper's metrics of a by-hand pair (both stations with --out DIR)."""
    infos = {}
    for role in ROLES:
        f = args.dir / f"{role}.json"
        if not f.is_file():
            raise BhtError(f"{f} not found: run both stations with --out {args.dir}")
        infos[role] = json.loads(f.read_text())
    c = infos["console"]
    m = _clean(live_metrics(args.dir, c["config"], c["overrides"], c["duration_s"], infos))
    (args.dir / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    if args.json:
        print(json.dumps(m, indent=2))
        return 0
    shown = {k: v for k, v in m.items() if v is not None}
    for k, v in shown.items():
        print(f"{k:36s} {v:.4g}" if isinstance(v, float) else f"{k:36s} {v}")
    if m.get("hf_attenuation_db") is None:
        print(f"n/a: {NO_HOLD}")
    print(f"written to {args.dir / 'metrics.json'}")
    return 0


def lockstep_metrics(config: str, overrides: list[str], duration: float) -> dict:
    """The same scenario and duration in the lockstep runner (one process, no network)."""
    from sim import lockstep
    from sim.scenario import load_config

    cfg = load_config(config, [*overrides, f"duration_s={duration}"])
    return lockstep.run(cfg).metrics()


def _clean(x):
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return _clean(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


TRUTH_METRICS = ("hf_attenuation_true_db", "heart_rate_est_error_bpm")  # null in a live run


def format_summary(s: dict) -> str:
    """A readable summary of summary.json."""
    lines = ["", "bht demo summary", "================"]
    metrics = {
        k: v for k, v in s.items() if not isinstance(v, dict) and k not in ("session", "duration_s")
    }
    if metrics:
        lines.append("metrics (live run):")
        lock = s.get("lockstep") or {}
        for k, v in metrics.items():
            ref = f"   (lockstep {_fmt(lock[k])})" if k in lock else ""
            lines.append(f"  {k:32s} {_fmt(v)}{ref}")
    for role in ROLES:
        b = s.get(role) or {}
        frac = b.get("deadline_miss_fraction")
        lines.append(
            f"{role:8s} pid {b.get('pid')}: {b.get('cycles')} cycles, "
            f"{b.get('deadline_misses')} deadline misses"
            f" ({_fmt(None if frac is None else 100 * frac)} %), period jitter p50/p99 "
            f"{_fmt(b.get('period_jitter_p50_us'))}/{_fmt(b.get('period_jitter_p99_us'))} us"
        )
        lines.append(
            f"{'':8s} one-way latency p50/p99 {_fmt(b.get('latency_p50_us'))}/"
            f"{_fmt(b.get('latency_p99_us'))} us, sent {b.get('messages_sent')}, "
            f"received {b.get('messages_received')}"
        )
    rec = s.get("recording", {})
    lines.append(
        f"recording: {rec.get('path')} (verified: {rec.get('verified')})"
        + (f"  error: {rec['error']}" if "error" in rec else "")
    )
    for role in ROLES:
        st = (s.get(role) or {}).get("station") or {}
        paused = (st.get("state_fraction") or {}).get("PAUSED", 0.0)
        # ignore the end of a run: one station stops a moment before the other
        if st.get("link_losses") and paused > 0.01:
            link = (s.get(role) or {}).get("link") or {}
            age, stale = link.get("latency_max_us"), (link.get("rejected") or {}).get("stale", 0)
            # the gap itself is not in the accepted samples' ages: its late samples are rejected
            late = f"{stale} sample(s) rejected as stale, " if stale else ""
            lines.append(
                f"note: the {role} paused after a link gap beyond its watchdog (no fresh sample "
                f"for link_timeout_s; {late}the longest accepted sample age "
                f"{_fmt(None if age is None else age / 1e3)} ms) and waited {100 * paused:.0f} % "
                "of the run for a re-engage, as designed. Re-engage a running pair with `bht operator --session S --key-file operator.key console clutch` "
                "then `... engage`; on a busy machine widen the watchdog with "
                "--set slave.safety.link_timeout_s=0.2 --set master.safety.link_timeout_s=0.2."
            )
    if "metrics_error" in s:
        lines.append(f"metrics not computed: {s['metrics_error']}")
    elif metrics and metrics.get("hf_attenuation_db") is None:
        lines.append(f"n/a: {NO_HOLD}")
    truth = [k for k in TRUTH_METRICS if k in metrics and metrics[k] is None]
    if truth:
        lines.append(
            f"n/a: {' and '.join(truth)} compare with the simulator's truth (the true forces, the "
            "true heart rate), which only the lockstep run knows (bht demo --lockstep)"
        )
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


# --------------------------------------------------------------------------------------- viewer


def add_viewer_arguments(p: argparse.ArgumentParser):
    p.add_argument("--port", type=int, default=9876, help="gRPC port stations connect to")
    p.add_argument("files", nargs="*", help=".rrd files to open as well")
    return run_viewer


def run_viewer(args: argparse.Namespace) -> int:
    """The Rerun viewer, listening on loopback only (`rerun --bind 127.0.0.1 --port N`)."""
    url = f"rerun+http://127.0.0.1:{args.port}/proxy"
    print(f"bht viewer: stations connect with --connect {url}", file=sys.stderr, flush=True)
    cmd = [rerun_exe(), "--bind", "127.0.0.1", "--port", str(args.port), *args.files]
    return subprocess.call(cmd)


# --------------------------------------------------------------------------------------- router


def add_router_arguments(p: argparse.ArgumentParser):
    p.add_argument(
        "--zenoh-config",
        type=Path,
        default=None,
        metavar="FILE",
        help="router JSON5 config (default: like deploy/zenoh/router.json5)",
    )
    p.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="replace the listen endpoints (default tcp/127.0.0.1:7447)",
    )
    p.add_argument("--duration", type=float, default=None, help="exit after S seconds")
    return run_router


ROUTER_RT_PRIORITY = 10  # the stations' default --rt-priority


def run_router(args: argparse.Namespace) -> int:
    """A Zenoh router session opened from Python (mode router), until SIGINT/SIGTERM.

    The process gets the stations' real-time treatment before Zenoh starts its threads (they
    inherit it): SCHED_FIFO at the stations' priority where permitted (`raise_thread_priority`),
    1 µs timer slack. Measured on this 2-core VM, console -> router -> slave at 1 kHz (stations
    SCHED_FIFO, 4 x 3000 messages, same run): with 2 / 4 CPU-bound processes beside them the p99
    fell from 1.3 / 2.2 ms to 0.40 / 0.38 ms (the router no longer waits behind the load), idle
    from 0.82 to 0.66 ms; the p50 rose by 13-25 % (an RT thread woken by an RT thread of the same
    priority is placed on the other CPU, a costly cross-vCPU wake-up here).
    """
    stop = threading.Event()
    got: list[int] = []

    def on_signal(signum, _frame):
        got.append(signum)
        stop.set()

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    try:
        if args.zenoh_config is not None:
            cfg = zenoh.Config.from_file(str(args.zenoh_config))
        else:
            cfg = zenoh.Config.from_json5(json.dumps(ROUTER_DEFAULT))
        if args.listen:
            cfg.insert_json5("listen/endpoints", json.dumps(args.listen))
        cfg.insert_json5("mode", '"router"')
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh router config: {zenoh_message(exc)}") from None
    tune_process_for_realtime()
    rt = raise_thread_priority(getattr(args, "rt_priority", ROUTER_RT_PRIORITY))
    session = open_session(cfg, "router")
    try:
        print(
            f"bht router: zid {session.zid()}, listening on {cfg.get_json('listen/endpoints')}"
            f", {rt}",
            file=sys.stderr,
            flush=True,
        )
        stop.wait(args.duration)
    finally:
        session.close()
    print("bht router: closed", file=sys.stderr, flush=True)
    return 128 + got[0] if got else 0
