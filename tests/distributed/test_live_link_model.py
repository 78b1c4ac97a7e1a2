"""`link.*` on live stations (issue 34): the stations apply the config's link model to what they
receive, so `--set link.delay_ms=100` gives a 100 ms one-way link without a network namespace
(before, it was accepted and ignored: 0.47 ms measured)."""

from __future__ import annotations

import json

import pytest

from .conftest import bht, free_ports

pytestmark = [pytest.mark.slow, pytest.mark.live]


def test_a_live_pair_with_link_delay_ms_100_measures_the_delay(tmp_path):
    pc, ps = free_ports(2)
    common = ["--session", "delay100", "--insecure", "--duration", "4", "--wait-peer", "60",
              "--out", str(tmp_path), "--set", "link.delay_ms=100", "--set", "plant.profile=ideal"]  # fmt: skip
    procs = {
        "console": bht("console", *common, "--zenoh-listen", f"tcp/127.0.0.1:{pc}"),
        "slave": bht("slave", *common, "--zenoh-listen", f"tcp/127.0.0.1:{ps}",
                     "--zenoh-connect", f"tcp/127.0.0.1:{pc}"),
    }  # fmt: skip
    for p in procs.values():
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err[-2000:]
        assert "emulating link.* on what it receives from the" in err, err
    for role in procs:
        info = json.loads((tmp_path / f"{role}.json").read_text())
        link = info["link"]
        print(
            f"\n{role}: one-way latency p50 {link['latency_p50_us'] / 1e3:.1f} ms, "
            f"accepted {link['messages_accepted']}, emulated {info['link_emulated']}"
        )
        assert info["link_emulated"]["delay_ms"] == 100.0 and info["link_emulated"]["lost"] == 0
        assert link["messages_accepted"] > 1000
        # the delay is in what the station measures: at least the emulated 100 ms (the real
        # link's latency comes on top; how much is this machine's, printed, not asserted)
        assert link["latency_p50_us"] >= 100_000.0
