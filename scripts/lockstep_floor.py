"""The library-call floor of one lockstep tick on the lab plant, and the ceilings that the
present parts of a tick leave (docs/benchmarks.md).

1. Only the MuJoCo and Pinocchio calls a table1 tick makes, on the real models of a lockstep
   run, timed in a loop: the master plant's substeps (mj_jacSite, mj_step2, mj_step1, and the
   last Jacobian), the slave plant's (mj_step2, mj_step1, mj_jacSite, and the final
   acceleration stage), and each station's Pinocchio calls (the frame Jacobian and its time
   variation, the two regressor calls). Whatever a tick costs above this sum is the Python and
   the kernels' dispatch around the calls: the ceiling on the realtime factor while those calls
   stay library calls.
2. Each part of a tick as the code has it, called alone in a loop on the run's last state (warm
   caches, nothing else between two calls): the two station steps, the two driver reads and the
   two driver writes (the plants, with their surgeon and heart), and the codec (encode, tag,
   verify and decode of one sample each way). Their sum against the same run's tick, in the
   loop: the ratio is what the rest of the tick (the other parts' code and data) costs each part
   in the caches. The ceilings printed are what one process (the sum) and ``--parallel`` (the
   larger of the two stations' own parts) would reach if everything else cost nothing.

    python scripts/lockstep_floor.py [--reps N]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import mujoco
import numpy as np
import pinocchio as pin

from common.messages import OperatingState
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

    seconds = 4.0
    run = lockstep.run(load_config("table1", [f"duration_s={seconds}"]), tick_hook=keep)
    tick_us = run.wall_s / (seconds * 1e3) * 1e6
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
    # part 2 runs first, on the run's last state (part 1 steps the plants with no controller);
    # its writes hold one torque for a while, so the plants are put back before part 1
    inputs = ("qpos", "qvel", "ctrl", "qfrc_applied", "xfrc_applied")
    saved = [{k: getattr(p.data, k).copy() for k in inputs} for p in (mp, sp)]
    reps = max(args.reps // 10, 100)
    own = {
        "console": _parts(loops["console"], loops["slave"], reps),
        "slave": _parts(loops["slave"], loops["console"], reps),
    }
    for state, p in zip(saved, (mp, sp), strict=True):
        for k, value in state.items():
            getattr(p.data, k)[:] = value
        mujoco.mj_forward(p.model, p.data)
    got = {name: _time(f, args.reps) for name, f in parts.items()}
    total = sum(got.values())
    print("1. the library calls of a tick")
    for name, us in got.items():
        print(f"  {name:<28} {us:6.1f} µs")
    print(f"library calls per tick {total:.1f} µs: realtime factor ceiling {1e3 / total:.1f}x")
    print("2. the present parts of a tick, each alone")
    for role, part in own.items():
        for name, us in part.items():
            print(f"  {role + ' ' + name:<28} {us:6.1f} µs")
    alone = sum(sum(p.values()) for p in own.values())
    print(f"sum alone {alone:.1f} µs per tick, ceiling {1e3 / alone:.1f}x in one process; in the "
          f"loop a tick takes {tick_us:.1f} µs ({tick_us / alone:.2f}x the sum)")  # fmt: skip
    for name in ("step", "step + write"):
        keys = name.split(" + ")
        one = sum(own[r][k] for r in own for k in keys)
        two = max(sum(own[r][k] for k in keys) for r in own)
        print(f"  {name + ' alone':<28} ceiling {1e3 / one:5.1f}x in one process, "
              f"{1e3 / two:5.1f}x with --parallel")  # fmt: skip


def _parts(loop, peer, reps: int) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """One station's parts of a tick, each called alone (µs per call): its step on its last
    reading (without a new peer sample), its driver's read and write (the plant advancing under the step's torque), and its
    codec: its own sample encoded and tagged, the peer's verified and decoded."""
    tau, out, reading, t = _step(loop)
    _, peer_out, _, _ = _step(peer)
    role = loop.role
    peer_buf = peer.role.encode(peer_out, peer.station_id, peer.wire_epoch, peer.key)

    def codec() -> None:
        role.encode(out, loop.station_id, loop.wire_epoch, loop.key)
        role.decode(peer_buf, peer.station_id, key=loop.peer_key)

    if loop.station.state == OperatingState.FAULT:
        raise SystemExit(f"the {role.name} station is in FAULT: its step would not be the tick's")
    return {
        "step": _time(lambda: loop.station.step(t, reading, None), reps),
        "read": _time(loop.device.read, reps),
        "write": _time(lambda: loop.device.write(tau), reps),
        "codec": _time(codec, reps),
    }


def _step(loop):  # type: ignore[no-untyped-def]
    """(torque, sample, reading, time) of one more step of the loop's station."""
    reading, t = loop.device.read(), loop.device.t
    tau, out, _ = loop.station.step(t, reading, None)
    return tau, out, reading, t


if __name__ == "__main__":
    main()
