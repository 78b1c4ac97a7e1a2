"""`bht tune` through the installed console script, as a user runs it."""

import json
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

BHT = shutil.which("bht") or str(Path(sys.executable).parent / "bht")


def run(*args, check=False):
    return subprocess.run(
        [BHT, "tune", *args], capture_output=True, text=True, timeout=120, check=check
    )


def test_json_output_for_table1():
    r = run("--preset", "table1", "--hr-min", "60", "--hr-max", "100", "--json", check=True)
    data = json.loads(r.stdout)
    assert set(data) == {"master", "slave"}
    for side in data.values():
        assert {"m", "c", "k", "omega_n", "zeta", "rules"} <= set(side)
        assert all({"name", "ok", "detail"} == set(rule) for rule in side["rules"])
    assert data["slave"]["omega_n"] == pytest.approx(50.0)
    assert data["master"]["omega_n"] == pytest.approx(0.5)
    assert all(rule["ok"] for side in data.values() for rule in side["rules"])


def test_text_output_and_plot(tmp_path):
    png = tmp_path / "bode.png"
    r = run("--preset", "slave-sluggish", "--plot", str(png), check=True)
    assert "[FAIL] slave_bandwidth" in r.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20000


def test_strict_exits_non_zero_when_a_rule_fails_and_zero_when_all_hold():
    """slave-sluggish fails the slave's bandwidth rule: with --strict, exit 1 naming it (without,
    exit 0: the report is an assessment); table1 passes either way."""
    r = run("--preset", "slave-sluggish", "--strict")
    assert r.returncode == 1 and "[FAIL] slave_bandwidth" in r.stdout
    assert r.stderr.strip().splitlines() == [
        "bht tune: --strict: rules fail: slave slave_bandwidth"
    ], r.stderr
    assert run("--preset", "slave-sluggish").returncode == 0
    assert run("--preset", "table1", "--strict").returncode == 0


def test_design_writes_a_config_that_tune_reads_back(tmp_path):
    out = tmp_path / "design.toml"
    run(
        "--design",
        "--hr-min",
        "100",
        "--hr-max",
        "180",
        "--ks",
        "100",
        "--km",
        "4",
        "--out",
        str(out),
        check=True,
    )
    cfg = tomllib.loads(out.read_text())
    assert cfg["slave"]["impedance"]["k"] == 100.0
    r = run("--config", str(out), "--json", check=True)
    data = json.loads(r.stdout)
    assert data["slave"]["omega_n"] == pytest.approx(10 * 2 * 3.141592653589793 * 180 / 60)
    assert data["master"]["zeta"] == pytest.approx(0.7)


@pytest.mark.parametrize(
    "args,expect",
    [
        (["--preset", "tabel1"], "valid presets: master-soft, slave-sluggish, table1, table2"),
        (["--hr-min", "120", "--hr-max", "60"], "--hr-min"),
        (["--hr-min", "nan"], "--hr-min (hr_min_bpm): Input should be a finite number"),
        (["--hr-max", "-5"], "--hr-max (hr_max_bpm): Input should be greater than 10"),
        (
            ["--design", "--hr-min", "60", "--hr-max", "100", "--ks", "-1", "--km", "4"],
            "--ks must be",
        ),
        (["--design", "--hr-min", "60", "--hr-max", "100", "--ks", "100"], "--km is required"),
        (["--hr-min", "abc"], "argument --hr-min: invalid float value: 'abc'"),
        (["--config", "/nonexistent.toml"], "does not exist"),
    ],
)
def test_bad_input_is_one_line_without_traceback(args, expect):
    r = run(*args)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert expect in lines[0]
    assert "Traceback" not in r.stderr


def test_config_with_negative_mass(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        "[master.impedance]\nm = -16.0\nc = 11.2\nk = 4.0\n[slave.impedance]\nm = 0.04\nc = 2.8\nk = 100.0\n"
    )
    r = run("--config", str(bad))
    assert r.returncode != 0
    assert "master.impedance.m" in r.stderr and "greater than 0" in r.stderr
