"""The library-call floor of one lockstep tick on the lab plant (docs/benchmarks.md).

Only the MuJoCo and Pinocchio calls a table1 tick makes, on the real models of a lockstep run,
timed in a loop: the master plant's substeps (mj_jacSite, mj_step2, mj_step1, and the last
Jacobian), the slave plant's (mj_step2, mj_step1, mj_jacSite, and the final acceleration
stage), and each station's Pinocchio calls (the frame Jacobian and its time variation, the two
regressor calls). Whatever a tick costs above this sum is the Python and the kernels' dispatch
around the calls: the ceiling on the realtime factor while those calls stay library calls.

    python scripts/lockstep_floor.py [--reps N]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import mujoco
import numpy as np
import pinocchio as pin

from sim import lockstep
from sim.scenario import load_config


def _time(f: Callable[[], None], reps: int) -> float:
    for _ in range(200):
        f()
    t0 = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - t0) / reps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=20000, help="timed repetitions per part")
    args = ap.parse_args()
    if args.reps < 100:
        ap.error(f"--reps must be at least 100, got {args.reps}")
    loops = {}

    def keep(_k, console, slave):  # type: ignore[no-untyped-def]
        loops["console"], loops["slave"] = console, slave

    lockstep.run(load_config("table1", ["duration_s=2"]), tick_hook=keep)
    mp, sp = loops["console"].device.plant, loops["slave"].device.plant

    def master() -> None:
        m, d = mp.model, mp.data
        for _ in range(mp.substeps):
            mujoco.mj_jacSite(m, d, mp._jac, None, mp._ee_id)
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)
        mujoco.mj_jacSite(m, d, mp._jac, None, mp._ee_id)

    def slave() -> None:
        m, d = sp.model, sp.data
        for _ in range(sp.substeps):
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)
            mujoco.mj_jacSite(m, d, sp._jac, None, sp.site_id)
        mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_VEL, 0)

    def station(role: str) -> Callable[[], None]:
        dyn = loops[role].station.braic.dyn
        q, v, w = np.full(dyn.n, 0.3), np.full(dyn.n, 0.01), np.zeros(dyn.n)
        m, d, fid, frame = dyn.model, dyn._data, dyn._fid, pin.LOCAL_WORLD_ALIGNED

        def calls() -> None:
            pin.computeJointJacobiansTimeVariation(m, d, q, v)
            pin.updateFramePlacement(m, d, fid)
            pin.getFrameJacobian(m, d, fid, frame)
            pin.getFrameJacobianTimeVariation(m, d, fid, frame)
            pin.computeJointTorqueRegressor(m, d, q, w, w)
            pin.computeJointTorqueRegressor(dyn._model0, dyn._data0, q, w, dyn._zeros)

        return calls

    parts = {
        "master plant (MuJoCo)": master,
        "slave plant (MuJoCo)": slave,
        "console station (Pinocchio)": station("console"),
        "slave station (Pinocchio)": station("slave"),
    }
    got = {name: _time(f, args.reps) for name, f in parts.items()}
    total = sum(got.values())
    for name, us in got.items():
        print(f"  {name:<28} {us:6.1f} µs")
    print(f"library calls per tick {total:.1f} µs: realtime factor ceiling {1e3 / total:.1f}x")


if __name__ == "__main__":
    main()
