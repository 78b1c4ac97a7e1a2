"""CPU-bound benchmarks of issue 6: control step per station, growth with DOF, lockstep speed.

* **Simulated patient and surgeon** (`sim_models`): `HeartMotion.state` (fixed rate, and with
  heart-rate variability and respiration) and `Surgeon.step`, µs per call, against their targets
  (10 and 100 µs).

* **Control step** (item 1): `ConsoleStation.step` and `SlaveStation.step` (dynamics, regressor,
  impedance model, BRAIC law, adaptation, safety layer, telemetry row) timed with perf_counter
  inside a lockstep table1 run, so every step sees the inputs it sees in the experiment (free
  motion, contact, the beating heart). p50 and p99 per run; spread over runs.
* **Growth with DOF** (item 2): the bare `Braic.step` on the 2-DOF slave, 3-DOF master and the
  6- and 7-DOF arms of sim/models, on a slowly moving state, µs per step, and the 7/3-DOF ratio
  per run.
* **Lockstep** (item 5): `sim.lockstep.run` realtime factor for table1 (simulated s per wall s),
  with the CPU time per tick split into its parts (thread CPU clock, so time the process spends
  descheduled on a loaded machine is left out of the split).
"""

# sim (MuJoCo, Pinocchio), rerun and zenoh are imported in the functions that use them, so that
# `bht bench --only SECTION` loads only what its section needs.

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np

from bht.bench.stats import over_runs, percentiles_us, spread
from common import jit
from common.braic import Braic
from common.config import PRESETS
from common.dynamics import RobotDynamics
from common.impedance import ImpedanceOutput

Progress = Callable[[str], None] | None


def _say(progress: Progress, msg: str) -> None:
    if progress is not None:
        progress(msg)


# ---- 0. the simulated patient and surgeon, per call ----------------------------------------------
HEART_TARGET_US = 10.0  # HeartMotion.state: a small share of a 1 ms lockstep tick
SURGEON_TARGET_US = 100.0  # Surgeon.step


def sim_models(calls: int, runs: int, progress: Progress = None) -> dict:
    """µs per call of the heart (plain and with HRV + respiration) and of the surgeon model."""
    from sim.heart import HeartConfig, HeartMotion
    from sim.surgeon import Surgeon, SurgeonConfig

    dt = 1e-3
    hearts = {
        "heart_state": HeartConfig(),
        "heart_state_hrv_resp": HeartConfig(hrv_fraction=0.05, respiration_mm=2.0),
    }
    per: dict[str, list[float]] = defaultdict(list)
    clock = time.perf_counter
    for r in range(runs):
        _say(progress, f"sim models: run {r + 1}/{runs} ({calls} calls each)")
        for name, cfg in hearts.items():
            heart = HeartMotion(cfg, 0)
            t0 = clock()
            for i in range(calls):
                heart.state(i * dt)
            per[name].append((clock() - t0) / calls * 1e6)
        s = Surgeon(SurgeonConfig(), np.random.default_rng(0), dt, np.zeros(3))
        x, v, f = np.zeros(3), np.zeros(3), np.array([-1.0, 0.0, 0.0])
        t0 = clock()
        for i in range(calls):
            s.step(i * dt, x, v, f)
        per["surgeon_step"].append((clock() - t0) / calls * 1e6)
    out: dict[str, Any] = {k: spread(v, digits=2) for k, v in per.items()}
    out["targets"] = {
        "heart_state_us": HEART_TARGET_US,
        "surgeon_step_us": SURGEON_TARGET_US,
        "heart_ok": max(out[k]["median"] for k in hearts) <= HEART_TARGET_US,
        "surgeon_ok": out["surgeon_step"]["median"] <= SURGEON_TARGET_US,
    }
    return out


# ---- 1. control step per station ---------------------------------------------------------------
class _TimedStep:
    """A station whose step() records its own duration (perf_counter) into `times`."""

    def __init__(self, station: Any, times: np.ndarray) -> None:
        self._station, self._times, self._i = station, times, 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._station, name)

    def step(self, t: float, reading: Any, sample: Any) -> Any:
        t0 = time.perf_counter()
        out = self._station.step(t, reading, sample)
        self._times[self._i] = time.perf_counter() - t0
        self._i += 1
        return out


