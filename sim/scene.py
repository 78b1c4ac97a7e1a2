"""The 3-D scene of a simulated device for the telemetry sink: robot links and tissue surface."""

from __future__ import annotations

import numpy as np

from sim.robots import MASTER, SLAVE

MASTER_OFFSET = np.array([0.0, 0.45, 0.0])  # where the master is drawn in the shared 3-D view [m]


class SceneSampler:
    """The 3-D scene (line strips of the robot links and the tissue surface) from a MuJoCo device.

    The kinematic-tree walk and the name look-ups happen once here; a call copies the points by
    precomputed indices into one flat buffer (a few µs on the control thread, where building the
    scene by names cost about 150 µs every SCENE_PERIOD_TICKS). `layout` is (entity, points) per
    strip, in the order of the flat buffer. A device without MuJoCo data has no scene.
    """

    def __init__(self, role: str, device) -> None:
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
