"""`bht bench`: the CPU benchmarks on tiny sizes, checked against independent facts (a ratio is the
ratio of the figures it names, a realtime factor matches the wall clock around the run, every
figure's min <= median <= max), the table and docs regeneration, and one-line errors."""

import subprocess
import sys
import time

import pytest

from bht.bench import cli, compute
from common import jit


def _spread_ok(s: dict) -> bool:
    return s["min"] <= s["median"] <= s["max"]


def test_station_steps_report_both_stations_with_ordered_percentiles():
    r = compute.station_steps(0.6, 2)
    for role in ("console", "slave"):
        assert _spread_ok(r[role]["p50_us"]) and _spread_ok(r[role]["p99_us"])
        assert 0 < r[role]["p50_us"]["median"] <= r[role]["p99_us"]["median"]
    assert r["steps_per_run"] == 600 - 60
    for mode in ("default", "frozen"):  # the collector comparison: ordered, counted
        for role in ("console", "slave"):
            g = r["gc"][mode][role]
            assert g["p50_us"]["median"] <= g["p99_us"]["median"] <= g["p100_us"]["median"]
        assert r["gc"][mode]["gen2_collections"]["min"] >= 0


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not importable")
def test_speed_ups_are_the_ratios_of_the_two_paths_figures():
    """With one run each speed-up is exactly reference / compiled of the figures it names."""
    r = compute.station_steps(0.3, 1)
    assert r["path"] == "compiled"
    for role in ("console", "slave"):
        ratio = r["reference"][role]["p50_us"]["median"] / r[role]["p50_us"]["median"]
        assert r["speedup_p50"][role]["median"] == pytest.approx(ratio, rel=0.01)
    d = compute.dof_growth(200, 1)
    for arm in ("2dof", "7dof"):
        ratio = d["reference"][arm]["p50_us"]["median"] / d[arm]["p50_us"]["median"]
        assert d["speedup_p50"][arm]["median"] == pytest.approx(ratio, rel=0.01)


def test_start_cost_runs_cold_then_warm_on_one_fresh_cache_and_the_reference():
    """The fake launcher records what each start was given; the differences are of the figures."""
    seen = []

    def launch(cmd, env, check):
        seen.append((env[jit.ENV], env["NUMBA_CACHE_DIR"]))
        time.sleep(0.01 * len(seen))  # cold < warm < reference here: only the arithmetic counts

    r = compute.start_cost(1, launch=launch)
    assert [p for p, _ in seen] == ["compiled", "compiled", "reference"]
    assert len({c for _, c in seen}) == 1  # warm reuses the cache the cold start filled
    assert r["cold_minus_warm_s"]["median"] == pytest.approx(
        r["cold_s"]["median"] - r["warm_s"]["median"], abs=0.011
    )


def test_dof_growth_ratio_is_the_ratio_of_its_figures():
    r = compute.dof_growth(300, 1)
    ratio = r["ratio_7dof_to_3dof_p50"]["median"]
    assert ratio == pytest.approx(
        r["7dof"]["p50_us"]["median"] / r["3dof"]["p50_us"]["median"], rel=0.02
    )
    assert r["target_met"] == (ratio <= 3.0)


def test_passivity_cost_ratio_is_the_ratio_of_its_figures_and_is_tabled():
    r = compute.passivity_cost(300, 1)
    ratio = r["ratio_layer_to_braic_p50"]["median"]
    assert ratio == pytest.approx(
        r["layer"]["p50_us"]["median"] / r["braic_slave"]["p50_us"]["median"], rel=0.02
    )
    assert r["target_met"] == (r["layer"]["p50_us"]["median"] <= r["target_us"])
    res = {"mode": "quick", "machine": cli.machine(), "passivity": r}
    assert "TDPA layer (both ports)" in cli.format_table(res)


def test_lockstep_speed_matches_the_wall_clock():
    t0 = time.perf_counter()
    r = compute.lockstep_speed(0.5, 1)
    wall = time.perf_counter() - t0  # includes the split run and the set-up: an upper bound
    assert 0.5 / wall <= r["realtime_factor"]["median"]
    assert r["plant"] == "lab" and r["ideal_realtime_factor"]["median"] > 0  # issue 12's pair
    assert r["lab_floor_met"] == (r["realtime_factor"]["median"] >= r["lab_floor"])
    split = r["split_cpu_us_per_tick"]
    parts = (
        "console.step",
        "slave.step",
        "master.read",
        "master.write",
        "slave.read",
        "slave.write",
    )
    assert split["total"] == pytest.approx(
        sum(split[p] for p in parts) + split["loop_rest"], abs=0.5
    )


def test_table_and_docs_regeneration(tmp_path):
    res = {"mode": "quick", "machine": cli.machine(), "lockstep": compute.lockstep_speed(0.3, 1)}
    res["machine"]["loadavg_end"] = [1.0, 1.0, 1.0]
    text = cli.format_table(res)
    assert "lockstep realtime factor" in text and res["machine"]["date"] in text
    assert "the ideal plant, same path, same run" in text
    doc = tmp_path / "b.md"
    doc.write_text(f"intro\n{cli.BEGIN}\nold\n{cli.END}\nkeys\n")
    cli.write_docs(doc, res, text)
    out = doc.read_text()
    assert out.startswith("intro\n") and out.endswith(f"{cli.END}\nkeys\n") and "old" not in out
    assert text in out


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--only", "steps"], ["--only", "steps", "valid: models, step, dof"]),
        (["--docs", "/nonexistent/x.md"], ["/nonexistent"]),
    ],
)
def test_bad_arguments_give_one_line_errors(argv, words, tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "bht.cli", "bench", *argv],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode != 0
    err = p.stderr.strip()
    assert len(err.splitlines()) == 1 and all(w in err for w in words), err


def test_docs_without_markers_is_refused_before_running(tmp_path):
    doc = tmp_path / "b.md"
    doc.write_text("no markers\n")
    p = subprocess.run(
        [sys.executable, "-m", "bht.cli", "bench", "--docs", str(doc)],
        capture_output=True,
        text=True,
        timeout=600,  # a hang guard: the whole bench would run for minutes
    )
    assert p.returncode != 0 and "markers" in p.stderr
    assert "[bench]" not in p.stderr, "a section started before the refusal"
