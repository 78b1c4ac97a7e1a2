"""Transport benchmark: one short run of every path, checked for structure and sanity."""

import sys

import psutil
import pytest

from bht.bench import transport

pytestmark = pytest.mark.slow

N = 300


@pytest.fixture(scope="module")
def result():
    res = transport.run(messages=N, repeats=1, warmup_s=0.1)
    mine = []
    for p in psutil.Process().children(recursive=True):
        try:
            cmd = " ".join(p.cmdline())
            if p.status() != psutil.STATUS_ZOMBIE and (
                "bht.bench.transport" in cmd or "router" in cmd
            ):
                mine.append(cmd)
        except psutil.NoSuchProcess:
            pass
    return res, mine


def test_no_process_left(result):
    assert result[1] == []


def test_every_path_delivers_the_messages(result):
    res, _ = result
    assert set(res["paths"]) == {"zenoh_peer", "zenoh_router", "udp", "zmq"}
    assert res["messages"] == N and res["repeats"] == 1 and res["rate_hz"] == 1000
    assert res["payload_bytes"] == 144  # one MasterSample on the wire (schema 4, with its tag)
    for name, p in res["paths"].items():
        assert p["sent"] == N, name
        assert p["received"] >= 0.95 * N, name
        assert p["lost"] == p["sent"] - p["received"], name
        assert p["rejected"] == 0, name


def test_latencies_are_plausible(result):
    res, _ = result
    codec = res["encode_decode_us"]["median"]
    for name, p in res["paths"].items():
        p50, p99 = p["p50_us"]["median"], p["p99_us"]["median"]
        # each message is encoded and decoded inside the measured interval
        assert 0.5 * codec < p50 <= p99, name
        assert p99 <= p["max_us"]["median"], name
        # the receive stamp comes before the decode, message by message
        assert 0 < p["recv_p50_us"]["median"] <= p50, name
        assert p["recv_p99_us"]["median"] <= p99, name
        for fig in ("p50_us", "p99_us"):
            s = p[fig]
            assert s["min"] <= s["median"] <= s["max"], (name, fig)


def test_ratios_are_those_of_the_reported_p50s(result):
    res, _ = result
    udp = res["paths"]["udp"]["p50_us"]["median"]
    assert set(res["ratio_to_udp_p50"]) == {"zenoh_peer", "zenoh_router", "zmq"}
    for name, r in res["ratio_to_udp_p50"].items():
        p50 = res["paths"][name]["p50_us"]["median"]
        assert r["median"] == pytest.approx(p50 / udp, rel=2e-3, abs=2e-3), name
    target = res["ratio_to_udp_p50"]["zenoh_peer"]["median"] <= 2.0
    assert res["target_zenoh_p50_le_2x_udp"] is target


def test_the_settings_that_ran_are_recorded(result):
    res, _ = result
    assert res["zenoh_version"]
    peer = res["paths"]["zenoh_peer"]["settings"]
    assert peer["config"]["transport/unicast/lowlatency"] is True  # the stations' peer default
    assert peer["config"]["transport/unicast/qos/enabled"] is False
    assert peer["publisher"]["express"] is True
    assert "DROP" in peer["publisher"]["congestion_control"]
    assert peer["endpoints"]["listen"] and peer["endpoints"]["connect"]
    via = res["paths"]["zenoh_router"]["settings"]
    assert via["config"]["mode"] == "client"
    assert via["config"]["transport/unicast/lowlatency"] is False  # never lowlatency via a router
    assert via["router"]["config"]["mode"] == "router"
    assert via["router"]["config"]["transport/unicast/lowlatency"] is False
    for name, p in res["paths"].items():
        # the RT policy each receiver got (SCHED_FIFO where permitted), and the router's
        assert p["settings"]["rt_policy"], name
    assert via["router"]["rt_policy"] in ("SCHED_FIFO 10", "nice -10", "none (not permitted)")


def test_a_failing_child_gives_one_clear_error():
    code = "import sys; print('error: port taken', file=sys.stderr); sys.exit(3)"
    kid = transport.Child("udp receiver", [sys.executable, "-c", code])
    try:
        with pytest.raises(
            transport.BenchError, match=r"udp receiver exited with code 3: error: port taken"
        ):
            kid.expect("ready", 10.0)
    finally:
        transport._stop_all([kid])
    assert kid.proc.poll() == 3


def test_bad_arguments_are_refused():
    with pytest.raises(transport.BenchError, match="messages and repeats"):
        transport.run(messages=0, repeats=1)
