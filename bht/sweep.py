"""`bht sweep`: one lockstep experiment per point of a grid of overrides and seed, on parallel
processes, into one table.

    bht sweep table1 --grid link.delay_ms=0,100,200 --grid teleop.passivity=none,tdpa \\
        --seeds 0,1 --set duration_s=20 --out out/sweep --plot f_env_peak_n,hf_attenuation_db

Every run is the product of one value of each --grid key (a TOML value each, as --set takes),
the fixed --set overrides and one seed. A finished run's metrics are written at once to
OUT/runs/<id>.json, so a sweep stopped with Ctrl-C keeps them and a second call with the same
arguments runs only what is missing. At the end (or after an interruption, with the runs done
so far) OUT/table.csv and OUT/table.json hold one row per run: the grid values, the seed and
the run's metrics (sim.metrics) with the link/passivity figures of `extra_metrics`; timing
figures (the real-time factor) are left out, so a table depends only on the arguments.
OUT/figure.png plots the --plot metrics against the first --grid key, one line per value of the
other keys (mean over seeds, the seeds' range as a band).

Runs go to local processes (--jobs, spawned) or, with --scheduler ADDRESS, to an existing Dask
distributed cluster (the optional extra `bht[dask]`); the table is the same either way.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import math
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from bht.configio import add_override_argument
from bht.paths import output_dir
from common.errors import ConfigError

TIMING_KEYS = ("realtime_factor",)  # machine-dependent figures kept out of the table
DASK_EXTRA = "dask"  # pip install 'bht[dask]'


def add_arguments(p: argparse.ArgumentParser):
    p.add_argument("name", help="scenario name or a TOML config (as bht experiment)")
    p.add_argument(
        "--grid", action="append", default=[], metavar="KEY=V1,V2,...",
        help="a swept key and its values (repeatable: the grid is their product)",
    )  # fmt: skip
    add_override_argument(p)
    p.add_argument("--seeds", default="0", help="comma-separated seeds (default 0)")
    p.add_argument("--out", type=Path, required=True, help="output directory (resumable)")
    p.add_argument("--jobs", type=int, default=2, help="local processes (default 2)")
    p.add_argument("--plot", default="", help="comma-separated metrics to plot against the "
                   "first --grid key (default: none)")  # fmt: skip
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a Dask distributed scheduler (tcp://host:8786) instead of local processes")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return run


# ------------------------------------------------------------------------------ the runs
def parse_grid(items: Iterable[str]) -> list[tuple[str, list[str]]]:
    """['a.b=1,2', ...] -> [('a.b', ['1', '2']), ...], each key once, each with a value."""
    grid: list[tuple[str, list[str]]] = []
    for item in items:
        key, sep, raw = item.partition("=")
        values = [v.strip() for v in raw.split(",") if v.strip()]
        if not sep or not key.strip() or not values:
            raise ConfigError(f"--grid {item!r}: expected dotted.key=v1,v2,...")
        if key.strip() in (k for k, _ in grid):
            raise ConfigError(f"--grid {key.strip()!r} is given twice")
        grid.append((key.strip(), values))
    return grid


def parse_seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ConfigError(f"--seeds {text!r}: expected comma-separated integers") from None
    if not seeds or min(seeds) < 0:
        raise ConfigError(f"--seeds {text!r}: expected one or more integers >= 0")
    return seeds


def plan(name: str, grid, fixed: list[str], seeds: list[int]) -> list[dict[str, Any]]:
    """Every run of the sweep: {'id', 'name', 'point': {key: value text}, 'seed', 'overrides'}.

    The configs are validated here, so a bad key or value fails before any run starts.
    """
    from sim.scenario import load_config

    keys = [k for k, _ in grid]
    runs = []
    for values in itertools.product(*(v for _, v in grid)):
        point = dict(zip(keys, values, strict=True))
        for seed in seeds:
            overrides = [*fixed, *(f"{k}={v}" for k, v in point.items()), f"seed={seed}"]
            load_config(name, overrides)
            text = json.dumps([name, overrides])
            rid = hashlib.sha256(text.encode()).hexdigest()[:16]
            runs.append({"id": rid, "name": name, "point": point, "seed": seed,
                         "overrides": overrides})  # fmt: skip
    return runs


def run_one(run: dict[str, Any]) -> dict[str, Any] | None:
    """One lockstep experiment -> its table row (None when Ctrl-C stopped it)."""
    from sim.lockstep import run as run_lockstep
    from sim.scenario import load_config

    cfg = load_config(run["name"], run["overrides"])
    result = run_lockstep(cfg)
    if result.interrupted:
        return None
    metrics = result.metrics()
    for k in TIMING_KEYS:
        metrics.pop(k, None)
    metrics.update(extra_metrics(result))
    return {"id": run["id"], **run["point"], "seed": run["seed"], **metrics}


def extra_metrics(result) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    """The link and passivity figures of a run: the TDPA drift (largest |delta| in the slave's
    workspace, k_p delta), the energy each passivity controller dissipated, the lowest
    observer values, and the energy growth of the slave (final / mean kinetic energy of its
    last two seconds against the two before: > 10 flags a growing oscillation)."""
    import numpy as np

    from console.station import LAYOUT as CL
    from slave_station.station import LAYOUT as SL

    s, c, cfg = result.slave, result.console, result.config
    drift = cfg.scaling.k_p * np.linalg.norm(SL.get(s, "tdpa_drift"), axis=1)
    v2 = np.sum(SL.get(s, "v_s") ** 2, axis=1)
    n = int(round(2.0 / cfg.dt))
    growth = (
        float(np.mean(v2[-n:]) / max(np.mean(v2[-2 * n : -n]), 1e-12)) if len(v2) > 2 * n else None
    )
    return {
        "tdpa_drift_max_mm": 1e3 * float(drift.max()) if drift.size else None,
        "tdpa_drift_final_mm": 1e3 * float(drift[-1]) if drift.size else None,
        "tdpa_diss_master_j": float(CL.get(c, "tdpa_diss")[-1, 0]) if len(c) else None,
        "tdpa_diss_slave_j": float(SL.get(s, "tdpa_diss")[-1, 0]) if len(s) else None,
        "tdpa_w_min_j": float(min(CL.get(c, "tdpa_w").min(), SL.get(s, "tdpa_w").min())) if len(s) else None,
        "energy_growth": growth,
    }  # fmt: skip


def _local(runs: list[dict], jobs: int, done: Callable[[dict], None]) -> None:
    import multiprocessing as mp

    if jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {jobs}")
    pool = mp.get_context("spawn").Pool(min(jobs, len(runs)))
    try:
        for row in pool.imap_unordered(run_one, runs):
            if row is not None:
                done(row)
    except BaseException:  # Ctrl-C: the runs under way are dropped, the finished ones are kept
        pool.terminate()
        raise
    finally:
        pool.close()
        pool.join()


def _dask(runs: list[dict], address: str, done: Callable[[dict], None]) -> None:
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise ConfigError(
            f"--scheduler needs Dask distributed: pip install 'bht[{DASK_EXTRA}]'"
        ) from None
    with Client(address, timeout="20s") as client:
        futures = client.map(run_one, runs, pure=False)
        try:
            for f in as_completed(futures):
                row = f.result()
                if row is not None:
                    done(row)
        except KeyboardInterrupt:
            client.cancel(futures)
            raise


def sweep(
    runs: list[dict], out: Path, jobs: int = 2, scheduler: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[dict]:  # fmt: skip
    """Run what out/runs/ does not hold yet; return every run's row, in plan order."""
    store = out / "runs"
    store.mkdir(parents=True, exist_ok=True)
    todo = [r for r in runs if not (store / f"{r['id']}.json").exists()]

    def done(row: dict) -> None:
        tmp = store / f"{row['id']}.tmp"
        tmp.write_text(json.dumps(row, indent=1) + "\n")
        tmp.replace(store / f"{row['id']}.json")
        if progress is not None:
            progress(1)

    try:
        if todo and scheduler is not None:
            _dask(todo, scheduler, done)
        elif todo:
            _local(todo, jobs, done)
    finally:
        rows = collect(runs, out)
        write_table(rows, out)
    return rows


