"""A station given `--connect` to a Rerun viewer that is not there (issue 34): one warning, the
run as without a viewer, a prompt exit, no traceback. Before, both stations said nothing, the
console printed a traceback from its logger process and each exited about 36 s late."""

from __future__ import annotations

import socket
import time

import pytest

from runtime.rerun_sink import viewer_reachable

from .conftest import bht, free_ports


def test_viewer_reachable_is_a_tcp_connect_to_the_uris_host_and_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert viewer_reachable(f"rerun+http://127.0.0.1:{port}/proxy")
    assert not viewer_reachable(f"rerun+http://127.0.0.1:{port}/proxy")  # closed now
    assert not viewer_reachable("rerun+http://127.0.0.1:notaport/proxy")


@pytest.mark.live
def test_a_pair_with_no_viewer_behind_connect_warns_once_and_exits_promptly(tmp_path):
    """Both stations 3 s, `--connect` to a closed loopback port: rc 0, exactly one warning line
    naming the URI and the way out, no traceback, and done within the run plus a bound of 40 s for
    the two processes' start-up on a shared 2-core host (the old delay alone was ~36 s)."""
    (pc, ps, closed) = free_ports(3)
    uri = f"rerun+http://127.0.0.1:{closed}/proxy"
    common = ["--session", "noview", "--insecure", "--duration", "3", "--wait-peer", "60",
              "--connect", uri, "--out", str(tmp_path)]  # fmt: skip
    t0 = time.monotonic()
    procs = {
        "console": bht("console", *common, "--zenoh-listen", f"tcp/127.0.0.1:{pc}"),
        "slave": bht("slave", *common, "--zenoh-listen", f"tcp/127.0.0.1:{ps}",
                     "--zenoh-connect", f"tcp/127.0.0.1:{pc}"),
    }  # fmt: skip
    errs = {}
    for role, p in procs.items():
        _, errs[role] = p.communicate(timeout=120)
        assert p.returncode == 0, errs[role][-2000:]
    wall = time.monotonic() - t0
    print(f"\nno viewer: both stations done in {wall:.1f} s")
    for role, err in errs.items():
        warned = [ln for ln in err.splitlines() if "no Rerun viewer answers" in ln]
        assert warned == [
            f"bht {role}: WARNING: no Rerun viewer answers at {uri}: running without the live "
            "view (start `bht viewer` first, or leave out --connect)"
        ], err
        assert "Traceback" not in err and "gRPC" not in err, err
    assert wall <= 3.0 + 40.0
