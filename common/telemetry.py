"""Fixed-layout telemetry rows: one float64 vector per control tick, named slices.

Stations fill a preallocated row each tick (no per-tick allocation of dicts); recorders and the
Rerun sink read the same layout by name.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class Layout:
    """Named, fixed-width fields of a telemetry row."""

    def __init__(self, fields: Sequence[tuple[str, int]]) -> None:
        self.fields = tuple(fields)
        self.slices: dict[str, slice] = {}
        i = 0
        for name, width in self.fields:
            if name in self.slices:
                raise ValueError(f"duplicate telemetry field {name!r}")
            self.slices[name] = slice(i, i + width)
            i += width
        self.width = i

    def row(self) -> np.ndarray:
        return np.zeros(self.width)

    def get(self, data: np.ndarray, name: str) -> np.ndarray:
        """Column(s) of a field from a row (width,) or a table (T, width)."""
        return data[..., self.slices[name]]

    def names(self) -> list[str]:
        return [n for n, _ in self.fields]
