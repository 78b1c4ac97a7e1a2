"""The shared memory between the console's control thread and the viewer process (`--device
viewer`): one block of float64 fields, each with one writer, so neither side takes a lock.

- down (the control thread writes, once per period): the master's joint positions, what the
  overlays show (k_f f_env, the operating state, the slave's last sample x_s and f_env), and a
  ring of the received f_env x, one entry per period, for the viewer's heart-rate estimate;
- up (the viewer process writes, once per frame): the mouse perturbation (mjvPerturb select,
  active, localpos, refselpos) and a ring of the keys pressed;
- flags, first: nq (the creator's), stop (the control side asks the viewer to close), ready and
  the frame count (the viewer).

The two state blocks are seqlocks: the writer makes the block's counter odd, writes, makes it
even again; a reader copies the block and keeps the copy only if the counter was even and did
not change meanwhile. The writer never waits; the control thread, as a reader, tries a few
times and otherwise keeps its last copy (one period late). A ring's writer stores the entry
before it advances the ring's count. Each field is an aligned 8-byte store: whole on x86-64 and
AArch64; the order of the stores holds as written on x86-64 (total store order), which this
relies on (a weakly ordered CPU could show a torn block for one frame or one period).
"""

from __future__ import annotations

from multiprocessing import resource_tracker, shared_memory

import numpy as np

from common.telemetry import Layout

RING = 4096  # f_env entries [periods]: 4 s at 1 kHz, far more than a frame
KEY_RING = 64
TRIES = 3  # seqlock reads by the control thread before it keeps its last copy


def layout(nq: int) -> Layout:
    """The block's fields for a master with nq joint positions."""
    return Layout(
        [
            ("nq", 1), ("stop", 1), ("ready", 1), ("frames", 1),
            ("down_seq", 1), ("qpos", nq), ("kf_f_env", 3), ("state", 1), ("has_slave", 1),
            ("x_s", 3), ("f_s", 3),
            ("ring_n", 1), ("ring", RING),
            ("up_seq", 1), ("select", 1), ("active", 1), ("localpos", 3), ("refselpos", 3),
            ("key_n", 1), ("keys", KEY_RING),
        ]
    )  # fmt: skip


DOWN = ("qpos", "kf_f_env", "state", "has_slave", "x_s", "f_s")  # after down_seq, contiguous
UP = ("select", "active", "localpos", "refselpos")  # after up_seq, contiguous


class ViewerLink:
    """The shared block (module docstring): `ViewerLink(nq)` creates it for a master with nq
    joint positions, `ViewerLink(name=NAME)` attaches to it."""

    def __init__(self, nq: int = 0, name: str | None = None) -> None:
        self.owner = name is None
        if self.owner:
            self._shm = shared_memory.SharedMemory(create=True, size=8 * layout(nq).width)
        else:
            self._shm = shared_memory.SharedMemory(name=name)
            nq = int(np.ndarray((1,), dtype=np.float64, buffer=self._shm.buf)[0])
        self.nq, self.fields, self.name = nq, layout(nq), self._shm.name
        self.a = np.ndarray((self.fields.width,), dtype=np.float64, buffer=self._shm.buf)
        if self.owner:
            self.a[:] = 0.0
            self.a[0] = nq
        s = self.fields.slices
        self.down = self.a[s["down_seq"].start : s["f_s"].stop]  # seq, then the DOWN fields
        self.up = self.a[s["up_seq"].start : s["refselpos"].stop]
        self._ring, self._keys = self.a[s["ring"]], self.a[s["keys"]]
        self._i = {k: v.start for k, v in s.items()}
        self._pert = np.zeros(self.up.size - 1)  # the control side's last good copy
        self._pert_seq = -1.0

    def field(self, copy: np.ndarray, name: str) -> np.ndarray:
        """The field `name` (one of DOWN or UP) within a copy of its block (seq first)."""
        base = self._i["down_seq"] if name in DOWN else self._i["up_seq"]
        sl = self.fields.slices[name]
        return copy[sl.start - base : sl.stop - base]

    # ---- scalars ------------------------------------------------------------------------
    def get(self, name: str) -> float:
        return float(self.a[self._i[name]])

    def set(self, name: str, value: float) -> None:
        self.a[self._i[name]] = value

    # ---- seqlocks -----------------------------------------------------------------------
    @staticmethod
    def write(block: np.ndarray, values: np.ndarray) -> None:
        """Write `values` (block.size - 1,) into a seqlocked block."""
        block[0] += 1.0  # odd: being written
        block[1:] = values
        block[0] += 1.0

    @staticmethod
    def read(block: np.ndarray, out: np.ndarray, tries: int = 1 << 30) -> bool:
        """Copy a seqlocked block into `out` (block.size,); False if every try saw a write."""
        for _ in range(tries):
            seq = block[0]
            if seq % 2.0 == 0.0:
                out[:] = block
                if block[0] == seq:
                    return True
        return False

    def perturbation(self) -> np.ndarray:
        """(select, active, localpos (3), refselpos (3)) as the viewer last wrote it; the
        control thread's read: a few tries, else the last good copy."""
        buf = np.empty(self.up.size)
        if self.read(self.up, buf, TRIES):
            self._pert[:] = buf[1:]
        return self._pert

    # ---- rings --------------------------------------------------------------------------
    def push_f_env(self, f: float) -> None:
        n = int(self.a[self._i["ring_n"]])
        self._ring[n % RING] = f
        self.a[self._i["ring_n"]] = n + 1

    def f_env_since(self, seen: int) -> tuple[np.ndarray, int]:
        """The ring's entries after the first `seen` (at most the last RING - 1), and the count."""
        n = int(self.a[self._i["ring_n"]])
        start = max(seen, n - (RING - 1))
        idx = np.arange(start, n) % RING
        return self._ring[idx].copy(), n

    def push_key(self, code: int) -> None:
        n = int(self.a[self._i["key_n"]])
        self._keys[n % KEY_RING] = code
        self.a[self._i["key_n"]] = n + 1

    def keys_since(self, seen: int) -> tuple[list[int], int]:
        n = int(self.a[self._i["key_n"]])
        start = max(seen, n - KEY_RING)
        return [int(self._keys[i % KEY_RING]) for i in range(start, n)], n

    def untrack(self) -> None:
        """In a process that attached: Python < 3.13 tracks an attached block as its own and
        would remove it when that process exits, under the creator's feet."""
        resource_tracker.unregister(self._shm._name, "shared_memory")  # type: ignore[attr-defined]

    def close(self) -> None:
        """Detach; the creator also removes the block."""
        del self.down, self.up, self._ring, self._keys, self.a
        self._shm.close()
        if self.owner:
            self._shm.unlink()
