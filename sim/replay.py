"""Record and replay the surgeon's input: a session done by hand becomes a regression case.

What is recorded, once per control period k (after the device's `write` of that period):

- ``force`` (N, 3) [N, world]: the force the hand applied. On a simulated master (``source =
  "hand"``) it is the muscle force the hand model put on the hand body during period k (the
  scripted surgeon's, the viewer's perturbation through the grip, the 3-D mouse's), not the
  sensor reading: replaying it into the same simulated master reproduces the run exactly. On a
  device without a simulated hand (a real master, ``source = "sensor"``) it is the measured
  f_sur of reading k; replayed as a muscle force it drives the simulated hand the same way, up
  to the grip's dynamics and the sensor's noise.
- ``presence`` (N,) bool: the hand-presence (dead-man) switch of reading k (a device without one,
  None, is recorded as present).
- ``pedal`` (N,) bool: the simulated surgeon's clutch pedal after period k (False on a device
  without one).

File format (version 1): a NumPy ``.npz`` archive (no pickled objects) with the three arrays
above and ``header``, a JSON string: ``{"format": "bht-surgeon-input", "version": 1, "dt": s,
"source": "hand" | "sensor", "frame": "world", "force_unit": "N", "scenario": str, "seed": int,
"hold_windows": [[t0, t1], ...]}``. docs/devices.md ("Recording and replaying a person").

Replay (:class:`ReplaySurgeon`, ``surgeon.replay = FILE`` or ``--device replay --input FILE``)
takes the place of the scripted surgeon: period k applies ``force[k]``, reading k reports
``presence[k]``, and the pedal follows ``pedal[k]``. Past the end the hand lets go: zero force,
presence False (the console pauses), pedal up.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import ConfigError

FORMAT, VERSION = "bht-surgeon-input", 1
BLOCK = 1 << 16  # rows per block of the recorder's buffer (a 10-min session: 10 blocks, 26 MB)
ARRAYS = ("force", "presence", "pedal")


class SurgeonInput:
    """A recorded input: ``force`` (N, 3) [N], ``presence`` (N,), ``pedal`` (N,), and its header."""

    def __init__(self, force: np.ndarray, presence: np.ndarray, pedal: np.ndarray, header: dict):
        self.force, self.presence, self.pedal, self.header = force, presence, pedal, header

    @property
    def dt(self) -> float:
        return float(self.header["dt"])

    def __len__(self) -> int:
        return len(self.force)


def save_input(path: str | Path, rec: SurgeonInput) -> None:
    """Write `rec` as a version-1 file (module docstring)."""
    header = {"format": FORMAT, "version": VERSION, **rec.header}
    with open(path, "wb") as f:
        np.savez(
            f,
            header=np.array(json.dumps(header)),
            force=np.asarray(rec.force, dtype=np.float64).reshape(-1, 3),
            presence=np.asarray(rec.presence, dtype=bool),
            pedal=np.asarray(rec.pedal, dtype=bool),
        )


def load_input(path: str | Path, dt: float | None = None) -> SurgeonInput:
    """Read a recorded input; `dt`: the control period it must have been recorded at.

    Raises ConfigError in one line naming the file and what is wrong with it.
    """
    where = f"surgeon input {str(path)!r}"
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise ConfigError(f"{where} does not exist") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ConfigError(f"{where} is not a recorded input (.npz): {exc}") from None
    if not isinstance(data, dict) or "header" not in data:
        raise ConfigError(f"{where} is not a recorded input: no header")
    header = _header(where, data["header"])
    for name in ARRAYS:
        if name not in data:
            raise ConfigError(f"{where}: array {name!r} is missing")
    force, presence, pedal = (data[n] for n in ARRAYS)
    n = len(force)
    if force.shape != (n, 3) or force.dtype != np.float64 or not np.all(np.isfinite(force)):
        raise ConfigError(
            f"{where}: force must be finite float64 of shape (N, 3), got {force.shape}"
        )
    for name, a in (("presence", presence), ("pedal", pedal)):
        if a.shape != (n,) or a.dtype != bool:
            raise ConfigError(
                f"{where}: {name} must be bool of shape ({n},), got {a.dtype} {a.shape}"
            )
    if dt is not None and abs(header["dt"] - dt) > 1e-12:
        raise ConfigError(
            f"{where}: recorded at dt = {header['dt']:g} s, this run has dt = {dt:g} s"
        )
    return SurgeonInput(force, presence, pedal, header)


def _header(where: str, raw: np.ndarray) -> dict[str, Any]:
    try:
        header = json.loads(str(raw))
    except json.JSONDecodeError:
        header = None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ConfigError(f"{where}: header is not a {FORMAT!r} header")
    if header.get("version") != VERSION:
        raise ConfigError(
            f"{where}: format version {header.get('version')!r}; this version reads {VERSION}"
        )
    dt = header.get("dt")
    if not isinstance(dt, (int, float)) or not 0.0 < dt <= 0.01:
        raise ConfigError(f"{where}: header dt must be in (0, 0.01] s, got {dt!r}")
    windows = header.get("hold_windows", [])
    if not isinstance(windows, list) or any(
        not isinstance(w, list) or len(w) != 2 for w in windows
    ):
        raise ConfigError(f"{where}: header hold_windows must be a list of [t0, t1]")
    return header


class _SurgeonTap:
    """Stands in for a simulated master's surgeon, keeping the force of its last step."""

    def __init__(self, surgeon: Any) -> None:
        self.inner = surgeon
        self.last = np.zeros(3)

    def step(self, t, handle_pos, handle_vel, felt_force):  # type: ignore[no-untyped-def]
        self.last = np.array(self.inner.step(t, handle_pos, handle_vel, felt_force), dtype=float)
        return self.last

    def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


