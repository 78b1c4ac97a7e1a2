"""`bht bench [--quick] [--out FILE.json] [--docs FILE.md] [--only SECTION,...]`.

Runs the benchmarks of docs/benchmarks.md in one invocation (so baselines and ratios share the
machine's state), prints a table, writes the JSON and, with --docs, regenerates the table between
the markers of docs/benchmarks.md. Progress goes to stderr. Ctrl-C stops cleanly: every child
process is stopped by the section that started it.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bht.paths import output_file
from common.errors import BhtError

# each section's module is imported when the section runs: `bht bench --only SECTION` loads only
# what that section needs (MuJoCo and Pinocchio, Zenoh, Rerun).

SECTIONS = ("models", "step", "dof", "passivity", "start", "transport", "loop", "recording")
SECTIONS += ("lockstep", "viewer")
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"

# (quick, full) sizes per section; quick keeps the whole command under a minute
SIZES = {
    "models": ((5000, 2), (20000, 5)),  # calls, runs
    "passivity": ((5000, 2), (20000, 5)),  # ticks, runs
    "step": ((4.0, 2), (20.0, 5)),  # lockstep seconds of table1, runs
    "dof": ((2000, 2), (10000, 5)),  # steps, runs
    "lockstep": ((5.0, 2), (40.0, 3)),  # simulated seconds, runs
    "start": ((1,), (3,)),  # runs of (cold, warm, reference) interpreter starts
}


def add_arguments(p: argparse.ArgumentParser) -> Callable[[argparse.Namespace], int]:
    p.add_argument(
        "--quick",
        action="store_true",
        help="short runs: the whole bench in a few minutes (2.5 min measured on a 2-core VM)",
    )
    p.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    p.add_argument(
        "--docs", type=Path, default=None, help="regenerate the table in this benchmarks.md"
    )
    p.add_argument(
        "--only",
        default=",".join(SECTIONS),
        help=f"comma-separated sections to run (default all: {','.join(SECTIONS)})",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    return run


def _sections(spec: str) -> list[str]:
    names = [s.strip() for s in spec.split(",") if s.strip()]
    bad = [s for s in names if s not in SECTIONS]
    if bad or not names:
        raise BhtError(
            f"--only: unknown section {bad[0] if bad else spec!r}; valid: {', '.join(SECTIONS)}"
        )
    return [s for s in SECTIONS if s in names]  # documented order


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def numerics() -> dict[str, Any]:
    """What a run's last bits can depend on beyond the code: the CPU, its SIMD levels as NumPy
    sees them, and the numerical packages' versions (tests/sim/golden/metrics.json keeps the
    ones it was made with, and the golden test names both when they differ)."""
    from importlib import metadata

    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # pragma: no cover - another NumPy layout
        features = {}
    levels = ("X86_V2", "X86_V3", "X86_V4", "AVX512_SKX", "ASIMD", "SVE")
    versions = {}
    for name in ("numpy", "numba", "mujoco", "pin", "scipy"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "cpu": _cpu_name(),
        "machine": platform.machine(),
        "simd": [lv for lv in levels if features.get(lv)],
        "python": sys.version.split()[0],
        **versions,
    }


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    cpu = _cpu_name()
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
            cwd=Path(__file__).resolve().parent,
        ).stdout.strip() or None  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "commit": commit,
        "loadavg_start": [round(x, 2) for x in os.getloadavg()],
    }


def run(args: argparse.Namespace) -> int:
    sections = _sections(args.only)
    for path, option in ((args.out, "--out"), (args.docs, "--docs")):
        if path is not None:
            output_file(path, option)
    if args.docs is not None:
        _check_markers(args.docs)
    say = (
        (lambda m: None)
        if args.quiet
        else (lambda m: print(f"[bench] {m}", file=sys.stderr, flush=True))
    )
    q = 0 if args.quick else 1
    res: dict[str, Any] = {"mode": "quick" if args.quick else "full", "machine": machine()}
    t_start = time.monotonic()
    from bht.bench import compute

    for name in sections:
        t0 = time.monotonic()
        say(f"{name} ...")
        if name == "models":
            res["sim_models"] = compute.sim_models(*SIZES["models"][q], progress=say)
        elif name == "step":
            res["control_step"] = compute.station_steps(*SIZES["step"][q], progress=say)
        elif name == "dof":
            res["dof_growth"] = compute.dof_growth(*SIZES["dof"][q], progress=say)
        elif name == "passivity":
            res["passivity"] = compute.passivity_cost(*SIZES["passivity"][q], progress=say)
        elif name == "start":
            res["start_cost"] = compute.start_cost(*SIZES["start"][q], progress=say)
        elif name == "transport":
            from bht.bench import transport

            res["transport"] = transport.run(args.quick, say)
        elif name == "loop":
            from bht.bench import loop

            res["realtime_loop"] = loop.run_loop(args.quick, say)
        elif name == "recording":
            from bht.bench import loop

            res["recording"] = loop.run_recording(
                args.quick, say, loop_result=res.get("realtime_loop")
            )
        elif name == "lockstep":
            res["lockstep"] = compute.lockstep_speed(*SIZES["lockstep"][q], progress=say)
        elif name == "viewer":
            from bht.bench import viewer

            res["viewer"] = viewer.run(args.quick, say)
        say(f"{name} done in {time.monotonic() - t0:.0f} s")
    res["machine"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    res["wall_s"] = round(time.monotonic() - t_start, 1)
    text = format_table(res)
    print(text)
    if args.out is not None:
        args.out.write_text(json.dumps(res, indent=2) + "\n")
        say(f"wrote {args.out}")
    if args.docs is not None:
        write_docs(args.docs, res, text)
        say(f"updated {args.docs}")
    return 0


# ---- presentation -------------------------------------------------------------------------------
def _m(d: dict | None, key: str, unit: str = "", digits: int = 1) -> str:
    """'median [min-max]' of a spread entry, or '-' when absent."""
    if not d or key not in d or not isinstance(d[key], dict):
        return "-"
    s = d[key]
    f = f"{{:.{digits}f}}"
    return f"{f.format(s['median'])}{unit} [{f.format(s['min'])}-{f.format(s['max'])}]"


def _ok(flag: Any) -> str:
    return "met" if flag is True else ("**not met**" if flag is False else "-")


def format_table(res: dict) -> str:
    """Markdown table of the headline figures: figure, median [min-max], target, verdict."""
    rows: list[tuple[str, str, str, str]] = []
    sm = res.get("sim_models")
    if sm:
        tg = sm["targets"]
        for key, label, target, ok in (
            ("heart_state", "heart state(), µs/call", tg["heart_state_us"], tg["heart_ok"]),
            ("heart_state_hrv_resp", "heart state() with HRV + respiration, µs/call",
             tg["heart_state_us"], tg["heart_ok"]),
            ("surgeon_step", "surgeon step(), µs/call", tg["surgeon_step_us"], tg["surgeon_ok"]),
        ):  # fmt: skip
            rows.append((label, _m(sm, key, digits=2), f"≤ {target:g}", _ok(ok)))
    cs = res.get("control_step")
    if cs:
        p50_t, p99_t = cs.get("target_p50_us", 35.0), cs.get("target_p99_us", 100.0)
        for role, label in (("console", "3-DOF master (console)"), ("slave", "2-DOF slave")):
            for key, target in (("p50_us", p50_t), ("p99_us", p99_t)):
                rows.append((f"control step {label}, {key[:3]} µs ({cs.get('path', 'reference')})",
                             _m(cs[role], key), f"≤ {target:g}",
                             _ok(cs[role][key]["median"] <= target)))  # fmt: skip
            if "reference" in cs:
                ref = cs["reference"][role]
                rows.append(("  the same on the reference path, p50 / p99 µs",
                             f"{_m(ref, 'p50_us')} / {_m(ref, 'p99_us')}", "", ""))  # fmt: skip
                rows.append(("  speed-up of the step, reference / compiled p50",
                             _m(cs["speedup_p50"], role, "×", 2), "", ""))  # fmt: skip
        gcr = cs.get("gc")
        for role in ("console", "slave") if gcr else ():
            d, f = gcr["default"][role], gcr["frozen"][role]
            rows.append((f"  {role} step with the collector as a script has it / frozen after "
                         "start-up (as the stations), p99 µs",
                         f"{_m(d, 'p99_us')} / {_m(f, 'p99_us')}", "", ""))  # fmt: skip
            rows.append(("  the same, the longest step µs", f"{_m(d, 'p100_us')} / "
                         f"{_m(f, 'p100_us')}", "", ""))  # fmt: skip
    pc = res.get("passivity")
    if pc:
        rows.append(("TDPA layer (both ports), p50 µs/tick", _m(pc["layer"], "p50_us", digits=2),
                     f"≤ {pc['target_us']:g}", _ok(pc["target_met"])))  # fmt: skip
        rows.append(("TDPA layer / 2-DOF BRAIC step (p50, same run)",
                     _m(pc, "ratio_layer_to_braic_p50", "×", 2), "", ""))  # fmt: skip
    dg = res.get("dof_growth")
    if dg:
        for k in ("2dof", "3dof", "6dof", "7dof"):
            extra = ""
            if "reference" in dg:
                extra = f" (reference {_m(dg['reference'][k], 'p50_us')}, speed-up {_m(dg['speedup_p50'], k, '×', 2)})"
            rows.append((f"BRAIC step {k[0]}-DOF, p50 µs", _m(dg[k], "p50_us") + extra, "", ""))
        rows.append(
            (
                f"7-DOF / 3-DOF step cost ({dg.get('path', 'reference')})",
                _m(dg, "ratio_7dof_to_3dof_p50", "×", 2),
                "≤ 3×",
                _ok(dg["target_met"]),
            )
        )
    sc = res.get("start_cost")
    if sc:
        for key, label in (
            ("cold_s", "start: import + build both stations, compiled, empty Numba cache, s"),
            ("warm_s", "start: the same, Numba cache filled, s"),
            ("reference_s", "start: the same, reference path, s"),
            ("cold_minus_warm_s", "  compile cost of the first run (cold - warm), s"),
            (
                "warm_minus_reference_s",
                "  cost of the compiled path per process (warm - reference), s",
            ),
        ):
            rows.append((label, _m(sc, key, digits=2), "", ""))
    tr = res.get("transport")
    if tr:
        names = {
            "zenoh_peer": "Zenoh peer (stations' path)",
            "zenoh_router": "Zenoh via router",
            "udp": "raw UDP",
            "zmq": "ZeroMQ PUB/SUB",
        }
        for p, label in names.items():
            if p in tr.get("paths", {}):
                d = tr["paths"][p]
                rows.append(
                    (
                        f"one-way latency {label}, p50 / p99 µs",
                        f"{_m(d, 'p50_us', digits=0)} / {_m(d, 'p99_us', digits=0)}",
                        "",
                        "",
                    )
                )
        for p, label in (
            ("zenoh_peer", "Zenoh peer"),
            ("zenoh_router", "Zenoh via router"),
            ("zmq", "ZeroMQ"),
        ):
            if p in tr.get("ratio_to_udp_p50", {}):
                target = (
                    ("≤ 2×", _ok(tr.get("target_zenoh_p50_le_2x_udp")))
                    if p == "zenoh_peer"
                    else ("", "")
                )
                rows.append(
                    (f"p50 ratio {label} / UDP", _m(tr["ratio_to_udp_p50"], p, "×", 2), *target)
                )
    lp = res.get("realtime_loop")
    if lp:
        for role in ("console", "slave"):
            pooled = lp["stations"][role]["pooled"]
            miss, jit = pooled["miss_fraction"], pooled["period_jitter_p99_us"]
            label = f"1 kHz loop {role} ({lp['runs']} × {lp['duration_s']:g} s)"
            rows.append((f"{label}: deadline misses %", _pct(miss), "≤ 0.5 %", _ok(miss <= 0.005)))
            rows.append(
                (
                    f"{label}: period jitter p50 / p99 µs",
                    f"{_num(pooled['period_jitter_p50_us'])} / {_num(jit)}",
                    "p99 ≤ 300",
                    _ok(jit <= 300.0),
                )
            )
            lat = pooled["latency_p99_us"]
            rows.append(
                (
                    f"{label}: one-way latency of the samples it takes, p50 / p99 µs",
                    f"{_num(pooled['latency_p50_us'])} / {_num(lat)}",
                    "p99 ≤ 2000",
                    _ok(lat <= 2000.0),
                )
            )
    rc = res.get("recording")
    if rc:
        for role in ("console", "slave"):
            pt = rc["per_tick"][role]
            rows.append(
                (
                    f"Rerun logging per tick {role} (station sink), p50 / p99 µs",
                    f"{_m(pt['sink'], 'p50_us')} / {_m(pt['sink'], 'p99_us')}",
                    "",
                    "",
                )
            )
            rows.append(
                (
                    "  the same by rr.log on the control thread, p50 µs",
                    _m(pt["rr_log"], "p50_us", digits=0),
                    "",
                    "",
                )
            )
        size = rc["size"]
        rows.append(
            (
                "recording size, MB/min (both stations, as written)",
                _m(size, "total_mb_per_min"),
                "",
                "",
            )
        )
        if "merged_optimized_mb_per_min" in size:
            rows.append(
                (
                    "recording size, MB/min (merged and optimised, as bht demo keeps it)",
                    _m(size, "merged_optimized_mb_per_min"),
                    "",
                    "",
                )
            )
    ls = res.get("lockstep")
    if ls:
        path = ls.get("path", "reference")
        rows.append(
            (
                f"lockstep realtime factor, table1 {ls['duration_s']:g} s ({path})",
                _m(ls, "realtime_factor", "×", 2),
                f"≥ {ls.get('target', 10.0):g}×",
                _ok(ls["target_met"]),
            )
        )
        if "lab_floor" in ls:
            rows.append((f"  the same on the {ls['plant']} plant against issue 12's floor "
                         "(the ideal plant's 4.6× before the lab plant, less 25 %)",
                         _m(ls, "realtime_factor", "×", 2), f"≥ {ls['lab_floor']:.2f}×",
                         _ok(ls["lab_floor_met"])))  # fmt: skip
            rows.append(("  the ideal plant, same path, same run",
                         _m(ls, "ideal_realtime_factor", "×", 2), "", ""))  # fmt: skip
        rows.append(("lockstep µs per 1 ms tick", _m(ls, "us_per_tick"), "", ""))
        if ls.get("two_process_realtime_factor"):
            rows.append(
                (
                    f"lockstep realtime factor, two processes (`--parallel`, same tables) ({path})",
                    _m(ls, "two_process_realtime_factor", "×", 2),
                    f"≥ {ls.get('two_process_target', 10.0):g}×",
                    _ok(ls["two_process_target_met"]),
                )
            )
        ref = ls.get("reference")
        if ref:
            rows.append(
                ("  one process, reference path", _m(ref, "realtime_factor", "×", 2), "", "")
            )
            rows.append(("  one process, speed-up compiled / reference",
                         _m(ls["speedup"], "one_process", "×", 2), "", ""))  # fmt: skip
            if ref.get("two_process_realtime_factor"):
                rows.append(("  two processes, reference path",
                             _m(ref, "two_process_realtime_factor", "×", 2), "", ""))  # fmt: skip
                rows.append(("  two processes, speed-up compiled / reference",
                             _m(ls["speedup"], "two_process", "×", 2), "", ""))  # fmt: skip
    if res.get("viewer"):
        from bht.bench import viewer

        rows += viewer.table_rows(res["viewer"])
    m = res["machine"]
    head = (
        f"Measured {m['date']} on {m['cpu']} ({m['cores']} cores), Python {m['python']}, "
        f"commit {m['commit']}, load average {m['loadavg_start'][0]:.2f} at start and "
        f"{m.get('loadavg_end', ['?'])[0]} at end; `bht bench{' --quick' if res['mode'] == 'quick' else ''}`, "
        f"{res.get('wall_s', 0):.0f} s. Each figure: median [min-max] over repeated runs.\n\n"
    )
    lines = ["| figure | median [min-max] | target | verdict |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    return head + "\n".join(lines) + "\n"


def _num(x: Any) -> str:
    return "-" if x is None else f"{x:.1f}"


def _pct(x: Any) -> str:
    return "-" if x is None else f"{100 * x:.2f}"


def _le(x: Any, lim: float) -> bool | None:
    return None if x is None else x <= lim


def _check_markers(path: Path) -> None:
    if not path.exists():
        raise BhtError(
            f"{path}: no such file (--docs regenerates the table inside an existing file)"
        )
    text = path.read_text()
    if BEGIN not in text or END not in text:
        raise BhtError(f"{path}: needs the markers {BEGIN} and {END} around the table")


def write_docs(path: Path, res: dict, table: str) -> None:
    text = path.read_text()
    a, b = text.index(BEGIN) + len(BEGIN), text.index(END)
    path.write_text(text[:a] + "\n" + table + "\n" + text[b:])
