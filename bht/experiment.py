"""`bht experiment`: run one of the paper's experiments in lockstep simulation.

    bht experiment NAME | --config FILE [--set dotted.key=value ...] --out DIR [--no-plots] [--no-rrd]
                   [--record-input FILE]
    bht experiment --list

Writes DIR/metrics.json, DIR/recording.rrd (every trace, for the Rerun viewer) and PNG figures
mirroring Figs. 5-8 of the paper.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from bht.configio import add_override_argument
from bht.paths import output_dir, output_file
from common.errors import ConfigError

# sim (MuJoCo, Pinocchio), rerun, matplotlib and tqdm are imported where they are used: a bad
# argument fails at once, and a run without figures, recording or progress never loads them.


def add_arguments(p: argparse.ArgumentParser):
    p.add_argument("name", nargs="?", help="scenario name (see --list)")
    p.add_argument(
        "--config", type=Path, help="a TOML experiment config (e.g. from bht tune --design)"
    )
    add_override_argument(p)
    p.add_argument("--out", type=Path, help="output directory")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-rrd", action="store_true", help="skip the Rerun recording")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument(
        "--record-input",
        type=Path,
        default=None,
        metavar="FILE",
        help="save the surgeon input the console received (sim.replay; replay it with "
        "--set surgeon.replay=FILE)",
    )
    p.add_argument(
        "--parallel",
        action="store_true",
        help="step the slave side in a second process (same results, about 1.6x faster on 2 cores)",
    )
    return run


def write_recording(path: Path, result) -> None:
    """Every trace of both stations, with the live system's application id, entity paths
    (bht/<scenario>/<station>/<field>[/<axis>]) and blueprint, so it opens like a live run."""
    import rerun as rr

    from console.station import LAYOUT as CL
    from runtime.rerun_sink import APP_ID, blueprint, entity_root, series_columns
    from slave_station.station import LAYOUT as SL

    session = result.config.scenario
    rec = rr.RecordingStream(APP_ID, recording_id=f"{session}-seed{result.config.seed}")
    rec.save(str(path), default_blueprint=blueprint(session))
    for station, layout, table in (("console", CL, result.console), ("slave", SL, result.slave)):
        index = [rr.TimeColumn("time", duration=layout.get(table, "t")[:, 0])]
        root = entity_root(session, station)
        for name, _ in layout.fields:
            if name == "t":
                continue
            for entity, col in series_columns(f"{root}/{name}", layout.get(table, name)):
                rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=col))
    rec.flush()


def run(args: argparse.Namespace) -> int:
    from sim.scenario import SCENARIOS, load_config

    if args.list:
        if args.name is not None or args.config is not None:
            raise ConfigError("--list takes no scenario NAME or --config FILE")
        for name, data in SCENARIOS.items():
            print(f"{name:15s} {data['description']}")
        return 0
    if (args.name is None) == (args.config is None):
        raise ConfigError(
            "give exactly one of a scenario NAME or --config FILE "
            f"(scenarios: {', '.join(SCENARIOS)})"
        )
    if args.out is None:
        raise ConfigError("--out DIR is required")
    cfg = load_config(str(args.config) if args.config else args.name, args.overrides)
    from bht.figures import write_figures
    from sim.lockstep import run as run_lockstep

    output_dir(args.out, "--out")  # before the run, so that a run is never lost
    band_warning(cfg)
    if args.record_input is not None:
        output_file(args.record_input, "--record-input")
        if args.parallel:
            raise ConfigError("--record-input runs in one process: leave out --parallel")
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(
            total=round(cfg.duration_s, 3),
            unit="sim-s",
            desc=cfg.scenario,
            file=sys.stderr,
            disable=None,
            mininterval=0.5,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]",
        )

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.n = round(done * cfg.dt, 3)
            bar.refresh()

    if args.parallel:
        from sim import parallel

        if not parallel.available():
            raise ConfigError("--parallel needs an x86-64 machine with two cores (use the default)")
        result = parallel.run_parallel(cfg, progress)
    else:
        result = run_lockstep(cfg, progress, record_input=args.record_input)
    if bar is not None:
        bar.close()
    if result.interrupted:  # Ctrl-C: keep what was simulated
        what = "writing what was simulated" if result.ticks else "nothing to write"
        print(
            f"bht experiment: interrupted at {result.simulated_s:.3f} s of {cfg.duration_s:g} s; "
            f"{what}",
            file=sys.stderr,
        )
        if not result.ticks:
            return 130
    metrics = result.metrics()
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    np.save(args.out / "console.npy", result.console)
    np.save(args.out / "slave.npy", result.slave)
    if not args.no_plots:
        write_figures(
            args.out, cfg.scenario, result.console, result.slave, result.registration,
            result.hold_window,
        )  # fmt: skip
    if not args.no_rrd:
        write_recording(args.out / "recording.rrd", result)
    written = ["metrics.json", "console.npy", "slave.npy"]
    written += [] if args.no_plots else ["figures"]
    written += [] if args.no_rrd else ["recording.rrd"]
    _print_summary(metrics, args.out, written)
    if result.hold_window is None:
        print(f"  n/a: {NO_HOLD}")
    return 130 if result.interrupted else 0


# why the hold metrics are n/a: the scripted surgeon's hold is where they are taken
NO_HOLD = (
    "the hold metrics (f_env mean, contact loss, attenuation) are taken while the scripted "
    "surgeon holds the stapler on the tissue, which had not begun when the run ended (in "
    "table1 it begins about 12 s in; the scenarios' default duration_s is 40 s)"
)


def band_warning(cfg) -> None:  # type: ignore[no-untyped-def]
    """One line on stderr when the heart's rate lies outside the band the config's impedances
    were designed for (Sec. 3.3): e.g. a `bht tune --design` config run on the default heart."""
    hb, hr = cfg.heart_band, cfg.heart.rate_bpm
    if not hb.hr_min_bpm <= hr <= hb.hr_max_bpm:
        print(
            f"bht experiment: WARNING: the heart beats at {hr:g} bpm, outside the band the "
            f"impedances were designed for ({hb.hr_min_bpm:g}-{hb.hr_max_bpm:g} bpm); set "
            f"heart.rate_bpm (--set heart.rate_bpm=...) or design for this rate (bht tune "
            f"--design)",
            file=sys.stderr,
        )


def _print_summary(m: dict, out: Path, written: list[str]) -> None:
    def f(key: str, unit: str = "", fmt: str = ".3f") -> str:
        v = m[key]
        return "n/a" if v is None else f"{v:{fmt}}{unit}"

    print(
        f"{m['scenario']} ({m['heart_rate_bpm']:g} bpm, {m['duration_s']:g} s, "
        f"{f('realtime_factor', 'x real time', '.1f')})"
    )
    print(
        f"  tracking error max  master {f('tracking_error_master_max_mm', ' mm')}  "
        f"slave {f('tracking_error_slave_max_mm', ' mm')}"
    )
    print(
        f"  f_env  peak {f('f_env_peak_n', ' N')}  mean in hold {f('f_env_mean_n', ' N')}  "
        f"contact loss {f('contact_loss_fraction', '', '.3f')}"
    )
    print(
        f"  heartbeat at the hand: {f('hf_attenuation_db', ' dB', '.1f')} attenuation "
        f"(hf rms k_f f_env vs f_sur)"
    )
    print(f"  written to {out}/ ({', '.join(written)})")
