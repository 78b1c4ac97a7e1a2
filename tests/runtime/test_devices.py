"""Devices chosen by name (runtime.devices): the built-in `sim`, an installed driver package found
through its entry point, `module:factory`, and one-line errors. The example driver of
examples/bht-example-driver is installed into a temporary folder (no download: --no-deps, no build
isolation) and drives a real console station process through the registry."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from common.errors import ConfigError
from runtime import devices
from sim import devices as sim_devices
from tests.distributed.conftest import REPO, free_ports

PY = sys.executable


def test_sim_is_built_in_and_resolves_to_the_simulated_hardware():
    assert "sim" in devices.device_names()
    assert devices.resolve("sim") is sim_devices.make_device


def test_an_unknown_name_is_one_line_that_names_the_valid_ones():
    with pytest.raises(ConfigError) as e:
        devices.resolve("phantom")
    msg = str(e.value)
    assert "\n" not in msg and "unknown device 'phantom'" in msg and "valid: " in msg
    assert all(name in msg for name in devices.BUILTIN)


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("no_such_module:make", "cannot import 'no_such_module'"),
        ("json:not_there", "json has no callable 'not_there'"),
        ("json:", "must be module:factory"),
    ],
)
def test_a_bad_module_factory_says_which_part_failed(spec, words):
    with pytest.raises(ConfigError, match=words):
        devices.resolve(spec)


@pytest.fixture(scope="module")
def example_driver(tmp_path_factory):
    """The example driver package installed into a folder of its own (put on PYTHONPATH)."""
    target = tmp_path_factory.mktemp("driver")
    r = subprocess.run(
        [PY, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--target",
         str(target), str(REPO / "examples" / "bht-example-driver")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    return target


def _console(tmp_path, device: str, pythonpath, duration: float = 1.0):
    (port, nobody) = free_ports(2)
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    out = tmp_path / "out"
    r = subprocess.run(
        [PY, "-m", "bht.cli", "console", "--insecure", "--device", device, "--duration", str(duration),
         "--wait-peer", "0", "--quiet", "--session", "dev", "--zenoh-listen",
         f"tcp/127.0.0.1:{port}", "--zenoh-connect", f"tcp/127.0.0.1:{nobody}", "--out",
         str(out)],
        capture_output=True, text=True, timeout=300, env=env, cwd=REPO, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    return r, out


def test_an_installed_driver_is_found_by_its_entry_point_name(example_driver):
    r = subprocess.run(
        [PY, "-c", "from runtime.devices import device_names; print(device_names())"],
        capture_output=True, text=True, timeout=60, env={**os.environ, "PYTHONPATH":
        str(example_driver)}, cwd=REPO,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(sorted({"example", *devices.BUILTIN}))


@pytest.mark.parametrize("spec", ["example", "bht_example_driver:make_device"])
def test_the_example_driver_runs_a_console_station(example_driver, tmp_path, spec):
    r, out = _console(tmp_path, spec, example_driver)
    assert r.returncode == 0, r.stderr[-2000:]
    info = json.loads((out / "console.json").read_text())
    n = 1000  # 1 s at 1 kHz
    assert info["loop"]["cycles"] == n
    dev = info["device"]
    # read and commanded once per tick by this station, read once more before: the driver has no
    # `home`, so the station took its origin from the first reading (docs/devices.md)
    assert dev["name"] == spec and dev["reads"] == n + 1 and dev["writes"] == n
    assert info["station"]["final_state"] in ("ENGAGED", "PAUSED")


def test_the_example_driver_refuses_the_slave_role_in_one_line(example_driver, tmp_path):
    (port,) = free_ports(1)
    r = subprocess.run(
        [PY, "-m", "bht.cli", "slave", "--insecure", "--device", "example", "--duration", "1", "--quiet",
         "--zenoh-listen", f"tcp/127.0.0.1:{port}"],
        capture_output=True, text=True, timeout=300, cwd=REPO, stdin=subprocess.DEVNULL,
        env={**os.environ, "PYTHONPATH": str(example_driver)},
    )  # fmt: skip
    assert r.returncode == 2
    assert _errors(r.stderr) == [
        "bht slave: error: the example driver is a master (console) device, not a slave one"
    ]


def test_an_unknown_device_on_the_command_line_is_one_line(tmp_path):
    r, _ = _console(tmp_path, "phantom", "")
    assert r.returncode == 2
    lines = _errors(r.stderr)
    assert len(lines) == 1 and "unknown device 'phantom'" in lines[0] and "sim" in lines[0]


def _errors(stderr: str) -> list[str]:
    """stderr without the --insecure warning these runs print first."""
    return [ln for ln in stderr.strip().splitlines() if "WARNING: --insecure" not in ln]