def collect(runs: list[dict], out: Path) -> list[dict]:
    rows = []
    for r in runs:
        p = out / "runs" / f"{r['id']}.json"
        if p.exists():
            rows.append(json.loads(p.read_text()))
    return rows


def write_table(rows: list[dict], out: Path) -> None:
    """out/table.json and out/table.csv (columns: the union of the rows' keys, in order)."""
    (out / "table.json").write_text(json.dumps(rows, indent=1) + "\n")
    cols: list[str] = []
    for row in rows:
        cols += [k for k in row if k not in cols]
    with (out / "table.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for row in rows:
            w.writerow({k: _cell(row.get(k)) for k in cols})


def _cell(v: Any) -> Any:
    if isinstance(v, (dict, list)):
        return json.dumps(v)
    return "" if v is None else v


# ------------------------------------------------------------------------------ the figure
def write_figure(rows: list[dict], grid, metrics: list[str], path: Path,
                 bounds: dict[str, float] | None = None) -> None:  # fmt: skip
    """Each metric against the first grid key (numeric), one line per combination of the others."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x_key, others = grid[0][0], [k for k, _ in grid[1:]]
    fig, axes = plt.subplots(len(metrics), 1, figsize=(7, 2.4 * len(metrics)), sharex=True,
                             squeeze=False)  # fmt: skip
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(str(row.get(k)) for k in others), []).append(row)
    for ax, metric in zip(axes[:, 0], metrics, strict=True):
        for label, grp in sorted(groups.items()):
            xs = sorted({float(r[x_key]) for r in grp})
            ys = [[r.get(metric) for r in grp if float(r[x_key]) == x] for x in xs]
            ys = [[y for y in v if y is not None and math.isfinite(y)] for v in ys]
            pts = [(x, min(v), sum(v) / len(v), max(v)) for x, v in zip(xs, ys, strict=True) if v]
            if not pts:
                continue
            px, lo, mean, hi = zip(*pts, strict=True)
            name = ", ".join(f"{k}={v}" for k, v in zip(others, label, strict=True)) or metric
            ax.plot(px, mean, marker="o", label=name)
            ax.fill_between(px, lo, hi, alpha=0.2)
        if bounds and metric in bounds:
            ax.axhline(bounds[metric], color="k", ls="--", lw=0.8)
        ax.set_ylabel(metric, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel(x_key)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# The bounds (docs/delay.md): tracking < 2 mm, attenuation >= 10 dB, contact loss <= 0.02,
# f_env peak <= 3 N
BOUNDS = {
    "tracking_error_slave_max_mm": 2.0, "tracking_error_master_max_mm": 2.0,
    "hf_attenuation_db": 10.0, "contact_loss_fraction": 0.02, "f_env_peak_n": 3.0,
    "tdpa_drift_max_mm": 2.0,
}  # fmt: skip


# ------------------------------------------------------------------------------ the command
def run(args: argparse.Namespace) -> int:
    grid = parse_grid(args.grid)
    seeds = parse_seeds(args.seeds)
    metrics = [m.strip() for m in args.plot.split(",") if m.strip()]
    if metrics and not grid:
        raise ConfigError("--plot needs at least one --grid key to plot against")
    output_dir(args.out, "--out")
    runs = plan(args.name, grid, list(args.overrides), seeds)
    have = sum((args.out / "runs" / f"{r['id']}.json").exists() for r in runs)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), initial=have, unit="run", desc="sweep", file=sys.stderr,
                   disable=None)  # fmt: skip
    try:
        rows = sweep(runs, args.out, args.jobs, args.scheduler, bar.update if bar else None)
    except KeyboardInterrupt:
        n = len(collect(runs, args.out))
        print(f"bht sweep: interrupted; {n} of {len(runs)} runs kept in {args.out}/runs "
              "(run the same command again to finish)", file=sys.stderr)  # fmt: skip
        return 130
    finally:
        if bar is not None:
            bar.close()
    if metrics and rows:
        unknown = [m for m in metrics if m not in rows[0]]
        if unknown:
            raise ConfigError(f"--plot: unknown metric(s) {', '.join(unknown)}; "
                              f"valid: {', '.join(k for k in rows[0] if k != 'id')}")  # fmt: skip
        write_figure(rows, grid, metrics, args.out / "figure.png", BOUNDS)
    print(f"bht sweep: {len(rows)} runs; table in {args.out}/table.csv, table.json"
          + (", figure.png" if metrics else ""))  # fmt: skip
    return 0
