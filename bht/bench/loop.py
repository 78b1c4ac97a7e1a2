"""Benchmarks 4 (real-time loop) and 6 (recording) of docs/benchmarks.md.

**Loop** (`run_loop`): the two real station processes (`python -m bht.cli console` / `... slave`,
the command lines of `bht demo`: free loopback ports, one Rerun recording id, `--save` to a .rrd
in a temporary folder, so Zenoh and the Rerun logger processes really run). Full mode: 3 runs of
20 s (60 s of loop per station in all); quick: 1 run of 8 s. Per station, each figure is the spread
(median/min/max) over runs of the station's own loop statistics (runtime.realtime.LoopStats), and
`pooled` gives the same figures over all runs together (jitter recomputed from the tick start
times of every run's `<role>_link.npy`): the "over 60 s" figure of the issue, on which the targets
(miss fraction <= 0.5 %, period jitter p99 <= 300 us) are judged.

* ``deadline_misses``: ticks started more than one period after their deadline (LoopStats);
  ``skipped_periods``: periods dropped when a tick was over 50 ms late (the ticker re-bases its
  schedule; such a stall is not counted as a miss by LoopStats). ``miss_fraction`` counts both:
  (misses + skipped) / (cycles + skipped).
* Load averages (os.getloadavg: 1, 5, 15 min) at the start and the end: the machine is shared.

**Recording** (`run_recording`):

* ``per_tick``: what the control thread spends per tick to log, measured in this process with
  time.perf_counter around the station's logging block (the row copy, the 3-D scene every 40th
  tick, `TelemetrySink.push` into the shared-memory ring; the sink's logger process runs and
  writes a .rrd meanwhile), paced at 1 kHz by runtime.realtime.Ticker as in a station. Baselines in
  the same run, same rows and entity paths, to a Rerun file sink: ``rr_log`` (one `rec.log` of
  `rr.Scalars` per scalar entity per tick, plus the scene) and ``send_columns_50`` (rows buffered
  in numpy in the control thread and sent every 50 ticks with one `rec.send_columns` per entity:
  cheap on average, but each 50th tick pays for all). Figures: p50/p99/mean/max in us.
* ``size``: bytes of the .rrd each station wrote (as `--save` writes it) and of the two merged
  by `rerun rrd optimize` (what `bht demo` keeps), scaled to one minute of loop (cycles x dt), in
  MB/min (MB = 1e6 bytes), from a run_loop result when given, else from a dedicated short run.

    python -m bht.bench.loop [--quick]     # prints the JSON of both
"""

# sim (MuJoCo, Pinocchio), rerun and zenoh are imported in the functions that use them, so that
# `bht bench --only SECTION` loads only what its section needs.

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from bht.bench.stats import over_runs, percentiles_us, spread
from bht.keys import write_key_file
from bht.procs import free_ports, rerun_exe
from common.errors import BhtError
from runtime.loop import LINK_FIELDS, SCENE_PERIOD_TICKS
from runtime.realtime import Ticker, raise_thread_priority

Progress = Callable[[str], None] | None
ROLES = ("console", "slave")
CONFIG = "table1"
MISS_FRACTION_TARGET = 0.005
JITTER_P99_TARGET_US = 300.0
LATENCY_P99_TARGET_US = 2000.0  # one-way, sender's tick start to the receiver's take
FULL_RUNS, FULL_DURATION_S = 3, 20.0
QUICK_RUNS, QUICK_DURATION_S = 1, 8.0
SIZE_RUN_S = {True: 4.0, False: 20.0}  # dedicated recording-size run, when no loop result
START_ALLOWANCE_S = 60.0  # start-up (imports, Zenoh, logger, peer wait) and shutdown per run
STOP_GRACE_S = 15.0
BATCH_TICKS = 50


def _say(progress: Progress, msg: str) -> None:
    if progress is not None:
        progress(msg)


def _loadavg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# ------------------------------------------------------------------------------- station pair


