"""Cost of one full control step per station (dynamics + regressor + impedance + law + adaptation).

Prints p50/p99 in microseconds for the 3-DOF master (console) and the 2-DOF slave station step,
measured on recorded-like inputs, and the DOF growth of the bare BRAIC step on 2/3/6/7-DOF arms.
Figures depend on the machine; the README quotes one run with its machine.
"""

from __future__ import annotations

import json
import platform
import sys
import time

import numpy as np

from common.braic import Braic
from common.config import PRESETS
from common.devices import Reading
from common.dynamics import RobotDynamics
from common.impedance import ImpedanceOutput
from common.messages import MasterSample, OperatingState, SlaveSample
from console.station import ConsoleStation
from sim.robots import ARM6, ARM7, MASTER, SLAVE
from sim.scenario import load_config, master_dynamics, slave_dynamics
from slave_station.station import SlaveStation

N = 20000


def _stats(samples: np.ndarray) -> dict[str, float]:
    us = 1e6 * samples
    return {
        "p50_us": round(float(np.percentile(us, 50)), 1),
        "p99_us": round(float(np.percentile(us, 99)), 1),
    }


def bench_stations() -> dict[str, dict[str, float]]:
    cfg = load_config("table1")
    bil = cfg.bilateral()
    md, sd = master_dynamics(), slave_dynamics()
    console = ConsoleStation(bil, md, md.parameters(), 1e-3, md.task_position(MASTER.home_qpos))
    slave = SlaveStation(bil, sd, sd.parameters(), 1e-3, sd.task_position(SLAVE.home_qpos))
    rng = np.random.default_rng(0)
    qm, qs = np.array(MASTER.home_qpos), np.array(SLAVE.home_qpos)
    out = {}
    for name, station, q, n, msg in (
        (
            "console",
            console,
            qm,
            3,
            lambda i: SlaveSample(
                i, i * 1e-3, OperatingState.ENGAGED, np.array([1.0, 0, 0]), np.zeros(3), np.zeros(3)
            ),
        ),
        (
            "slave",
            slave,
            qs,
            2,
            lambda i: MasterSample(
                i,
                i * 1e-3,
                OperatingState.ENGAGED,
                np.array([0.01, 0, 0]),
                np.zeros(3),
                np.zeros(3),
            ),
        ),
    ):
        times = np.empty(N)
        for i in range(N):
            r = Reading(
                i * 1e-3,
                q + 1e-3 * rng.standard_normal(n),
                1e-2 * rng.standard_normal(n),
                0.1 * rng.standard_normal(n),
            )
            m = msg(i)
            t0 = time.perf_counter()
            station.step(i * 1e-3, r, m)
            times[i] = time.perf_counter() - t0
        out[name] = _stats(times[1000:])
    return out


def bench_dof() -> dict[str, dict[str, float]]:
    out = {}
    for spec in (SLAVE, MASTER, ARM6, ARM7):
        dyn = RobotDynamics.from_mjcf(spec.mjcf, spec.ee_site, spec.task_axes, damping=0.05)
        ctrl = Braic(dyn, PRESETS["table1"].slave.gains, 1e-3, "slave")
        st = ctrl.initial_state(dyn.parameters())
        q = np.array(spec.home_qpos)
        x0 = dyn.task_position(q)
        k = dyn.k
        ref = ImpedanceOutput(x=x0, v=np.zeros(k), a=np.zeros(k))
        times = np.empty(5000)
        for i in range(times.size):
            t0 = time.perf_counter()
            st, _ = ctrl.step(st, q, np.zeros(dyn.n), ref, np.zeros(k))
            times[i] = time.perf_counter() - t0
        out[f"{dyn.n}dof"] = _stats(times[500:])
    return out


def main() -> int:
    res = {
        "machine": f"{platform.machine()} {platform.processor() or ''} python {sys.version.split()[0]}",
        "station_step": bench_stations(),
        "braic_step_by_dof": bench_dof(),
    }
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
