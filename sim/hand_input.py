"""Hands moved by a person: what drives the simulated master's hand when no script does.

Each stands where the scripted surgeon (sim.surgeon.Surgeon) stands: the master plant calls
``step(t, hand_pos, hand_vel, felt_force)`` once per control period and applies the returned
muscle force (3,) [N, world] to the hand body, which moves the stylus through the grip (lab
plant: the compliant grip; ideal plant: welded), so the handle's force sensor reads what a hand
would apply. ``bind(device)`` gives a hand the device whose presence (dead-man) switch it sets.

- :class:`PerturbationHand` (`--device viewer`): the MuJoCo viewer's mouse perturbation,
  F = k m_h Δ - sqrt(k) m_h v (MuJoCo's perturbation spring, mjv_applyPerturbForce, with the
  hand's mass m_h: Δ is the drag of the grabbed point, v the hand's velocity); present while
  the perturbation is held.
- :class:`MouseHand` (`--device spacemouse`): a 3-D mouse moves the hand's intent, by rate or by
  position, and the hand follows it through the scripted surgeon's arm impedance
  F = k_h (x_intent - x) + c_h (v_intent - v) (sim.surgeon, van Beek et al. 2015).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Literal

import numpy as np


class _Hand:
    """What the plant and the metrics ask of a surgeon, for a hand without a task script."""

    phase = "by hand"
    pedal = False
    hold_window = None

    def __init__(self) -> None:
        self.hold_windows: list[tuple[float, float]] = []
        self._device: Any = None

    def bind(self, device: Any) -> None:
        self._device = device

    def _present(self, present: bool) -> None:
        if self._device is not None:
            self._device.hand_present = present


class PerturbationHand(_Hand):
    """The viewer's perturbation as the hand's muscle force; `grab()` gives the drag Δ (3,) [m,
    world] of the grabbed point (its target minus where it is), or None while nothing is held."""

    def __init__(self, grab: Callable[[], np.ndarray | None], stiffness: float, mass: float):
        super().__init__()
        self.grab, self.k, self.m = grab, stiffness, mass
        self._zero = np.zeros(3)
        self.force = np.zeros(3)  # the last muscle force [N]

    def bind(self, device: Any) -> None:
        super().bind(device)
        self._present(False)  # nobody holds the handle until the viewer's drag

    def step(self, t, hand_pos, hand_vel, felt_force) -> np.ndarray:  # type: ignore[no-untyped-def]
        delta = self.grab()
        self._present(delta is not None)  # the reading after this period
        if delta is None:
            self.force = self._zero
        else:
            km = self.k * self.m
            self.force = km * delta - math.sqrt(self.k) * self.m * np.asarray(hand_vel)
        return self.force


class MouseHand(_Hand):
    """A 3-D mouse's deflection `axes()` (3,) in [-1, 1], world frame, moves the hand's intent:
    ``rate``: v_intent = speed_m_s a; ``position``: x_intent = home + reach_m a. A deflection
    below `deadband` on an axis counts as none; the intent stays within reach_m of home."""

    def __init__(
        self,
        axes: Callable[[], np.ndarray],
        home: np.ndarray,
        dt: float,
        mode: Literal["rate", "position"],
        stiffness: float,
        damping: float,
        speed_m_s: float = 0.05,
        reach_m: float = 0.06,
        deadband: float = 0.05,
    ) -> None:
        super().__init__()
        if mode not in ("rate", "position"):
            raise ValueError(f"mode must be rate or position, got {mode!r}")
        self.axes, self.mode, self.dt = axes, mode, dt
        self.home = np.asarray(home, dtype=float).copy()
        self.intent = self.home.copy()
        self.k, self.c = stiffness, damping
        self.speed, self.reach, self.deadband = speed_m_s, reach_m, deadband

    def bind(self, device: Any) -> None:
        super().bind(device)
        self._present(True)

    def _deflection(self) -> np.ndarray:
        a = np.clip(np.asarray(self.axes(), dtype=float), -1.0, 1.0)
        return np.where(np.abs(a) < self.deadband, 0.0, a)

    def step(self, t, hand_pos, hand_vel, felt_force) -> np.ndarray:  # type: ignore[no-untyped-def]
        a, before = self._deflection(), self.intent
        if self.mode == "rate":
            target = before + self.speed * self.dt * a
        else:
            target = self.home + self.reach * a
        self.intent = self.home + np.clip(target - self.home, -self.reach, self.reach)
        v_intent = (self.intent - before) / self.dt
        return self.k * (self.intent - hand_pos) + self.c * (v_intent - np.asarray(hand_vel))
