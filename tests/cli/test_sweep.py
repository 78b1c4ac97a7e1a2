"""bht sweep: the plan, the table, resuming after an interruption, and a Dask cluster giving the
same table as local processes."""

from __future__ import annotations

import csv
import json

import pytest

from bht import sweep
from bht.cli import main
from common.errors import ConfigError

TINY = ["duration_s=0.3"]  # a few hundred ticks: the table's plumbing, not the physics


def test_the_plan_is_the_product_of_the_grid_and_the_seeds():
    grid = sweep.parse_grid(["link.delay_ms=0,50,100", "teleop.passivity=none,tdpa"])
    runs = sweep.plan("table1", grid, TINY, [0, 1])
    assert len(runs) == 3 * 2 * 2 and len({r["id"] for r in runs}) == 12
    assert runs[0]["overrides"] == [*TINY, "link.delay_ms=0", "teleop.passivity=none", "seed=0"]
    assert sweep.plan("table1", grid, TINY, [0, 1])[5]["id"] == runs[5]["id"]  # stable ids


@pytest.mark.parametrize(
    ("argv", "word"),
    [(["--grid", "link.delay_ms"], "--grid"), (["--grid", "nope.key=1,2"], "nope.key"),
     (["--grid", "link.delay_ms=1", "--grid", "link.delay_ms=2"], "twice"),
     (["--seeds", "a"], "--seeds"), (["--grid", "link.loss=2"], "link.loss"),
     (["--plot", "f_env_peak_n"], "--plot")],
)  # fmt: skip
def test_bad_arguments_give_one_line_naming_them(argv, word, tmp_path, capsys):
    assert main(["sweep", "table1", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and word in err


def test_without_dask_the_error_names_the_extra(monkeypatch, tmp_path):
    import builtins

    real = builtins.__import__

    def no_dask(name, *a, **k):
        if name.startswith("dask"):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(ConfigError, match=r"bht\[dask\]"):
        sweep._dask([], "tcp://127.0.0.1:1", lambda row: None)


@pytest.mark.slow
def test_an_interrupted_sweep_keeps_its_runs_and_resumes(tmp_path):
    runs = sweep.plan("table1", sweep.parse_grid(["link.delay_ms=0,20"]), TINY, [0])
    calls = []

    def stop_after_one(n):
        calls.append(n)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep.sweep(runs, tmp_path, jobs=1, progress=stop_after_one)
    kept = json.loads((tmp_path / "table.json").read_text())
    assert len(kept) == 1  # the finished run is in the table
    first = tmp_path / "runs" / f"{kept[0]['id']}.json"
    stamp = first.stat().st_mtime_ns
    rows = sweep.sweep(runs, tmp_path, jobs=1)
    assert [r["id"] for r in rows] == [r["id"] for r in runs]
    assert first.stat().st_mtime_ns == stamp  # not run again
    with (tmp_path / "table.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert [t["link.delay_ms"] for t in table] == ["0", "20"]
    assert float(table[1]["f_env_peak_n"]) == rows[1]["f_env_peak_n"]


@pytest.mark.slow
def test_a_dask_cluster_gives_the_local_table(tmp_path):
    distributed = pytest.importorskip("distributed")
    runs = sweep.plan("table1", sweep.parse_grid(["link.delay_ms=0,30"]), TINY, [0, 1])
    local = sweep.sweep(runs, tmp_path / "local", jobs=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:  # fmt: skip
        remote = sweep.sweep(runs, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert remote == local
    assert (tmp_path / "dask" / "table.csv").read_text() == (
        tmp_path / "local" / "table.csv"
    ).read_text()
