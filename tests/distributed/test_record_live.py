"""`bht console --record-input` on a real-time run over Zenoh, and `--device replay --input` of
what it saved: one row per console period, and a replay feeds the master exactly the recorded
input (recorded again during the replay, the two files agree bit for bit)."""

import json

import numpy as np

from sim.replay import load_input
from tests.distributed.conftest import bht, free_ports


def _pair(tmp_path, name: str, console_args: list[str]) -> dict:
    port_c, port_s = free_ports(2)
    out = tmp_path / name
    common = ["--insecure", "--quiet", "--session", f"rec-{name}", "--duration", "2"]
    console = bht("console", *common, "--out", str(out), *console_args,
                  "--zenoh-listen", f"tcp/127.0.0.1:{port_c}",
                  "--zenoh-connect", f"tcp/127.0.0.1:{port_s}")  # fmt: skip
    slave = bht("slave", *common, "--out", str(out),
                "--zenoh-listen", f"tcp/127.0.0.1:{port_s}",
                "--zenoh-connect", f"tcp/127.0.0.1:{port_c}")  # fmt: skip
    try:
        for p in (console, slave):
            assert p.wait(120) == 0, p.stderr.read()[-2000:]
    finally:
        for p in (console, slave):
            if p.poll() is None:
                p.kill()
    return json.loads((out / "console.json").read_text())


def test_a_console_run_records_its_input_and_a_replay_feeds_it_back_exactly(tmp_path):
    first = tmp_path / "first.npz"
    info = _pair(tmp_path, "scripted", ["--record-input", str(first)])
    rec = load_input(first, info["dt"])
    assert len(rec) == info["loop"]["cycles"] == 2000
    assert rec.header["source"] == "hand" and rec.presence.all()
    assert np.abs(rec.force).max() > 0.0  # the scripted hand pushed

    again = tmp_path / "again.npz"
    info2 = _pair(tmp_path, "replay",
                  ["--device", "replay", "--input", str(first), "--record-input", str(again)])  # fmt: skip
    assert info2["device"]["name"] == "replay"
    rep = load_input(again, info2["dt"])
    assert len(rep) == len(rec)
    np.testing.assert_array_equal(rep.force, rec.force)
    np.testing.assert_array_equal(rep.presence, rec.presence)
