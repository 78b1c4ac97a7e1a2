"""A trocar on the slave's instrument (Sec. 6.5.2): LuGre friction along the instrument axis.

In laparoscopic and port-based cardiac surgery the instrument slides through a trocar in the
chest wall; the trocar's seal and valve rub on the shaft. van den Dobbelsteen et al. (Surg Endosc
21:1338, 2007) measured 0.25-3 N on 5 mm instruments, depending on trocar, speed and direction,
with spikes of 0.2-2.5 N at motion start and reversal. The model here is LuGre (Canudas de Wit et
al., IEEE TAC 40:419, 1995) along world x, the slave's approach axis (the direction the
instrument slides through the port; ASSUMPTION: the planar slave has no remote centre of motion,
so the port is taken as compliant across the axis and only the axial friction is modelled):

    g(v) = F_c + (F_s - F_c) exp(-(|v| / v_s)^delta)            Stribeck level [N]
    z'   = v - sigma0 |v| z / g(v)                               bristle deflection [m]
    F    = sigma0 z + sigma1 z' + sigma2 v                       force of the shaft on the port [N]

with v the tool tip's velocity along x. In steady sliding z = g(v) sgn(v) / sigma0 and
F = g(v) sgn(v) + sigma2 v, the static Stribeck curve; at rest the bristles act as a stiff spring
(pre-sliding), and at a start or reversal F passes F_s before falling to F_c: the spikes.

z is advanced exactly over each physics substep for v held constant (z' is linear in z then,
common.trocar.lugre_advance), so the stiff bristle state stays stable at any speed. The port pushes the tool with -F, applied
to the slave's joints as -J_x^T F (J_x: the x row of the tip site's Jacobian).

Where the force sensor sits (the paper's two cases):
- ``sensor = "wrist"``: between the robot and the instrument, before the trocar, the paper's
  main case. It reads what the robot pushes onto the instrument, the tissue force plus F.
- ``sensor = "tip"``: after the trocar at the instrument's tip ("a small force sensor to be
  placed after the trocar"): it reads the tissue force only; the trocar is then part of the
  slave's own friction F_x,s of Eq. (4), which BRAIC's robust term takes up.

Values (``TrocarConfig``'s defaults): F_c = 1 N (the issue's case, inside the 0.25-3 N range),
F_s = 1.5 N (a 0.5 N spike, inside 0.2-2.5 N); ASSUMPTIONS, no published value found: v_s =
10 mm/s, sigma2 = 2 N s/m (0.3 N at the 150 mm/s the tool reaches riding the heart), sigma0 =
2e4 N/m (50 um pre-sliding at F_c), sigma1 = 50 N s/m (damping ratio ~0.5 of the tip's ~0.14 kg
on sigma0).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from common import ordered
from common.config import Frozen, NonNegFloat, PositiveFloat
from common.trocar import lugre_advance, lugre_force
from sim.lab_plant import LabSlave

AXIS = 0  # world x: the instrument axis through the port (the slave's approach axis)


class TrocarConfig(Frozen):
    """The trocar on the slave's instrument (lab plant only); LuGre parameters along world x."""

    enabled: bool = Field(default=False, description="a trocar on the instrument")
    sensor: Literal["wrist", "tip"] = Field(
        default="wrist",
        description="force sensor before the trocar (wrist: reads tissue + trocar force) or "
        "after it (tip: reads the tissue force only)",
    )
    coulomb_n: NonNegFloat = Field(default=1.0, le=20.0, description="F_c [N]")
    static_n: NonNegFloat = Field(default=1.5, le=20.0, description="F_s, break-away [N]")
    stribeck_velocity: PositiveFloat = Field(default=0.01, le=1.0, description="v_s [m/s]")
    exponent: PositiveFloat = Field(default=2.0, le=10.0, description="delta [-]")
    viscous: NonNegFloat = Field(default=2.0, le=100.0, description="sigma2 [N s/m]")
    bristle_stiffness: PositiveFloat = Field(default=2e4, le=1e6, description="sigma0 [N/m]")
    bristle_damping: NonNegFloat = Field(default=50.0, le=1e3, description="sigma1 [N s/m]")

    def level(self, v: float) -> float:
        """g(v), the Stribeck level [N] at speed |v| [m/s]."""
        return self.coulomb_n + (self.static_n - self.coulomb_n) * math.exp(
            -((abs(v) / self.stribeck_velocity) ** self.exponent)
        )

    def steady(self, v: float) -> float:
        """The steady-sliding force g(v) sgn(v) + sigma2 v [N] (LuGre's static curve)."""
        return math.copysign(self.level(v), v) * (v != 0.0) + self.viscous * v


class LuGre:
    """The bristle state z of one LuGre contact (common.trocar's equations with this config)."""

    def __init__(self, cfg: TrocarConfig) -> None:
        self.cfg = cfg
        # z [m], held in a (1,) array so that the compiled substep loop advances this very state
        self.state = np.zeros(1)

    @property
    def z(self) -> float:
        return float(self.state[0])

    @z.setter
    def z(self, value: float) -> None:
        self.state[0] = value

    def force(self, v: float) -> float:
        """F [N], the force of the shaft on the port, at tip velocity v [m/s] and the current z."""
        c = self.cfg
        return lugre_force(self.z, v, c.level(v), c.bristle_stiffness, c.bristle_damping, c.viscous)

    def advance(self, v: float, h: float) -> None:
        """z after h [s] at constant v (exact for v held)."""
        self.z = lugre_advance(self.z, v, h, self.cfg.level(v), self.cfg.bristle_stiffness)


class TrocarSlave(LabSlave):
    """The lab slave with a trocar on its instrument (sim.lab_plant.LabSlave otherwise)."""

    def __init__(self, *args, trocar: TrocarConfig, **kwargs) -> None:
        self.trocar, self.lugre = trocar, LuGre(trocar)
        super().__init__(*args, **kwargs)

    def tip_velocity(self) -> float:
        """The tool tip's true velocity along the trocar axis [m/s] (the last refresh's Jacobian)."""
        n = self.n
        return ordered.dot(self._jac[AXIS, :n], self._qvel_n)

    def friction_force(self) -> float:
        """F [N] now: the force of the shaft on the port along x (the port pushes back with -F)."""
        return self.lugre.force(self.tip_velocity())

    def _apply_torque(self, tau: np.ndarray) -> None:
        super()._apply_torque(tau)
        h = self.dt / self.substeps
        v = self.tip_velocity()
        f = self.lugre.force(v)
        self._qfrc_n[:] -= f * self._jac[AXIS, : self.n]
        self.lugre.advance(v, h)

    def _round_trocar(self) -> tuple[np.ndarray, np.ndarray]:
        """The constants of this trocar for the compiled substep loop (sim.lab_plant), and the
        LuGre state's own array, which that loop advances in place."""
        c = self.trocar
        tro = np.array([1.0, c.coulomb_n, c.static_n, c.stribeck_velocity, c.exponent,
                        c.viscous, c.bristle_stiffness, c.bristle_damping])  # fmt: skip
        return tro, self.lugre.state

    def true_force(self) -> np.ndarray:
        """What the force sensor's element sees (2,) world: the tissue force, plus the trocar's
        F along x with the sensor at the wrist."""
        f = super().true_force()
        if self.trocar.sensor == "wrist":
            f[AXIS] += self.friction_force()
        return f


TrocarSlave._ROUND_TORQUE = TrocarSlave._apply_torque  # the compiled substep loop reproduces it