STEP_TARGET_P50_US, STEP_TARGET_P99_US = 35.0, 100.0  # issue 17, per station
PATHS = ("compiled", "reference")  # common.jit: each figure on both, alternated in one run


def _paths() -> tuple[str, ...]:
    """The kernel paths this machine can run (the reference alone where numba is missing)."""
    return PATHS if jit.AVAILABLE else ("reference",)


def _speedup(per_path: dict[str, list[float]]) -> dict[str, float] | None:
    """Spread over runs of reference / compiled (a speed-up), or None without the compiled path."""
    if "compiled" not in per_path:
        return None
    return spread(r / c for r, c in zip(per_path["reference"], per_path["compiled"], strict=True))


def _one_station_run(cfg, n: int) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """Each station's step durations [s] over one lockstep run of cfg (n ticks)."""
    from console.role import CONSOLE
    from runtime.loop import StationLoop, bind_pair
    from runtime.transport import InProcessTransport
    from sim.lockstep import WIRE_OFFSET_S, ephemeral_keys
    from sim.scenario import build_console, build_slave
    from slave_station.role import SLAVE

    console, mdev = build_console(cfg)
    slave, sdev = build_slave(cfg)
    tc, ts = np.empty(n), np.empty(n)
    keys = ephemeral_keys()
    to_c, to_s = InProcessTransport.pair("console", "slave", 1)
    cl = StationLoop(CONSOLE, _TimedStep(console, tc), mdev, to_c, n,
                     wire_offset_s=WIRE_OFFSET_S, key=keys["console"],
                     peer_key=keys["slave"])  # fmt: skip
    sl = StationLoop(SLAVE, _TimedStep(slave, ts), sdev, to_s, n,
                     wire_offset_s=WIRE_OFFSET_S, key=keys["slave"],
                     peer_key=keys["console"])  # fmt: skip
    bind_pair(cl, sl)
    for i in range(n):
        t = i * cfg.dt
        to_c.deliver(i, t + WIRE_OFFSET_S)
        to_s.deliver(i, t + WIRE_OFFSET_S)
        tau_m, tau_s = cl.sense(i, t), sl.sense(i, t)
        cl.actuate(tau_m)
        sl.actuate(tau_s)
    return tc, ts


