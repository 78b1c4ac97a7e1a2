"""`bht tune`: assess the impedance models of a preset against a heart band, or design new ones.

bht tune --preset table1 [--hr-min 60 --hr-max 100] [--json] [--plot bode.png]
bht tune --design --hr-min BPM --hr-max BPM --ks N_PER_M --km N_PER_M [--out FILE.toml]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from bht.configio import bilateral_to_toml, read_toml, validate
from bht.paths import output_file
from common.config import PRESETS, Bilateral, HeartBand, Scaling, preset
from common.design import Assessment, Criteria, assess, bode, design
from common.errors import ConfigError

_FLAG = {"hr_min_bpm": "--hr-min", "hr_max_bpm": "--hr-max"}


def add_arguments(p: argparse.ArgumentParser):
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--preset", default=None, help=f"one of: {', '.join(sorted(PRESETS))} (default table1)"
    )
    src.add_argument("--config", type=Path, help="a TOML config (e.g. written by --design)")
    src.add_argument(
        "--design", action="store_true", help="design both models for the band (zeta 0.7)"
    )
    p.add_argument("--hr-min", type=float, help="lowest heart rate [bpm]")
    p.add_argument("--hr-max", type=float, help="highest heart rate [bpm]")
    p.add_argument("--ks", type=float, help="slave stiffness k_s [N/m] (with --design)")
    p.add_argument("--km", type=float, help="master stiffness k_m [N/m] (with --design)")
    p.add_argument("--kp", type=float, default=0.7, help="position scaling k_p (with --design)")
    p.add_argument("--kf", type=float, default=2.0, help="force scaling k_f (with --design)")
    p.add_argument("--tissue-k", type=float, default=300.0, help="expected tissue stiffness [N/m]")
    p.add_argument("--out", type=Path, help="write the designed config here (TOML)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", type=Path, help="write Bode diagrams of both models (PNG)")
    p.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 when a rule of Sec. 3.2-3.3 fails (default: report it and exit 0, as an "
        "assessment of a design one may still want to run)",
    )
    return run


def _band(args: argparse.Namespace, default: HeartBand) -> HeartBand:
    data = default.model_dump()
    for key, flag in (("hr_min_bpm", args.hr_min), ("hr_max_bpm", args.hr_max)):
        if flag is not None:
            data[key] = flag
    return _validated(HeartBand, data)


def _validated(model, data):
    try:
        return validate(model, data, "heart band")
    except ConfigError as exc:
        msg = str(exc)
        for field, flag in _FLAG.items():
            msg = msg.replace(field, f"{flag} ({field})")
        raise ConfigError(msg) from None


def _positive(name: str, value: float | None) -> float:
    if value is None:
        raise ConfigError(f"{name} is required with --design (a stiffness > 0 N/m)")
    if not math.isfinite(value) or value <= 0.0:
        raise ConfigError(f"{name} must be a finite stiffness > 0 N/m; got {value}")
    return value


def _config(args: argparse.Namespace) -> Bilateral:
    if args.design:
        if args.hr_min is None or args.hr_max is None:
            raise ConfigError("--design needs --hr-min and --hr-max [bpm]")
        band = _band(args, HeartBand())
        scaling = validate(Scaling, {"k_p": args.kp, "k_f": args.kf}, "scaling (--kp/--kf)")
        return design(band, _positive("--ks", args.ks), _positive("--km", args.km), scaling=scaling)
    if args.config is not None:
        cfg = validate(Bilateral, _bilateral_part(read_toml(args.config)), str(args.config))
    else:
        cfg = preset(args.preset or "table1")
    return cfg.model_copy(update={"heart_band": _band(args, cfg.heart_band)})


def _bilateral_part(data: dict) -> dict:
    """The keys of a (possibly larger experiment) config that describe the impedance design."""
    keep = {"name", "description", "master", "slave", "scaling", "heart_band"}
    out = {k: v for k, v in data.items() if k in keep}
    for side in ("master", "slave"):
        if isinstance(out.get(side), dict):
            out[side] = {k: v for k, v in out[side].items() if k in ("impedance", "gains")}
    return out


def _text(name: str, cfg: Bilateral, result: dict[str, Assessment]) -> str:
    b = cfg.heart_band
    lines = [
        f"{name}: heart band {b.hr_min_bpm:g}-{b.hr_max_bpm:g} bpm "
        f"(omega_HB {b.omega_min:.2f}-{b.omega_max:.2f} rad/s), k_p = {cfg.scaling.k_p:g}, "
        f"k_f = {cfg.scaling.k_f:g}"
    ]
    for side, a in result.items():
        lines.append(
            f"  {side:6s} m = {a.m:.4g} kg  c = {a.c:.4g} N s/m  k = {a.k:.4g} N/m  "
            f"omega_n = {a.omega_n:.3f} rad/s  zeta = {a.zeta:.3f}"
        )
        for r in a.rules:
            lines.append(f"    [{'ok' if r.ok else 'FAIL'}] {r.name}: {r.detail}")
    verdict = all(a.ok for a in result.values())
    lines.append(f"  verdict: {'all rules hold' if verdict else 'some rules fail'}")
    return "\n".join(lines)


def plot_bode(cfg: Bilateral, path: Path) -> None:
    # matplotlib only when a plot is asked for; Agg chosen before pyplot loads (no display)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = np.logspace(-2, 3, 600)
    resp = bode(cfg, w)
    b = cfg.heart_band
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    for col, (side, title, static) in enumerate(
        [
            (
                "slave",
                "Slave model (8): x~_imp_s / f_env (cf. Fig. 2)",
                1.0 / cfg.slave.impedance.k[0],
            ),
            (
                "master",
                "Master model (9): x_imp_m / f_env (cf. Fig. 3)",
                cfg.scaling.k_f / cfg.master.impedance.k[0],
            ),
        ]
    ):
        g = resp[side]
        mag = axes[0, col]
        ph = axes[1, col]
        mag.semilogx(w, 20 * np.log10(np.abs(g) / static))
        ph.semilogx(w, np.degrees(np.unwrap(np.angle(-g))))
        for ax in (mag, ph):
            ax.axvspan(
                b.omega_min,
                b.omega_max,
                color="tab:red",
                alpha=0.15,
                label=f"heart band {b.hr_min_bpm:g}-{b.hr_max_bpm:g} bpm",
            )
            ax.grid(True, which="both", alpha=0.3)
        mag.set_title(title, fontsize=10)
        mag.set_ylabel("magnitude re static [dB]")
        ph.set_ylabel("phase of -G [deg]")
        ph.set_xlabel("omega [rad/s]")
        mag.legend(loc="lower left", fontsize=8)
    fig.suptitle(f"Impedance models of {cfg.name}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    if not args.design and (args.ks is not None or args.km is not None):
        raise ConfigError("--ks/--km are only used with --design")
    if args.plot is not None:
        output_file(args.plot, "--plot")
    if args.design and args.out is not None:
        output_file(args.out, "--out")
    cfg = _config(args)
    crit = validate(Criteria, {"tissue_k": args.tissue_k}, "criteria (--tissue-k)")
    result = assess(cfg, cr=crit)
    if args.json:
        print(json.dumps({side: a.as_dict() for side, a in result.items()}, indent=2))
    else:
        print(_text(cfg.name, cfg, result))
    if args.plot is not None:
        plot_bode(cfg, args.plot)
        if not args.json:
            print(f"Bode diagrams written to {args.plot}")
    if args.design and args.out is not None:
        header = (
            f"designed by bht tune --design --hr-min {cfg.heart_band.hr_min_bpm:g} "
            f"--hr-max {cfg.heart_band.hr_max_bpm:g} --ks {args.ks:g} --km {args.km:g}"
        )
        args.out.write_text(bilateral_to_toml(cfg, header))
        if not args.json:
            print(f"config written to {args.out}")
    if args.strict and not all(a.ok for a in result.values()):
        failed = [f"{side} {r.name}" for side, a in result.items() for r in a.rules if not r.ok]
        print(f"bht tune: --strict: rules fail: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0
