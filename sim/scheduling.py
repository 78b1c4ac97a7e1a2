"""Band scheduling measured (heart_band.schedule; docs/heart.md, Scheduling): the `ramp` scenario
(60 -> 150 bpm on table1's tuning) with the impedances fixed and re-designed online, and how
bumpless each switch is for the hand (scripts/scheduling_compare.py, tests/sim/test_scheduling.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim.lockstep import RunResult, run
from sim.scenario import load_config

WINDOW_S = 0.5  # the per-tick changes a switch is compared with: this long either side [s]


def run_ramp(schedule: bool, extra: tuple[str, ...] = ()) -> tuple[RunResult, dict[str, list]]:
    """The ramp run and the ticks at which each station switched its impedance model."""
    cfg = load_config("ramp", [f"heart_band.schedule={str(schedule).lower()}", *extra])
    switches: dict[str, list] = {"console": [], "slave": []}
    wrapped: set[str] = set()

    def observe(_i: int, console: Any, slave: Any) -> None:
        for name, st in (("console", console), ("slave", slave)):
            if name in wrapped:
                continue
            wrapped.add(name)
            original = st.reschedule

            def spy(new_cfg, st=st, original=original, name=name) -> None:  # type: ignore[no-untyped-def]
                switches[name].append((int(round(st.row[0] / cfg.dt)) + 1, new_cfg.heart_band))
                original(new_cfg)

            st.reschedule = spy

    return run(cfg, observe=observe), switches


def switch_steps(result: RunResult, ticks: list[int]) -> list[dict[str, float]]:
    """For each switch tick k: the change of the true f_sur (x) from tick k-1 to k+1 (the
    console's model acts from its step at k) against the largest change over two ticks within
    WINDOW_S either side, the switch left out [N]."""
    f = result.f_sur_true[:, 0]
    d2 = np.abs(f[2:] - f[:-2])  # d2[i] = |f[i+2] - f[i]|
    w = int(round(WINDOW_S / result.config.dt))
    out = []
    for k in ticks:
        around = np.r_[d2[max(0, k - 1 - w) : k - 3], d2[k + 1 : k - 1 + w]]
        out.append({"t_s": k * result.config.dt, "step_n": float(d2[k - 1]),
                    "max_around_n": float(around.max())})  # fmt: skip
    return out