def station_steps(duration_s: float, runs: int, progress: Progress = None) -> dict:
    """p50/p99 [µs] of each station's step within lockstep table1 runs of duration_s (the step
    alone, timed inside the lockstep runner's two StationLoops: codec and filters left out), on
    the compiled path (the top-level figures) and on the reference path (``reference``), the
    two alternated run by run; ``speedup_p50``: reference / compiled per run."""
    from sim.scenario import load_config

    cfg = load_config("table1", [f"duration_s={duration_s}"])
    n = int(round(cfg.duration_s / cfg.dt))
    skip = min(1000, n // 10)  # the first second: caches and allocator warm up
    paths = _paths()
    per_run = {p: {"console": [], "slave": []} for p in paths}  # type: ignore[var-annotated]
    for r in range(runs):
        for path in paths:
            _say(progress, f"control step: run {r + 1}/{runs}, {path} ({duration_s:g} s of table1)")
            with jit.using(path):
                tc, ts = _one_station_run(cfg, n)
            per_run[path]["console"].append(percentiles_us(tc[skip:]))
            per_run[path]["slave"].append(percentiles_us(ts[skip:]))
    top = paths[0]
    out: dict[str, Any] = {"steps_per_run": n - skip, "runs": runs, "path": top}
    for role in ("console", "slave"):
        out[role] = over_runs(per_run[top][role], 1)
    if "compiled" in per_run:
        out["reference"] = {role: over_runs(per_run["reference"][role], 1)
                            for role in ("console", "slave")}  # fmt: skip
        out["speedup_p50"] = {
            role: _speedup({p: [x["p50_us"] for x in per_run[p][role]] for p in paths})
            for role in ("console", "slave")
        }
    out["gc"] = _gc_effect(cfg, n, skip, runs, progress)
    out["target_p50_us"], out["target_p99_us"] = STEP_TARGET_P50_US, STEP_TARGET_P99_US
    out["target_met"] = all(
        out[r]["p50_us"]["median"] <= STEP_TARGET_P50_US
        and out[r]["p99_us"]["median"] <= STEP_TARGET_P99_US
        for r in ("console", "slave")
    )
    return out


def _gc_effect(cfg, n: int, skip: int, runs: int, progress: Progress) -> dict:  # type: ignore[no-untyped-def]
    """The step's p99 and maximum [µs] on the default path with the collector as a script has it
    against frozen after start-up as the station processes do (bht.stations: gc.collect() then
    gc.freeze()), the two alternated run by run; the collections of generation 2 counted."""
    import gc

    modes = ("default", "frozen")
    res: dict[str, dict[str, list]] = {m: {"console": [], "slave": [], "gen2": []} for m in modes}
    for r in range(runs):
        for mode in modes:
            _say(progress, f"control step and gc: run {r + 1}/{runs}, collector {mode}")
            if mode == "frozen":
                gc.collect()
                gc.freeze()
            before = gc.get_stats()[2]["collections"]
            try:
                tc, ts = _one_station_run(cfg, n)
            finally:
                gen2 = gc.get_stats()[2]["collections"] - before
                gc.unfreeze()
            res[mode]["gen2"].append(gen2)
            for role, times in (("console", tc), ("slave", ts)):
                res[mode][role].append(percentiles_us(times[skip:], (50, 99, 100)))
    out: dict[str, Any] = {}
    for mode in modes:
        out[mode] = {role: over_runs(res[mode][role], 1) for role in ("console", "slave")}
        out[mode]["gen2_collections"] = spread(res[mode]["gen2"], 1)
    return out


# ---- 2. growth with DOF ------------------------------------------------------------------------
def dof_growth(steps: int, runs: int, progress: Progress = None) -> dict:
    """µs per bare BRAIC step on 2-, 3-, 6- and 7-DOF arms; 7-DOF / 3-DOF ratio per run, on the
    compiled path (top level) and the reference path (``reference``), alternated."""
    from sim.robots import ARM6, ARM7, MASTER, SLAVE

    specs = {"2dof": SLAVE, "3dof": MASTER, "6dof": ARM6, "7dof": ARM7}
    paths = _paths()
    ctrls: dict[str, dict[str, Any]] = {p: {} for p in paths}
    for name, spec in specs.items():
        dyn = RobotDynamics.from_mjcf(spec.mjcf, spec.ee_site, spec.task_axes, damping=0.05)
        for path in paths:
            with jit.using(path):
                ctrl = Braic(dyn, PRESETS["table1"].slave.gains, 1e-3, "slave")
            ctrls[path][name] = (dyn, ctrl, np.array(spec.home_qpos))
    per_run: dict[str, dict[str, list]] = {p: {name: [] for name in specs} for p in paths}
    ratios: dict[str, list[float]] = {p: [] for p in paths}
    clock = time.perf_counter
    for r in range(runs):
        _say(progress, f"DOF growth: run {r + 1}/{runs}")
        for path in paths:
            p50 = {}
            for name, (dyn, ctrl, q0) in ctrls[path].items():
                st = ctrl.initial_state(dyn.parameters())
                x0 = dyn.task_position(q0)
                ref = ImpedanceOutput(x=x0, v=np.zeros(dyn.k), a=np.zeros(dyn.k))
                w = np.linspace(1.0, 2.0, dyn.n)  # each joint swings at its own rate, 2 mrad
                times = np.empty(steps)
                for i in range(steps):
                    s = 1e-3 * i
                    q = q0 + 2e-3 * np.sin(w * s)
                    v = 2e-3 * w * np.cos(w * s)
                    t0 = clock()
                    st, _ = ctrl.step(st, q, v, ref, np.zeros(dyn.k))
                    times[i] = clock() - t0
                pr = percentiles_us(times[steps // 10 :])
                per_run[path][name].append(pr)
                p50[name] = pr["p50_us"]
            ratios[path].append(p50["7dof"] / p50["3dof"])
    top = paths[0]
    out: dict[str, Any] = {name: over_runs(v, 1) for name, v in per_run[top].items()}
    out["path"] = top
    out["ratio_7dof_to_3dof_p50"] = spread(ratios[top])
    if "compiled" in per_run:
        ref_ = {name: over_runs(v, 1) for name, v in per_run["reference"].items()}
        ref_["ratio_7dof_to_3dof_p50"] = spread(ratios["reference"])
        out["reference"] = ref_
        out["speedup_p50"] = {
            name: _speedup({p: [x["p50_us"] for x in per_run[p][name]] for p in paths})
            for name in specs
        }
    out["target_ratio"] = 3.0
    out["target_met"] = out["ratio_7dof_to_3dof_p50"]["median"] <= 3.0
    out["steps_per_run"], out["runs"] = steps, runs
    return out


# ---- 2b. the passivity layer, per tick -----------------------------------------------------------
PASSIVITY_TARGET_US = 20.0  # both ports of common.passivity per tick: 2 % of the 1 ms period


def passivity_cost(ticks: int, runs: int, progress: Progress = None) -> dict:
    """µs per tick of the TDPA layer as the stations run it with teleop.passivity = "tdpa": the
    console's handle velocity (J q') and master port, the slave's drift flow, port (keeping its
    input while it drifts) and drift update, on forces and velocities that make both controllers act part of the time; beside
    it, in the same run, the bare 2-DOF slave BRAIC step as the reference (ratio per run)."""
    from common.passivity import PortState, drift_flow, drift_step, keeps, port_step
    from sim.robots import MASTER, SLAVE

    md = RobotDynamics.from_mjcf(MASTER.mjcf, MASTER.ee_site, MASTER.task_axes, damping=0.05)
    sd = RobotDynamics.from_mjcf(SLAVE.mjcf, SLAVE.ee_site, SLAVE.task_axes, damping=0.05)
    ctrl = Braic(sd, PRESETS["table1"].slave.gains, 1e-3, "slave")
    q_m, q_s = np.array(MASTER.home_qpos), np.array(SLAVE.home_qpos)
    dt, clock = 1e-3, time.perf_counter
    per_run: dict[str, list[dict[str, float]]] = {"layer": [], "braic_slave": []}
    ratios = []
    for r in range(runs):
        _say(progress, f"passivity layer: run {r + 1}/{runs} ({ticks} ticks)")
        pm, ps, delta = PortState(), PortState(), [0.0, 0.0]
        t_layer, t_ref = np.empty(ticks), np.empty(ticks)
        st = ctrl.initial_state(sd.parameters())
        ref = ImpedanceOutput(x=sd.task_position(q_s), v=np.zeros(2), a=np.zeros(2))
        for i in range(ticks):
            s = i * dt
            qd = 0.05 * np.array([np.sin(3 * s), np.cos(2 * s), np.sin(s)])
            f = [np.sin(7 * s), 0.5 * np.cos(5 * s)]  # k_f f_env [N], master frame
            e_peer = 1e-4 * i if i % 4 == 0 else None  # energy arrives in lumps: PCs act at times
            t0 = clock()
            v = (md.jacobian(q_m) @ qd).tolist()[:2]
            pm, om = port_step(pm, [-x for x in f], v, e_peer, dt, "effort")
            flow = drift_flow(v, delta)
            ps, os_ = port_step(ps, f, flow, e_peer, dt, "flow", keeps(delta))
            delta = drift_step(delta, v, os_.flow, dt)
            t1 = clock()
            st, _ = ctrl.step(st, q_s, qd[:2], ref, np.zeros(2))
            t_ref[i], t_layer[i] = clock() - t1, t1 - t0
        a, b = percentiles_us(t_layer[ticks // 10 :]), percentiles_us(t_ref[ticks // 10 :])
        per_run["layer"].append(a)
        per_run["braic_slave"].append(b)
        ratios.append(a["p50_us"] / b["p50_us"])
    out: dict[str, Any] = {k: over_runs(v, 2) for k, v in per_run.items()}
    out["ratio_layer_to_braic_p50"] = spread(ratios)
    out["target_us"] = PASSIVITY_TARGET_US
    out["target_met"] = out["layer"]["p50_us"]["median"] <= PASSIVITY_TARGET_US
    out["ticks_per_run"], out["runs"] = ticks, runs
    return out


# ---- 5. lockstep simulation --------------------------------------------------------------------
LOCKSTEP_TARGET, PARALLEL_TARGET = 12.0, 20.0  # realtime factors, issue 17
# issue 12: on the lab plant, one process, no more than 25 % below the 4.6x the ideal plant had
# before the lab plant (docs/benchmarks.md)
LAB_LOCKSTEP_FLOOR = 0.75 * 4.6


def lockstep_speed(duration_s: float, runs: int, progress: Progress = None) -> dict:
    """Realtime factor of sim.lockstep.run(table1) per run, in one process and with --parallel,
    on the compiled path (top level) and the reference path (``reference``), the runs taking
    turns so that load drifts hit all, and the ideal plant's one-process figure beside the lab
    plant's (the default; issue 12's floor); one split of the compiled path's CPU per tick."""
    from sim import lockstep, parallel
    from sim.scenario import load_config

    cfg = load_config("table1", [f"duration_s={duration_s}"])
    ideal = load_config("table1", [f"duration_s={duration_s}", "plant.profile=ideal"])
    paths = _paths()
    rtf: dict[str, list[float]] = {p: [] for p in paths}
    rtf_ideal: list[float] = []
    rtf2: dict[str, list[float]] = {p: [] for p in paths}
    two = parallel.available()
    for r in range(runs):
        for path in paths:
            _say(progress, f"lockstep: run {r + 1}/{runs}, {path} (table1, {duration_s:g} s)")
            with jit.using(path):  # the --parallel child process inherits the switch
                rtf[path].append(lockstep.run(cfg).realtime_factor)
                if two:
                    rtf2[path].append(parallel.run_parallel(cfg).realtime_factor)
        _say(progress, f"lockstep: run {r + 1}/{runs}, {paths[0]}, ideal plant")
        with jit.using(paths[0]):
            rtf_ideal.append(lockstep.run(ideal).realtime_factor)
    ticks = round(cfg.duration_s / cfg.dt)
    top = paths[0]
    med = spread(rtf[top])
    out: dict[str, Any] = {
        "path": top,
        "two_process_realtime_factor": spread(rtf2[top]) if two else None,
        "two_process_target_met": (spread(rtf2[top])["median"] >= PARALLEL_TARGET) if two else None,
        "scenario": "table1",
        "duration_s": cfg.duration_s,
        "runs": runs,
        "realtime_factor": med,
        "us_per_tick": spread([1e6 * cfg.duration_s / f / ticks for f in rtf[top]], 1),
        "target": LOCKSTEP_TARGET,
        "two_process_target": PARALLEL_TARGET,
        "target_met": med["median"] >= LOCKSTEP_TARGET,
        "plant": cfg.plant.profile,
        "ideal_realtime_factor": spread(rtf_ideal),
        "lab_floor": LAB_LOCKSTEP_FLOOR,
        "lab_floor_met": med["median"] >= LAB_LOCKSTEP_FLOOR,
    }
    if "compiled" in rtf:
        out["reference"] = {
            "realtime_factor": spread(rtf["reference"]),
            "two_process_realtime_factor": spread(rtf2["reference"]) if two else None,
        }
        out["speedup"] = {  # compiled / reference realtime factor, per run
            "one_process": _speedup({"reference": rtf["compiled"], "compiled": rtf["reference"]}),
            "two_process": _speedup({"reference": rtf2["compiled"], "compiled": rtf2["reference"]})
            if two
            else None,
        }
    _say(progress, "lockstep: split of one run")
    with jit.using(top):
        out["split_cpu_us_per_tick"] = lockstep_split(cfg)
    return out


def start_cost(
    runs: int, progress: Progress = None, launch: Callable[..., Any] | None = None
) -> dict:
    """Wall seconds for a fresh interpreter to import the stack and build both stations with
    their lab devices (every kernel called once): compiled with an empty Numba cache (the first
    run after install: every kernel compiled), compiled with that cache filled (every later
    run), and the reference path; the cache in a temporary NUMBA_CACHE_DIR, not the tree's.
    launch: how a run is started (subprocess.run; tests hand in a fake)."""
    import os
    import subprocess
    import sys
    import tempfile

    launch = subprocess.run if launch is None else launch
    code = (
        "from sim.scenario import build_console, build_slave, load_config\n"
        "c = load_config('table1', ['duration_s=1']); build_console(c); build_slave(c)\n"
    )
    out: dict[str, list[float]] = {"cold_s": [], "warm_s": [], "reference_s": []}
    for r in range(runs):
        with tempfile.TemporaryDirectory(prefix="bht-numba-") as cache:
            for key, path in (("cold_s", "compiled"), ("warm_s", "compiled"),
                              ("reference_s", "reference")):  # fmt: skip
                _say(progress, f"start cost: run {r + 1}/{runs}, {key[:-2]}")
                env = {**os.environ, jit.ENV: path, "NUMBA_CACHE_DIR": cache}
                t0 = time.perf_counter()
                launch([sys.executable, "-c", code], env=env, check=True)
                out[key].append(time.perf_counter() - t0)
    res: dict[str, Any] = {k: spread(v) for k, v in out.items()}
    res["cold_minus_warm_s"] = spread(
        c - w for c, w in zip(out["cold_s"], out["warm_s"], strict=True)
    )
    res["warm_minus_reference_s"] = spread(
        w - r for w, r in zip(out["warm_s"], out["reference_s"], strict=True)
    )
    res["runs"] = runs
    return res


def lockstep_split(cfg) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """Thread-CPU µs per tick of each part of a lockstep tick (the parts are wrapped in timers,
    which add about 1 µs per call; 'total' is the unwrapped-equivalent sum)."""
    from sim import lockstep
    from sim.scenario import build_console, build_slave

    acc: defaultdict[str, float] = defaultdict(float)
    clock = time.thread_time

    def timed(obj: Any, name: str, key: str) -> None:
        f = getattr(obj, name)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return f(*args, **kwargs)
            finally:
                acc[key] += clock() - t0

        setattr(obj, name, wrapper)

    parts = {  # station: its parts; device: its parts (key prefix, attribute path)
        "console": (("impedance", "braic"), "master", (("surgeon", "step"),)),
        "slave": (("impedance", "braic"), "slave", (("heart", "stage_states"),)),
    }

    def instrumented(build, role: str):  # type: ignore[no-untyped-def]
        inner, dev_name, dev_parts = parts[role]

        def make(c):  # type: ignore[no-untyped-def]
            station, dev = build(c)
            timed(station, "step", f"{role}.step")
            for attr in inner:
                timed(getattr(station, attr), "step", f"{role}.step/{attr}")
            timed(dev, "read", f"{dev_name}.read")
            timed(dev, "write", f"{dev_name}.write")
            for attr, method in dev_parts:
                timed(getattr(dev, attr), method, f"{dev_name}.write/{attr}")
            return station, dev

        return make

    console, slave = instrumented(build_console, "console"), instrumented(build_slave, "slave")
    saved = lockstep.build_console, lockstep.build_slave
    lockstep.build_console, lockstep.build_slave = console, slave  # type: ignore[assignment]
    try:
        c0 = clock()
        lockstep.run(cfg)
        total = clock() - c0
    finally:
        lockstep.build_console, lockstep.build_slave = saved
    ticks = round(cfg.duration_s / cfg.dt)
    out = {k: round(1e6 * v / ticks, 1) for k, v in acc.items()}
    top = sum(v for k, v in acc.items() if "/" not in k)
    out["loop_rest"] = round(1e6 * (total - top) / ticks, 1)
    out["total"] = round(1e6 * total / ticks, 1)
    return out