class InputRecorder:
    """A console device that records the surgeon input it receives (module docstring).

    Wraps any master device: everything but `read`/`write` is the device's own. On a simulated
    master (one with a ``surgeon``, or a driver whose ``plant`` has one) the hand's force is
    tapped from the surgeon; otherwise the reading's force is recorded.
    """

    def __init__(self, device: Any, dt: float, scenario: str = "", seed: int = 0) -> None:
        self.device = device
        plant = getattr(device, "plant", device)
        surgeon = getattr(plant, "surgeon", None)
        self._tap = None if surgeon is None else _SurgeonTap(surgeon)
        if self._tap is not None:
            plant.surgeon = self._tap
        self._meta = {
            "dt": dt,
            "source": "sensor" if self._tap is None else "hand",
            "frame": "world",
            "force_unit": "N",
            "scenario": scenario,
            "seed": seed,
        }
        self._blocks: list[np.ndarray] = []  # (BLOCK, 5) rows: fx, fy, fz, presence, pedal
        self._n = 0  # rows written
        self._read: tuple[np.ndarray, bool] = (np.zeros(3), True)

    def read(self):  # type: ignore[no-untyped-def]
        r = self.device.read()
        self._read = (r.force, r.presence is not False)
        return r

    def write(self, tau: np.ndarray) -> None:
        self.device.write(tau)
        f_read, present = self._read
        if self._tap is None:
            fx, fy, fz = np.asarray(f_read, dtype=float)[:3].tolist()
            pedal = False
        else:
            fx, fy, fz = self._tap.last.tolist()
            pedal = bool(getattr(self._tap, "pedal", False))
        i = self._n % BLOCK
        if i == 0:
            self._blocks.append(np.empty((BLOCK, 5)))
        self._blocks[-1][i] = (fx, fy, fz, present, pedal)
        self._n += 1

    def recorded(self) -> SurgeonInput:
        """What was recorded so far."""
        rows = np.concatenate(self._blocks)[: self._n] if self._blocks else np.empty((0, 5))
        force = rows[:, :3].copy()
        presence, pedal = rows[:, 3] != 0.0, rows[:, 4] != 0.0
        windows = getattr(self.device, "hold_windows", None) or []
        header = {**self._meta, "hold_windows": [[float(a), float(b)] for a, b in windows]}
        return SurgeonInput(force, presence, pedal, header)

    def save(self, path: str | Path) -> None:
        save_input(path, self.recorded())

    def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
        if name == "device":
            raise AttributeError(name)
        return getattr(self.device, name)


class ReplaySurgeon:
    """The surgeon of a simulated master, played back from a recorded input (module docstring).

    `bind(device)` gives it the device whose hand-presence switch it sets before each reading.
    """

    def __init__(self, rec: SurgeonInput) -> None:
        self.rec = rec
        self._k = 0
        self._device: Any = None
        self._zero = np.zeros(3)
        w = [(float(a), float(b)) for a, b in rec.header.get("hold_windows", [])]
        self.hold_windows = w
        self.hold_window = w[0] if w else None
        self.phase = "replay"

    def bind(self, device: Any) -> None:
        self._device = device
        self._set_presence(0)

    def _set_presence(self, k: int) -> None:
        if self._device is not None:
            self._device.hand_present = bool(k < len(self.rec) and self.rec.presence[k])

    @property
    def pedal(self) -> bool:
        k = self._k - 1
        return bool(0 <= k < len(self.rec) and self.rec.pedal[k])

    def step(self, t, handle_pos, handle_vel, felt_force) -> np.ndarray:  # type: ignore[no-untyped-def]
        """The recorded force of this period (3,) [N]; the hand's presence for the next reading."""
        k = self._k
        self._k = k + 1
        self._set_presence(k + 1)
        return self.rec.force[k].copy() if k < len(self.rec) else self._zero.copy()
