"""`bht demo`'s two station command lines (bht.demo.station_commands), parsed by the real `bht`
parser as each station process parses them: the demo's options reach both stations, and the
slave connects to the console's port."""

from pathlib import Path

import pytest

from bht.cli import build_parser
from bht.cliutil import RECORDING_ID_ENV
from bht.demo import station_commands, station_env


def _stations(demo_argv: list[str]) -> dict:
    parser = build_parser()
    demo = parser.parse_args(["demo", *demo_argv])
    cmds = station_commands(demo, "s1", Path("out"), Path("k.key"), None, (7001, 7002))
    assert not any("rid" in part for cmd in cmds.values() for part in cmd)
    assert {role: cmd[1:4] for role, cmd in cmds.items()} == {
        "console": ["-m", "bht.cli", "console"], "slave": ["-m", "bht.cli", "slave"],
    }  # fmt: skip
    return {role: parser.parse_args(cmd[3:]) for role, cmd in cmds.items()}


@pytest.mark.parametrize("spin", [False, True])
def test_spin_wait_reaches_both_stations_or_neither(spin):
    got = _stations(["--duration", "5", *(["--spin-wait"] if spin else [])])
    assert {role: args.spin_wait for role, args in got.items()} == {"console": spin, "slave": spin}


def test_the_demo_options_and_endpoints_reach_the_stations():
    got = _stations(["--duration", "7", "--set", "seed=3", "--config", "table2"])
    for role, args in got.items():
        assert (args.duration, args.config, args.session, args.recording_id) == (
            7.0, "table2", "s1", None,
        ), role  # fmt: skip
        assert "seed=3" in args.overrides and str(args.save) == f"out/{role}.rrd"
    assert got["slave"].zenoh_connect == ["tcp/127.0.0.1:7001"]
    assert got["console"].zenoh_listen == ["tcp/127.0.0.1:7001"]
    assert got["slave"].zenoh_listen == ["tcp/127.0.0.1:7002"]


def test_the_recording_id_reaches_the_stations_in_their_environment_only():
    env = station_env("rid-123")
    assert env[RECORDING_ID_ENV] == "rid-123" and env["PATH"]