@contextmanager
def _terminate_as_exit() -> Iterator[None]:
    """SIGTERM raises SystemExit in the main thread (so `finally` stops the children)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum, _frame):
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextmanager
def _control_priority(rt_priority: int = 10) -> Iterator[str]:
    """The calling thread gets the stations' control-thread policy (runtime.realtime), then back."""

    tid = threading.get_native_id()
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    nice = os.getpriority(os.PRIO_PROCESS, tid)
    try:
        yield raise_thread_priority(rt_priority)
    finally:
        try:
            os.sched_setscheduler(0, policy, param)
            os.setpriority(os.PRIO_PROCESS, tid, nice)
        except OSError:  # pragma: no cover - a lower nice cannot always be restored
            pass


def _stop(procs: dict[str, subprocess.Popen], grace_s: float = STOP_GRACE_S) -> None:
    """SIGTERM every running child, wait boundedly, SIGKILL what is left."""
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    end = time.monotonic() + grace_s
    for p in procs.values():
        try:
            p.wait(max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def _station_cmd(role: str, duration_s: float, d: Path, ports, session: str, rid: str):
    pc, ps = ports
    endpoints = {
        "console": ["--zenoh-listen", f"tcp/127.0.0.1:{pc}"],
        "slave": ["--zenoh-listen", f"tcp/127.0.0.1:{ps}",
                  "--zenoh-connect", f"tcp/127.0.0.1:{pc}"],
    }  # fmt: skip
    return [
        sys.executable, "-m", "bht.cli", role, "--duration", str(duration_s),
        "--session", session, "--config", CONFIG, "--recording-id", rid, "--out", str(d),
        "--wait-peer", "30", "--quiet", *endpoints[role], "--save", str(d / f"{role}.rrd"),
        "--key-file", str(d / "session.key"),  # authenticated, as `bht demo` runs them
    ]  # fmt: skip


def run_pair(duration_s: float, d: Path) -> dict:
    """Run console + slave once for duration_s, as `bht demo` does, writing into folder d.

    Returns per role the station's JSON (loop, link, rerun stats) plus `rrd_bytes` and the tick
    start times (`starts`, s); `wall_s` (launch to both exited); `merged_bytes` (rrd optimize).
    Raises BhtError if a station fails; never leaves a child running.
    """

    session, rid = f"bench{os.getpid()}{uuid.uuid4().hex[:6]}", str(uuid.uuid4())
    write_key_file(d / "session.key", force=True)
    ports = free_ports(2)
    procs: dict[str, subprocess.Popen] = {}
    logs = {r: d / f"{r}.log" for r in ROLES}
    t0 = time.monotonic()
    try:
        with _terminate_as_exit():
            for role in ROLES:
                with open(logs[role], "wb") as log:
                    procs[role] = subprocess.Popen(
                        _station_cmd(role, duration_s, d, ports, session, rid),
                        stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                    )  # fmt: skip
            _wait_pair(procs, t0 + duration_s + START_ALLOWANCE_S)
    finally:
        _stop(procs)
    wall = time.monotonic() - t0
    bad = {r: p.returncode for r, p in procs.items() if p.returncode != 0}
    if bad:
        tails = {r: logs[r].read_text(errors="replace")[-800:] for r in bad}
        raise BhtError(f"bench loop: station(s) failed {bad}: {tails}")
    out: dict = {"wall_s": wall, "duration_s": duration_s}
    for role in ROLES:
        info = json.loads((d / f"{role}.json").read_text())
        info["rrd_bytes"] = (d / f"{role}.rrd").stat().st_size
        link = np.load(d / f"{role}_link.npy")
        info["starts"] = link[:, 0]
        info["latency_ms"] = link[:, 2]  # NaN on ticks with no fresh sample
        out[role] = info
    out["merged_bytes"] = _merged_bytes([d / f"{r}.rrd" for r in ROLES], d / "merged.rrd")
    return out


def _wait_pair(procs: dict[str, subprocess.Popen], deadline: float) -> None:
    """Until both exit; stop early if one fails or the deadline passes (the caller stops all)."""
    while any(p.poll() is None for p in procs.values()):
        if any(p.poll() not in (None, 0) for p in procs.values()):
            return
        if time.monotonic() > deadline:
            raise BhtError("bench loop: the stations overran their time")
        time.sleep(0.1)


def _merged_bytes(parts: list[Path], dst: Path) -> int | None:
    r = subprocess.run(
        [rerun_exe(), "rrd", "optimize", *map(str, parts), "-o", str(dst)],
        capture_output=True, timeout=120,
    )  # fmt: skip
    return dst.stat().st_size if r.returncode == 0 and dst.exists() else None


# -------------------------------------------------------------------------------------- loop


def run_loop(
    quick: bool = False,
    progress: Progress = None,
    duration_s: float | None = None,
    runs: int | None = None,
) -> dict:
    """Benchmark 4: loop timing of both stations with Zenoh and Rerun logging (module docstring).

    duration_s, runs: override the mode's 3 x 20 s (full) or 1 x 8 s (quick).
    """
    dur = duration_s or (QUICK_DURATION_S if quick else FULL_DURATION_S)
    n = runs or (QUICK_RUNS if quick else FULL_RUNS)
    load_start, t0 = _loadavg(), time.monotonic()
    results = []
    for i in range(n):
        _say(progress, f"loop: run {i + 1}/{n}, both stations for {dur:g} s")
        with tempfile.TemporaryDirectory(prefix="bht-bench-loop-") as tmp:
            res = run_pair(dur, Path(tmp))
        res["load_avg_end"] = _loadavg()
        results.append(res)
    stations = {role: _station_figures(role, results) for role in ROLES}
    met = all(all(s["targets"].values()) for s in stations.values())
    return {
        "config": CONFIG,
        "runs": n,
        "duration_s": dur,
        "cpu_count": os.cpu_count(),
        "load_avg_start": load_start,
        "load_avg_end": _loadavg(),
        "wall_s": round(time.monotonic() - t0, 1),
        "stations": stations,
        "targets": {
            "miss_fraction_max": MISS_FRACTION_TARGET,
            "period_jitter_p99_max_us": JITTER_P99_TARGET_US,
            "latency_p99_max_us": LATENCY_P99_TARGET_US,
            "judged_on": "pooled",
            "met": met,
        },
        "recording_files": [_files(r) for r in results],
    }


def _files(r: dict) -> dict:
    """What run_recording needs of one run: bytes written and loop time covered per station."""
    out: dict = {"wall_s": round(r["wall_s"], 2), "merged_optimized_bytes": r["merged_bytes"]}
    for role in ROLES:
        out[role] = {
            "bytes": r[role]["rrd_bytes"],
            "loop_s": r[role]["loop"]["cycles"] * r[role]["dt"],
        }
    return out


def _station_figures(role: str, results: list[dict]) -> dict:
    loops = [r[role]["loop"] for r in results]
    per_run = [
        {
            "cycles": lp["cycles"],
            "deadline_misses": lp["deadline_misses"],
            "skipped_periods": lp["skipped"],
            "miss_fraction": _miss_fraction(lp["cycles"], lp["deadline_misses"], lp["skipped"]),
            "period_jitter_p50_us": lp["period_jitter_p50_us"],
            "period_jitter_p99_us": lp["period_jitter_p99_us"],
            "period_jitter_max_us": lp["period_jitter_max_us"],
            "lateness_p99_us": lp["lateness_p99_us"],
            "work_p50_us": lp["work_p50_us"],
            "work_p99_us": lp["work_p99_us"],
        }
        for lp in loops
    ]
    fig = over_runs(per_run)
    fig["miss_fraction"] = spread((r["miss_fraction"] for r in per_run), digits=6)
    pooled = _pooled(role, results)
    fig["pooled"] = pooled
    fig["wall_s"] = spread(r["wall_s"] for r in results)
    fig["rerun_rows_dropped"] = sum(
        r[role].get("rerun", {}).get("rows_dropped", 0) for r in results
    )
    fig["rt_policy"] = results[0][role].get("rt_policy")
    fig["targets"] = {
        "miss_fraction_ok": pooled["miss_fraction"] <= MISS_FRACTION_TARGET,
        "period_jitter_p99_ok": pooled["period_jitter_p99_us"] <= JITTER_P99_TARGET_US,
        "latency_p99_ok": pooled["latency_p99_us"] <= LATENCY_P99_TARGET_US,
    }
    return fig


def _miss_fraction(cycles: int, misses: int, skipped: int) -> float:
    periods = cycles + skipped
    return (misses + skipped) / periods if periods else 0.0


def _pooled(role: str, results: list[dict]) -> dict:
    """The figures over all runs' ticks together (jitter from each run's tick start times)."""
    jit = []
    for r in results:
        s = r[role]["starts"]
        if s.size > 1:
            jit.append(np.abs(np.diff(s) - r[role]["dt"]))
    j = np.concatenate(jit) if jit else np.zeros(1)
    lat = np.concatenate([r[role]["latency_ms"] for r in results]) * 1e-3  # [s]
    lat = lat[np.isfinite(lat)]
    pl = percentiles_us(lat, (50, 99)) if lat.size else {"p50_us": math.nan, "p99_us": math.nan}
    cycles = sum(r[role]["loop"]["cycles"] for r in results)
    misses = sum(r[role]["loop"]["deadline_misses"] for r in results)
    skipped = sum(r[role]["loop"]["skipped"] for r in results)
    p = percentiles_us(j, (50, 99, 100))
    return {
        "cycles": cycles,
        "deadline_misses": misses,
        "skipped_periods": skipped,
        "miss_fraction": round(_miss_fraction(cycles, misses, skipped), 6),
        "period_jitter_p50_us": round(p["p50_us"], 2),
        "period_jitter_p99_us": round(p["p99_us"], 2),
        "period_jitter_max_us": round(p["p100_us"], 2),
        "latency_p50_us": round(pl["p50_us"], 2),
        "latency_p99_us": round(pl["p99_us"], 2),
    }


# --------------------------------------------------------------------------------- recording


def run_recording(
    quick: bool = False,
    progress: Progress = None,
    loop_result: dict | None = None,
    ticks: int | None = None,
) -> dict:
    """Benchmark 6: per-tick logging cost on the control thread, and recording size per minute.

    loop_result: a run_loop result whose recording files give the size (saves a station run);
    ticks: paced ticks per cost measurement (default 1000 quick, 5000 full).
    """
    n_runs = 1 if quick else 3
    n = ticks or (1000 if quick else 5000)
    per_tick = {role: _per_tick(role, n, n_runs, progress) for role in ROLES}
    if loop_result is not None:
        files, source = loop_result["recording_files"], "run_loop"
    else:
        dur = SIZE_RUN_S[quick]
        _say(progress, f"recording: both stations for {dur:g} s (size per minute)")
        with tempfile.TemporaryDirectory(prefix="bht-bench-rec-") as tmp:
            files, source = [_files(run_pair(dur, Path(tmp)))], f"dedicated {dur:g} s run"
    return {"per_tick": per_tick, "size": _size(files, source)}


def _size(files: list[dict], source: str) -> dict:
    def mb_min(nbytes: float, loop_s: float) -> float:
        return nbytes / loop_s * 60.0 / 1e6

    out: dict = {"source": source, "runs": len(files)}
    for role in ROLES:
        out[f"{role}_mb_per_min"] = spread(
            mb_min(f[role]["bytes"], f[role]["loop_s"]) for f in files
        )
        out[f"{role}_bytes"] = [f[role]["bytes"] for f in files]
        out[f"{role}_loop_s"] = [f[role]["loop_s"] for f in files]
    out["total_mb_per_min"] = spread(
        sum(mb_min(f[r]["bytes"], f[r]["loop_s"]) for r in ROLES) for f in files
    )
    merged = [f for f in files if f.get("merged_optimized_bytes")]
    if merged:
        loop_s = [max(f[r]["loop_s"] for r in ROLES) for f in merged]
        out["merged_optimized_mb_per_min"] = spread(
            mb_min(f["merged_optimized_bytes"], s) for f, s in zip(merged, loop_s, strict=True)
        )
    return out


def _per_tick(role: str, n: int, n_runs: int, progress: Progress) -> dict:
    """Cost of the station's logging block vs. rerun called on the control thread."""
    from sim.scenario import build_console, build_slave, load_config

    cfg = load_config(CONFIG, [])
    station, device = (build_console if role == "console" else build_slave)(cfg)
    fields = [*station.layout.fields, *LINK_FIELDS]
    row = np.random.default_rng(0).normal(size=sum(w for _, w in fields))  # (width,)
    paths = _scalar_paths(role, fields)
    n_log = max(20, n // 10)  # rr.log costs ~1 ms a tick: fewer ticks
    runs: dict[str, list[dict]] = {"sink": [], "rr_log": [], "send_columns_50": []}
    policy = None
    with tempfile.TemporaryDirectory(prefix="bht-bench-tick-") as tmp:
        for i in range(n_runs):
            _say(progress, f"recording: {role} per-tick logging cost, run {i + 1}/{n_runs}")
            d = Path(tmp) / str(i)
            d.mkdir()
            args = SimpleNamespace(
                session="bench", recording_id=str(uuid.uuid4()), connect=None, save=d / "s.rrd"
            )
            s, policy = _time_sink(role, args, station, device, row, n)
            runs["sink"].append(s)
            rec = _recording(d / "direct.rrd")
            try:
                runs["rr_log"].append(_time_rr_log(rec, role, device, paths, row, n_log))
                runs["send_columns_50"].append(_time_batched(rec, role, device, paths, row, n))
            finally:
                rec.flush(timeout_sec=30.0)
                rec.disconnect()
    out: dict = {
        "ticks": n,
        "rr_log_ticks": n_log,
        "runs": n_runs,
        "scalar_entities": len(paths),
        "thread_policy": policy,
    }
    for name, rs in runs.items():
        out[name] = over_runs(rs)
    sink = out["sink"]
    out["rr_log_over_sink_p50"] = round(out["rr_log"]["p50_us"]["median"]
                                        / sink["p50_us"]["median"], 1)  # fmt: skip
    out["send_columns_50_over_sink_p99"] = round(
        out["send_columns_50"]["p99_us"]["median"] / sink["p99_us"]["median"], 1
    )
    return out


WARMUP_TICKS = 50  # run, not timed (first-touch of the ring pages, caches)


def _paced(n: int, tick: Callable[[int, float], None]) -> tuple[dict, str]:
    """Time tick(k, now) for k < n at 1 kHz on runtime.realtime.Ticker, with the stations'
    control-thread policy; returns the summary in us and the policy applied."""

    cost = np.empty(n)
    with _control_priority() as policy:
        tk = Ticker(1e-3)
        tk.start()
        for k in range(-WARMUP_TICKS, n):
            now = tk.wait()
            t0 = time.perf_counter()
            tick(k, now)
            if k >= 0:
                cost[k] = time.perf_counter() - t0
    scene_ticks = np.arange(n) % SCENE_PERIOD_TICKS == 0
    out = _summary_us(cost)
    out["row_only_p50_us"] = percentiles_us(cost[~scene_ticks], (50,))["p50_us"]
    out["scene_tick_p50_us"] = percentiles_us(cost[scene_ticks], (50,))["p50_us"]
    return out, policy


def _summary_us(seconds: np.ndarray) -> dict[str, float]:
    s = percentiles_us(seconds, (50, 99, 100))
    return {
        "p50_us": s["p50_us"],
        "p99_us": s["p99_us"],
        "mean_us": float(1e6 * np.mean(seconds)),
        "max_us": s["p100_us"],
    }


def _time_sink(role, args, station, device, row, n: int) -> tuple[dict, str]:
    """The logging block of bht.stations._Run.loop (row copy, scene, TelemetrySink.push)."""
    from bht.stations import _open_sink
    from sim.scene import SceneSampler

    sink = _open_sink(role, args, args.connect, station, device)
    sample_scene = SceneSampler(role, device)
    buf = np.empty_like(row)
    nst = station.layout.width

    def tick(k: int, now: float) -> None:
        buf[:nst] = row[:nst]
        buf[nst:] = row[nst:]
        scene = sample_scene() if k % SCENE_PERIOD_TICKS == 0 else None
        sink.push(now, buf, scene)

    try:
        sink.set_epoch(time.monotonic())
        out = _paced(n, tick)
    finally:
        stats = sink.close()
    if stats.get("rows_sent") != n + WARMUP_TICKS:
        raise BhtError(f"bench recording: the sink sent {stats.get('rows_sent')} of {n} rows")
    return out


def _recording(path: Path):
    import rerun as rr

    from runtime.rerun_sink import APP_ID

    rec = rr.RecordingStream(APP_ID, recording_id=str(uuid.uuid4()))
    rec.set_sinks(rr.FileSink(str(path)))
    return rec


def _scalar_paths(role: str, fields) -> list[tuple[str, int]]:
    """(entity path, column of the row) of every scalar the sink logs (the row has no `t`)."""
    from runtime.rerun_sink import AXES, entity_root

    root, out, i = entity_root("bench", role), [], 0
    for name, width in fields:
        if name != "t":
            for a in range(width):
                out.append((f"{root}/{name}" + (f"/{AXES[a]}" if width > 1 else ""), i + a))
        i += width
    return out


def _time_rr_log(rec, role, device, paths, row, n: int) -> dict:
    """One rec.log of rr.Scalars per scalar entity per tick, the scene every 40th."""
    import rerun as rr

    from runtime.rerun_sink import log_scene
    from sim.scene import SceneSampler

    sample_scene = SceneSampler(role, device)

    def tick(k: int, now: float) -> None:
        rec.set_time("time", duration=now)
        for path, i in paths:
            rec.log(path, rr.Scalars(row[i]))
        if k % SCENE_PERIOD_TICKS == 0:
            log_scene(rec, "bht/bench", sample_scene.layout, sample_scene())

    return _paced(n, tick)[0]


def _time_batched(rec, role, device, paths, row, n: int) -> dict:
    """Rows buffered in numpy, one rec.send_columns per entity every 50th tick, the scene
    logged every 40th."""
    import rerun as rr

    from runtime.rerun_sink import log_scene
    from sim.scene import SceneSampler

    sample_scene = SceneSampler(role, device)
    times = np.empty(BATCH_TICKS)
    block = np.empty((BATCH_TICKS, row.size))

    def tick(k: int, now: float) -> None:
        j = k % BATCH_TICKS
        times[j], block[j] = now, row
        if j == BATCH_TICKS - 1:
            idx = [rr.TimeColumn("time", duration=times)]
            for path, i in paths:
                rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=block[:, i]))
        if k % SCENE_PERIOD_TICKS == 0:
            rec.set_time("time", duration=now)
            log_scene(rec, "bht/bench", sample_scene.layout, sample_scene())

    return _paced(n, tick)[0]


# -------------------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bht.bench.loop", description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="1 x 8 s loop, fewer ticks")
    args = p.parse_args(argv)

    def progress(msg: str) -> None:
        print(f"bench: {msg}", file=sys.stderr, flush=True)

    loop = run_loop(args.quick, progress)
    rec = run_recording(args.quick, progress, loop_result=loop)
    print(json.dumps({"loop": loop, "recording": rec}, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
