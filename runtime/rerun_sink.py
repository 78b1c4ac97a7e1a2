"""Rerun sink of a station: batched, off the control path, never blocking it; and the blueprint.

Measured here: `rr.send_columns` holds the GIL inside Rust for ~80 µs per call, so a logging
*thread* in the control process delayed the 1 kHz tick by up to 1-3 ms (2 % deadline misses with
one station alone; `sys.setswitchinterval` does not help). The sink therefore runs in a separate
**logger process** (`python -m runtime.rerun_sink`, started with subprocess, no fork, its spec on standard input) and the control
thread only copies each telemetry row into a shared-memory ring (a memory-mapped file):

    control thread, each tick:  ring[n % cap] = (stamp, t, row..., scene...); count = n + 1
    logger process, every ~50 ms: copy the rows since the last poll, check their stamps (a row
    overwritten while copied is counted as dropped), send each field with one rr.send_columns.

The control thread never waits (a copy of ~40 floats, about 5 µs when paced at 1 kHz; `bht bench`
measures it). If the logger falls more than `cap`
rows behind (16 s at 1 kHz by default) the oldest rows are overwritten and counted as dropped.

Entity paths mirror the Zenoh keys: everything a station logs is under `bht/<session>/<role>/`
(role = console or slave); a vector field `f` of the telemetry row becomes one scalar entity per
axis, `bht/<session>/<role>/f/x`, `.../f/y` (`.../f/z`), a scalar field is `.../f`. The 3-D scene
is under `bht/<session>/world/`. Both stations log into ONE recording: the same application id
(`APP_ID`) and the same recording id (passed on the command line). Series styles are logged once
(static). The console's logger sends the blueprint (`blueprint()`, built here and nowhere else).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

# rerun is imported by the functions that log (the logger process, bht experiment's recording):
# the station process that only fills the ring never loads it.

APP_ID = "beating_heart_teleop"
TIMELINE = "time"
AXES = ("x", "y", "z")
# One colour per quantity (master blues, slave reds/oranges, the reference k_p x_m green); the
# y and z axes of a field are drawn lighter.
FIELD_COLORS = {
    "x_m": (40, 110, 230), "x_imp_m": (130, 190, 255), "x_s": (220, 50, 40),
    "x_imp_s": (255, 160, 60), "kp_x_m": (60, 190, 90), "f_sur": (40, 110, 230),
    "kf_f_env": (220, 50, 40), "eps_m": (40, 110, 230), "eps_s": (220, 50, 40),
    "mu_m": (40, 110, 230), "mu_s": (220, 50, 40),
}  # fmt: skip
DEFAULT_COLOR = (160, 160, 160)
# control block of the ring file (float64 slots)
_COUNT, _STOP, _EPOCH, _READ, _DROPPED, _READY, _SENT, _SCENES = range(8)
_CTRL = 8


def entity_root(session: str, role: str) -> str:
    return f"bht/{session}/{role}"


class TelemetrySink:
    """Control-process side: a shared ring of telemetry rows and the logger process that drains it.

    fields: the row's (name, width) list, first field "t" (not logged: it is the timeline);
    scene: (entity suffix under bht/<session>/, number of 3-D points) of the optional scene
    vector pushed every few ticks; offsets: field -> vector subtracted before logging (the slave
    logs its positions relative to its registration point so they share the master's plots).
    """

    def __init__(
        self,
        session: str,
        role: str,
        fields: Sequence[tuple[str, int]],
        recording_id: str,
        connect: str | None = None,
        save: str | Path | None = None,
        send_blueprint: bool = False,
        offsets: Mapping[str, np.ndarray] | None = None,
        scene: Sequence[tuple[str, int]] = (),
        capacity: int = 1 << 14,
        poll_s: float = 0.05,
    ) -> None:
        self.width = sum(w for _, w in fields)
        self.scene_width = 3 * sum(n for _, n in scene)
        self.capacity = capacity
        cols = 2 + self.width + 1 + self.scene_width  # stamp, t, row, scene flag, scene
        self._cols = cols
        base = Path("/dev/shm") if Path("/dev/shm").is_dir() else Path(tempfile.gettempdir())
        _remove_orphan_rings(base)
        self.path = base / f"bht-ring-{os.getpid()}-{role}-{uuid.uuid4().hex[:8]}"
        # owner-only (0600), created here so that no other user can read or write the telemetry
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.ftruncate(fd, 8 * (_CTRL + capacity * cols))
        finally:
            os.close(fd)
        self._mm = np.memmap(
            self.path, dtype=np.float64, mode="r+", shape=(_CTRL + capacity * cols,)
        )
        # Plain ndarray views of the mapping: slicing an np.memmap builds a memmap object per
        # slice, which costs a push several times over.
        flat = self._mm.view(np.ndarray)
        self._ctrl = flat[:_CTRL]
        self._ring = flat[_CTRL:].reshape(capacity, cols)
        self._ring[:, 0] = 0.0
        self._n = 0
        self._s0, self._s1 = 2 + self.width, 3 + self.width  # scene flag, scene start
        spec = {
            "ring": str(self.path), "capacity": capacity, "cols": cols, "session": session,
            "role": role, "fields": [list(f) for f in fields], "recording_id": recording_id,
            "connect": connect, "save": None if save is None else str(save),
            "blueprint": send_blueprint, "scene": [list(s) for s in scene],
            "offsets": {k: np.asarray(v, dtype=float).tolist() for k, v in (offsets or {}).items()},
            "poll_s": poll_s, "parent": os.getpid(),
        }  # fmt: skip
        # the spec (ring path, recording id) goes through a pipe, not the command line, which
        # any local user can read
        # the logger reports what fails in one line of its own: Rerun's log lines stay off
        env = {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "off")}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "runtime.rerun_sink"], stdin=subprocess.PIPE, env=env
        )
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(spec).encode())
        self.proc.stdin.close()
        self._closed = False
        self.stats: dict = {}

    def wait_ready(self, timeout_s: float = 30.0) -> bool:
        """Wait until the logger has opened its recording (so no row waits on its start-up)."""
        end = time.monotonic() + timeout_s
        while self._ctrl[_READY] == 0.0 and time.monotonic() < end:
            if self.proc.poll() is not None:
                return False
            time.sleep(0.02)
        return self._ctrl[_READY] != 0.0

    def set_epoch(self, epoch: float) -> None:
        """Station clock value that is time 0 on the recording's timeline (set before pushing)."""
        self._ctrl[_EPOCH] = epoch

    def push(self, t: float, row: np.ndarray, scene: np.ndarray | None = None) -> None:
        """Copy one row into the ring (never blocks). t: the station clock [s]."""
        n = self._n
        r = self._ring[n % self.capacity]
        r[0] = 0.0  # invalidate while writing
        r[1] = t
        r[2 : self._s0] = row
        if scene is None:
            r[self._s0] = 0.0
        else:
            r[self._s0] = 1.0
            r[self._s1 :] = scene
        r[0] = n + 1  # stamp last: the logger accepts a row only if its stamp is its index + 1
        self._n = n + 1
        self._ctrl[_COUNT] = n + 1

    def close(self, timeout_s: float = 30.0) -> dict:
        """Let the logger drain and flush the ring, then remove it (bounded wait)."""
        if self._closed:
            return self.stats
        self._closed = True
        self._ctrl[_STOP] = 1.0
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        c = self._ctrl
        self.stats = {
            "rows_pushed": self._n, "rows_sent": int(c[_SENT]), "rows_dropped": int(c[_DROPPED]),
            "scenes_sent": int(c[_SCENES]), "logger_exit_code": self.proc.returncode,
            "logger_pid": self.proc.pid,
        }  # fmt: skip
        del self._ctrl, self._ring, self._mm  # unmapped when the last view goes
        self.path.unlink(missing_ok=True)
        return self.stats


FLUSH_S = 10.0  # [s] the logger's final flush waits at most this long (a viewer that vanished)


def viewer_reachable(uri: str, timeout_s: float = 1.0) -> bool:
    """Whether anything accepts a TCP connection at the host and port of a Rerun gRPC URI
    (rerun+http://HOST:PORT/proxy): without a listener Rerun's sink retries for the whole run
    and the station's exit waits for its flush."""
    u = urllib.parse.urlsplit(uri.removeprefix("rerun+"))
    try:
        port = u.port or (443 if u.scheme == "https" else 80)
        socket.create_connection((u.hostname or "127.0.0.1", port), timeout_s).close()
    except (OSError, ValueError):
        return False
    return True


def _stderr_line(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _remove_orphan_rings(base: Path) -> None:
    """Delete rings left by stations that were killed together with their logger (SIGKILL)."""
    for f in base.glob("bht-ring-*"):
        try:
            pid = int(f.name.split("-")[2])
            os.kill(pid, 0)
        except ProcessLookupError:
            f.unlink(missing_ok=True)
        except (ValueError, IndexError, PermissionError, OSError):
            continue


# ------------------------------------------------------------------------------- logger process


class _Logger:
    """Logger-process side: drains the ring into one Rerun recording."""

    def __init__(self, spec: dict) -> None:
        import rerun as rr

        self.rr, self.spec = rr, spec
        cap, cols = spec["capacity"], spec["cols"]
        mm = np.memmap(spec["ring"], dtype=np.float64, mode="r+", shape=(_CTRL + cap * cols,))
        flat = mm.view(np.ndarray)  # plain views (see TelemetrySink.__init__)
        self.ctrl, self.ring = flat[:_CTRL], flat[_CTRL:].reshape(cap, cols)
        self.cap = cap
        self.root = entity_root(spec["session"], spec["role"])
        self.world = f"bht/{spec['session']}"
        self.fields, i = [], 2
        for name, width in spec["fields"]:
            if name != "t":
                self.fields.append((name, i, width))
            i += width
        self.s0 = i
        self.scene = spec["scene"]
        self.offsets = {k: np.asarray(v) for k, v in spec["offsets"].items()}
        bp = blueprint(spec["session"]) if spec["blueprint"] else None
        self.rec = rr.RecordingStream(APP_ID, recording_id=spec["recording_id"])
        sinks = []
        if spec["connect"]:
            sinks.append(rr.GrpcSink(spec["connect"]))
        if spec["save"]:
            sinks.append(rr.FileSink(spec["save"]))
        if sinks:
            self.rec.set_sinks(*sinks, default_blueprint=bp)
        self._log_styles()
        if spec["blueprint"]:  # the console also fixes the world frame: metres, z up
            self.rec.log(self.world + "/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.read = 0
        self.sent = self.dropped = self.scenes = 0
        self.ctrl[_READY] = 1.0

    def run(self) -> None:
        parent, poll = self.spec["parent"], self.spec["poll_s"]
        while True:
            stop = self.ctrl[_STOP] != 0.0 or os.getppid() != parent
            self.drain()
            if stop:
                break
            time.sleep(poll)
        self.drain()
        try:
            self.rec.flush(timeout_sec=FLUSH_S)
        except RuntimeError as exc:  # a viewer that went away during the run
            _stderr_line(
                f"bht {self.spec['role']}: WARNING: the Rerun recording did not flush within "
                f"{FLUSH_S:g} s ({' '.join(str(exc).split())}): what was not yet sent is lost"
            )
        if os.getppid() != parent:  # orphaned: nobody else will remove the ring
            Path(self.spec["ring"]).unlink(missing_ok=True)

    def drain(self) -> None:
        count = int(self.ctrl[_COUNT])
        if count <= self.read:
            return
        if count - self.read > self.cap:  # overwritten before we got there
            self.dropped += count - self.read - self.cap
            self.read = count - self.cap
        idx = np.arange(self.read, count)
        rows = self.ring[idx % self.cap].copy()
        ok = rows[:, 0] == idx + 1  # rows rewritten during the copy fail their stamp
        self.dropped += int(np.count_nonzero(~ok))
        self.read = count
        rows = rows[ok]
        if len(rows):
            self._send(rows)
        self.ctrl[_READ], self.ctrl[_DROPPED] = self.read, self.dropped
        self.ctrl[_SENT], self.ctrl[_SCENES] = self.sent, self.scenes

    def _send(self, rows: np.ndarray) -> None:
        rr = self.rr
        t = rows[:, 1] - self.ctrl[_EPOCH]
        times = [rr.TimeColumn(TIMELINE, duration=t)]
        for name, i, width in self.fields:
            vals = rows[:, i : i + width]
            off = self.offsets.get(name)
            if off is not None:
                vals = vals - off
            for path, col in series_columns(f"{self.root}/{name}", vals):
                self.rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=col))
        self.sent += len(rows)
        if self.scene:
            for k in np.flatnonzero(rows[:, self.s0] != 0.0):
                self._send_scene(float(t[k]), rows[k, self.s0 + 1 :])

    def _send_scene(self, t: float, flat: np.ndarray) -> None:
        self.rec.set_time(TIMELINE, duration=t)
        log_scene(self.rec, self.world, self.scene, flat)
        self.scenes += 1

    def _log_styles(self) -> None:
        rr, role = self.rr, self.spec["role"]
        for name, _, width in self.fields:
            base = FIELD_COLORS.get(name) or _role_color(name, role)
            if width == 1:
                style = rr.SeriesLines(names=[f"{role} {name}"], colors=[base])
                self.rec.log(f"{self.root}/{name}", style, static=True)
                continue
            for a in range(width):
                style = rr.SeriesLines(names=[f"{name} {AXES[a]}"], colors=[_lighter(base, a)])
                self.rec.log(f"{self.root}/{name}/{AXES[a]}", style, static=True)


def log_scene(rec, world: str, layout, flat: np.ndarray) -> None:
    """Log the 3-D scene of one tick: per (entity suffix, points) of `layout`, its slice of the
    flat point buffer (sim.scene.SceneSampler) as a line strip with its joints."""
    import rerun as rr

    j = 0
    for suffix, n in layout:
        pts = flat[j : j + 3 * n].reshape(n, 3)
        j += 3 * n
        path = f"{world}/{suffix}"
        rec.log(path, rr.LineStrips3D([pts], radii=0.004))
        rec.log(f"{path}/joints", rr.Points3D(pts, radii=0.007))


def _role_color(name: str, role: str) -> tuple[int, int, int]:
    if name.startswith("loop/work"):
        return (150, 150, 150) if role == "console" else (200, 200, 120)
    return FIELD_COLORS["x_m"] if role == "console" else FIELD_COLORS["x_s"]


def _lighter(rgb: tuple[int, int, int], axis: int) -> tuple[int, int, int]:
    f = (0.0, 0.45, 0.7)[axis]
    r, g, b = rgb
    return (int(r + (255 - r) * f), int(g + (255 - g) * f), int(b + (255 - b) * f))


def series_columns(path: str, vals: np.ndarray):
    if vals.shape[1] == 1:
        yield path, vals[:, 0]
    else:
        for i in range(vals.shape[1]):
            yield f"{path}/{AXES[i]}", vals[:, i]


def blueprint(session: str):
    """The console's blueprint: positions, forces, sliding surfaces, robust gains, link, loop,
    the passivity layer's energies, 3-D.

    Slave positions are plotted relative to the slave's registration point (so k_p x_m, x_s and
    x_imp_s share one axis with the master's x_m and x_imp_m, in metres).
    """
    import rerun.blueprint as rrb

    c, s = entity_root(session, "console"), entity_root(session, "slave")

    def series(name: str, paths: list[str]):
        return rrb.TimeSeriesView(name=name, origin=f"bht/{session}", contents=paths)

    views = []
    for ax in ("x", "y"):
        views.append(
            series(
                f"{ax} position [m]",
                [
                    f"{c}/x_m/{ax}",
                    f"{c}/x_imp_m/{ax}",
                    f"{s}/x_s/{ax}",
                    f"{s}/x_imp_s/{ax}",
                    f"{s}/kp_x_m/{ax}",
                ],
            )  # fmt: skip
        )
    for ax in ("x", "y"):
        views.append(series(f"{ax} force [N]", [f"{c}/f_sur/{ax}", f"{c}/kf_f_env/{ax}"]))
    views.append(
        series(
            "sliding surfaces eps [m/s]",
            [f"{c}/eps_m/x", f"{c}/eps_m/y", f"{s}/eps_s/x", f"{s}/eps_s/y"],
        )
    )
    views.append(series("robust gains mu_hat [N]", [f"{c}/mu_m", f"{s}/mu_s"]))
    views.append(  # the slave's estimate and what the console shows of it (kind 5)
        series("heart rate [bpm], band warning", [f"{c}/hr_est", f"{s}/hr_est",
                                                   f"{c}/hr_band_warning"])
    )  # fmt: skip
    views.append(
        series("link one-way latency [ms]", [f"{c}/link/latency_ms", f"{s}/link/latency_ms"])
    )
    views.append(
        series(
            "loop lateness / work [us]",
            [
                f"{c}/loop/lateness_us",
                f"{c}/loop/work_us",
                f"{s}/loop/lateness_us",
                f"{s}/loop/work_us",
            ],
        )  # fmt: skip
    )
    views.append(
        series(
            "passivity (TDPA): energies, observers, dissipation [J]",
            [f"{r}/tdpa_{f}" for r in (c, s) for f in ("e_in", "e_out", "w", "diss")],
        )
    )
    scene = rrb.Spatial3DView(
        name="master (drawn at +0.45 m y), slave, tissue",
        origin=f"bht/{session}/world",
        eye_controls=rrb.EyeControls3D(  # oblique view of the x-y work plane
            position=(0.25, -0.7, 0.6), look_target=(0.2, 0.2, -0.05), eye_up=(0.0, 0.0, 1.0)
        ),
    )
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Grid(*views, grid_columns=2), scene, column_shares=[2.2, 1.0]),
        rrb.TimePanel(state="collapsed", play_state="following"),
        collapse_panels=True,
    )


def _logger_main(argv: list[str]) -> int:
    """`python -m runtime.rerun_sink < SPEC_JSON`: the logger process (started by TelemetrySink,
    which writes the spec to its standard input)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the station decides when logging stops
    os.nice(10)  # the control threads come first
    spec = json.loads(sys.stdin.read())
    logger = _Logger(spec)

    def on_term(_signum, _frame):
        logger.ctrl[_STOP] = 1.0  # drain what is there, flush, exit

    signal.signal(signal.SIGTERM, on_term)
    logger.run()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(_logger_main(sys.argv[1:]))
