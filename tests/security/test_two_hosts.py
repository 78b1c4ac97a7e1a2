"""Two hosts for real: `bht console` in one network namespace, `bht router` in another, `bht slave`
in a third, joined by veth pairs with 5 ms ± 1 ms one-way delay and loss on each direction
(tests/tools/netns.py), all over the secure deployment (mutual TLS, router ACL: deploy/secure).

Measured figures are printed (pytest -s) and summarised in docs/deploy.md. On one 2-core machine the
three "hosts" share the CPUs: the router runs at the stations' SCHED_FIFO priority (10) and the
wire emulator above it (tests/tools/netns.py, emulate), so that what is measured is the network and not
CPU starvation of the processes that stand in for other hosts.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from bht import certs
from console.station import LAYOUT as CL
from slave_station.station import LAYOUT as SL
from tests.distributed.conftest import (
    HANDSHAKE_MAX,
    assert_only_late_rejections,
    skip_if_cpu_starved,
)
from tests.tools import netns
from tests.tools.netns import ADDR, Impairment, TwoHosts

from .conftest import PEER, PY, REPO

REASON = netns.unavailable_reason()
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(REASON is not None, reason=f"two-host harness: {REASON}"),
]
PAUSED, ENGAGED = 3, 2
PORT = 7447
RTO_MIN_MS = 10.0  # the hosts' TCP tuning for the surgery network (docs/deploy.md)
# A 150 ms watchdog (default 50 ms): with the packet emulator, the router and the suite sharing two
# cores, one scheduling stall above 50 ms paused the pair before the cut under test (the 50 ms
# behaviour itself is tested in tests/sim/test_safety.py).
WATCHDOG_S = 0.15
WATCHDOG = ("--set", f"slave.safety.link_timeout_s={WATCHDOG_S}",
            "--set", f"master.safety.link_timeout_s={WATCHDOG_S}")  # fmt: skip


@pytest.fixture(scope="module")
def backend():
    b = netns.impairment_backend()
    if b is None:
        pytest.skip("no impairment backend: the kernel lacks netem and iptables is missing")
    return b


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki2")
    certs.issue(d)
    return d


class Deployment:
    """Router, console and slave (and a viewer-identity monitor) in the three namespaces."""

    def __init__(
        self, net: TwoHosts, pki: Path, out: Path, session: str, sample_link: str = "tls"
    ) -> None:
        """sample_link "udp": the stations' samples on a UDP session of their own (bht certs
        --sample-link udp), everything else on TLS as with "tls"."""
        self.net, self.out, self.session = net, out, session
        zdir = out / "zenoh"
        zdir.mkdir(parents=True, exist_ok=True)
        router = [f"{ADDR['router-console']}:{PORT}", f"{ADDR['router-slave']}:{PORT}"]
        self.cfg = {"router": zdir / "router.json5"}
        rcfg = certs.zenoh_config("router", pki, router, sample_link=sample_link)
        self.cfg["router"].write_text(json.dumps(rcfg))
        near = {"console": "router-console", "viewer": "router-console", "slave": "router-slave"}
        self.samples: dict[str, tuple[str, ...]] = {"console": (), "slave": ()}
        for role, end in near.items():
            cfg = certs.zenoh_config(role, pki, [f"{ADDR[end]}:{PORT}"])
            self.cfg[role] = zdir / f"{role}.json5"
            self.cfg[role].write_text(json.dumps(cfg))
            if sample_link == "udp" and role in self.samples:
                f = zdir / f"{role}-samples.json5"
                f.write_text(json.dumps(certs.samples_config(role, [f"{ADDR[end]}:{PORT}"])))
                self.samples[role] = ("--zenoh-samples-config", str(f))
        self.stderr: dict[str, list[str]] = {"console": [], "slave": []}
        self.running: dict[str, float] = {}
        self.states: list[dict] = []
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, duration: float, extra: tuple[str, ...] = WATCHDOG) -> None:
        """Router, monitor and both stations; `extra`: the stations' further arguments."""
        chrt = ["chrt", "-f", "10"] if shutil.which("chrt") else []
        r = self.net.popen(
            "router", [*chrt, PY, "-m", "bht.cli", "router", "--zenoh-config",
                       str(self.cfg["router"])],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        line = r.stderr.readline()
        assert "listening" in line, line + r.stderr.read()[-1000:]
        mon = self.net.popen(
            "console", [PY, PEER, str(self.cfg["viewer"]), "watch",
                        ",".join(f"bht/{self.session}/{r}/operating_state"
                                 for r in ("console", "slave")),  # the ACL's exact keys
                        str(duration + 60)],
            cwd=REPO, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert '"ready": true' in mon.stdout.readline()
        threading.Thread(target=self._read_monitor, args=(mon,), daemon=True).start()
        for role in ("console", "slave"):
            p = self.procs[role] = self.net.popen(
                role, [PY, "-m", "bht.cli", role, "--zenoh-config", str(self.cfg[role]),
                       "--session", self.session, "--duration", str(duration),
                       "--out", str(self.out), "--wait-peer", "40", "--insecure",
                       *self.samples[role], *extra],
                cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            )  # fmt: skip
            threading.Thread(target=self._read_station, args=(role, p), daemon=True).start()
        end = time.monotonic() + 60
        while len(self.running) < 2 and time.monotonic() < end:
            if any(p.poll() is not None for p in self.procs.values()):
                break
            time.sleep(0.05)
        assert len(self.running) == 2, self.stderr

    def _read_station(self, role: str, p: subprocess.Popen) -> None:
        for line in p.stderr:
            self.stderr[role].append(line)
            if ": running " in line:
                self.running[role] = time.monotonic()

    def _read_monitor(self, p: subprocess.Popen) -> None:
        for line in p.stdout:
            if line.startswith('{"t"'):
                self.states.append(json.loads(line))

    def wait_state_message(self, role: str, after: float, timeout_s: float) -> float | None:
        """Time the monitor (viewer identity, console side) received `role`'s operating_state
        published after `after`, i.e. the role's link through the router works again."""
        end = time.monotonic() + timeout_s
        key = f"bht/{self.session}/{role}/operating_state"
        while time.monotonic() < end:
            for s in list(self.states):
                if s["key"] == key and s["t"] > after:
                    return s["t"]
            time.sleep(0.02)
        return None

    def operator(self, word: str) -> subprocess.CompletedProcess:
        """`bht operator console WORD` from the console host, with the console's identity."""
        return self.net.run(
            "console", [PY, "-m", "bht.cli", "operator", "console", word, "--session",
                        self.session, "--zenoh-config", str(self.cfg["console"]),
                        "--insecure",  # as the stations here
                        "--wait", "40"],  # this machine's speed, as in test_safety_live.py
            timeout=60, cwd=REPO,
        )  # fmt: skip

    def finish(self, timeout_s: float) -> dict:
        for role, p in self.procs.items():
            p.wait(timeout_s)
            assert p.returncode == 0, "".join(self.stderr[role])[-3000:]
        stats = self.net.impairment_stats()
        info = {r: json.loads((self.out / f"{r}.json").read_text()) for r in self.procs}
        return {"info": info, "wire": stats, "backend": self.net.active_backend}


def _second_retry_after(cut_s: float) -> float:
    """Seconds from a cut to TCP's second retransmission after `cut_s` (exponential backoff
    from rto_min, doubling each time: retries at rto_min * (2^k - 1))."""
    k = 1
    while RTO_MIN_MS * 1e-3 * (2**k - 1) <= cut_s:
        k += 1
    return RTO_MIN_MS * 1e-3 * (2 ** (k + 1) - 1)


def metrics(out: Path, info: dict) -> dict:
    """sim.metrics on the two stations' telemetry, aligned as `bht demo` does."""
    from bht.demo import align_tables
    from sim.metrics import compute_metrics
    from sim.scenario import load_config

    ci = info["console"]
    cfg = load_config("table1", [f"duration_s={ci['duration_s']}"])
    c, s = align_tables(
        np.load(out / "console.npy"), ci["epoch"], np.load(out / "slave.npy"), cfg.dt
    )
    hw = ci.get("hold_window")
    hold = None if hw is None else (float(hw[0]), float(hw[1]))
    return compute_metrics(
        cfg.scenario, cfg.heart.rate_bpm, cfg.scaling.k_f, c, s, hold, 1.0, cfg.dt
    )


def _link_report(res: dict) -> str:
    lines = [f"wire backend {res['backend']}"]
    for end, w in res["wire"].items():
        lines.append(
            f"  {end} egress: {w.get('packets')} packets, {w.get('dropped')} dropped "
            f"({w.get('loss_measured_pct')} %), hold p50/p99/max {w.get('hold_ms_p50')}/"
            f"{w.get('hold_ms_p99')}/{w.get('hold_ms_max')} ms"
        )
    for role, i in res["info"].items():
        lk, lp = i["link"], i["loop"]
        lines.append(
            f"  {role} received: latency p50/p99/max {lk['latency_p50_us'] / 1e3:.2f}/"
            f"{lk['latency_p99_us'] / 1e3:.2f}/{lk['latency_max_us'] / 1e3:.1f} ms; peer sent "
            f"{res['info']['slave' if role == 'console' else 'console']['link']['messages_sent']}"
            f", received {lk['messages_received']}, accepted {lk['messages_accepted']}, "
            f"overwritten {lk['messages_overwritten']}; deadline misses {lp['deadline_misses']}"
            f"; state {i['station']['state_fraction']}, link losses "
            f"{i['station'].get('link_losses')}"
        )
    return "\n".join(lines)


def test_one_percent_loss_meets_table1_bounds(backend, pki, tmp_path):
    """15 s of table1 (the surgeon's hold window starts at ~11.8 s) through the router."""
    duration = 15.0
    imp = Impairment(delay_ms=5.0, jitter_ms=1.0, loss_pct=1.0)
    with TwoHosts(impairment=imp, workdir=tmp_path / "net", rto_min_ms=RTO_MIN_MS) as net:
        dep = Deployment(net, pki, tmp_path, "nn1")
        dep.start(duration)
        res = dep.finish(duration + 60)
    m = metrics(tmp_path, res["info"])
    print(f"\n1 % loss: {_link_report(res)}\n  metrics {json.dumps(m)}")
    skip_if_cpu_starved({r: i["loop"] for r, i in res["info"].items()})
    for role, i in res["info"].items():
        assert i["loop"]["cycles"] == int(duration * 1000), role
        assert_only_late_rejections(i["link"], imp.delay_ms)
        # the delay is really there: the median is not below the emulator's 5 - 1 ms minimum
        # (how far above it this machine delivers is printed, not asserted)
        assert i["link"]["latency_p50_us"] / 1e3 >= imp.delay_ms - imp.jitter_ms, i["link"]
    assert m["tracking_error_master_max_mm"] < 2.0
    assert m["tracking_error_slave_max_mm"] < 2.0
    assert m["hf_attenuation_db"] >= 10.0
    assert m["f_env_peak_n"] <= 3.0
    for end in ("console", "slave"):
        assert 0.3 <= res["wire"][end]["loss_measured_pct"] <= 2.5, res["wire"]


@pytest.mark.parametrize("sample_link", ["udp", "tls"])
def test_100_ms_delay_with_tdpa_keeps_both_observers_passive(backend, pki, tmp_path, sample_link):
    """Issue 15: 100 +- 5 ms one way, 1 % loss (common.linkmodel's figures on both station
    ends), teleop.passivity = "tdpa", 15 s of table1 through the router (watchdog 0.5 s).

    udp: the samples on the stations' UDP sample sessions (bht certs --sample-link udp), the
    rest on TLS; tls: everything on TLS, where a lost segment holds every later sample (measured:
    a standing queue of ~2.5 s, the stations PAUSED ~92 % of the run; docs/delay.md). Asserted,
    as they hold on any machine: both passivity observers >= 0, no FAULT, f_env <= 3 N, tracking
    < 2 mm, and no sample rejected but for lateness or order. The engaged fraction, latency and
    the attenuation and contact loss of the hold window are printed (they depend on this
    machine's load; docs/delay.md has the figures)."""
    duration = 15.0
    imp = Impairment(delay_ms=100.0, jitter_ms=5.0, loss_pct=1.0)
    extra = ("--set", "slave.safety.link_timeout_s=0.5", "--set",
             "master.safety.link_timeout_s=0.5", "--set", 'teleop.passivity="tdpa"')  # fmt: skip
    with TwoHosts(impairment=imp, workdir=tmp_path / "net", rto_min_ms=RTO_MIN_MS) as net:
        dep = Deployment(net, pki, tmp_path, "tdpa1", sample_link)
        dep.start(duration, extra)
        res = dep.finish(duration + 60)
    m = metrics(tmp_path, res["info"])
    s, c = np.load(tmp_path / "slave.npy"), np.load(tmp_path / "console.npy")
    drift = 0.7 * 1e3 * np.linalg.norm(SL.get(s, "tdpa_drift"), axis=1).max()  # k_p = 0.7
    w_min = min(SL.get(s, "tdpa_w").min(), CL.get(c, "tdpa_w").min())
    rejected = {r: i["link"].get("rejected") for r, i in res["info"].items()}
    print(f"\n100 ms + tdpa, samples over {sample_link}: {_link_report(res)}\n"
          f"  metrics {json.dumps(m)}\n  drift max {drift:.2f} mm, W min {w_min:.3g} J, "
          f"rejected {rejected}")  # fmt: skip
    skip_if_cpu_starved({r: i["loop"] for r, i in res["info"].items()})
    for i in res["info"].values():
        assert i["loop"]["cycles"] == int(duration * 1000)
        assert i["station"]["final_state"] != "FAULT"
        assert "FAULT" not in i["station"]["state_fraction"]
        late = {k for k, n in i["link"]["rejected"].items() if n}
        # late, reordered by the jitter, or (over TLS) more than 1000 behind after a stall; and
        # at start-up what the peer sent before it knew this run (two round trips of 200 ms)
        assert late <= {"stale", "out_of_order", "seq_jump", "peer_epoch"}, late
        assert i["link"]["rejected"].get("peer_epoch", 0) <= HANDSHAKE_MAX + 4 * imp.delay_ms
        assert i["link"]["messages_accepted"] > 0
    assert w_min >= -1e-9  # both observers stayed non-negative
    assert np.linalg.norm(SL.get(s, "f_env"), axis=1).max() <= 3.0
    assert m["tracking_error_master_max_mm"] < 2.0
    assert m["tracking_error_slave_max_mm"] < 2.0


def test_five_percent_loss_keeps_running_and_reports_the_loss(backend, pki, tmp_path):
    duration = 10.0
    imp = Impairment(delay_ms=5.0, jitter_ms=1.0, loss_pct=5.0)
    with TwoHosts(impairment=imp, workdir=tmp_path / "net", rto_min_ms=RTO_MIN_MS) as net:
        dep = Deployment(net, pki, tmp_path, "nn5")
        dep.start(duration)
        res = dep.finish(duration + 60)
    print(f"\n5 % loss: {_link_report(res)}")
    skip_if_cpu_starved({r: i["loop"] for r, i in res["info"].items()})
    for i in res["info"].values():
        assert i["stopped_by"] == "duration" and i["loop"]["cycles"] == int(duration * 1000)
        assert i["station"]["final_state"] != "FAULT"
        lk = i["link"]
        assert lk["messages_sent"] == int(duration * 1000)
        assert 0 < lk["messages_received"] <= lk["messages_sent"]
    for end in ("console", "slave"):
        assert 3.0 <= res["wire"][end]["loss_measured_pct"] <= 7.5, res["wire"]
    f_env = SL.get(np.load(tmp_path / "slave.npy"), "f_env")
    assert np.all(np.isfinite(f_env)) and np.linalg.norm(f_env, axis=1).max() < 3.0


def test_cutting_the_slave_link_pauses_retracts_and_restoring_allows_a_clean_reengage(
    backend, pki, tmp_path
):
    """Cut the router <-> slave veth for 3.5 s while engaged and pressing on the beating tissue
    (table1's tool is in contact from ~6 s), restore it, then engage again from the console
    host (`bht operator console engage`, the surgeon's pedal)."""
    # 3.5 s: retraction under way at restore; 26 s: the link may take up to 8 s to come back
    # (waited for below) and the re-engage then needs the operator's start-up and 2 s to watch
    duration, t_cut_after, hold_cut = 26.0, 9.5, 3.5
    have_operator = importlib.util.find_spec("bht.operator") is not None
    imp = Impairment(delay_ms=5.0, jitter_ms=1.0, loss_pct=1.0)
    ev: dict[str, float | None] = {}
    with TwoHosts(impairment=imp, workdir=tmp_path / "net", rto_min_ms=RTO_MIN_MS) as net:
        dep = Deployment(net, pki, tmp_path, "cut1")
        dep.start(duration)
        time.sleep(t_cut_after)
        ev["cut"] = net.cut("slave")
        time.sleep(hold_cut)
        ev["restore"] = net.restore("slave")
        ev["slave_heard"] = dep.wait_state_message("slave", ev["restore"], 8.0)
        time.sleep(0.3)
        ev["engage"] = time.monotonic()
        op = dep.operator("engage") if have_operator else None
        res = dep.finish(duration + 60)
    print(f"\ncut: {_link_report(res)}")
    skip_if_cpu_starved({r: i["loop"] for r, i in res["info"].items()})
    s, c = np.load(tmp_path / "slave.npy"), np.load(tmp_path / "console.npy")
    link = np.load(tmp_path / "slave_link.npy")
    t, st, ok = SL.get(s, "t")[:, 0], SL.get(s, "state")[:, 0], SL.get(s, "link_ok")[:, 0]
    target, f_env = SL.get(s, "kp_x_m"), SL.get(s, "f_env")
    tc, stc = CL.get(c, "t")[:, 0], CL.get(c, "state")[:, 0]
    t_cut, t_res = ev["cut"], ev["restore"]

    def first(tt, mask, after):
        i = np.flatnonzero(mask & (tt > after))
        return float(tt[i[0]]) if i.size else None

    k_cut = int(np.searchsorted(t, t_cut))
    assert st[k_cut - 1] == ENGAGED, "the slave was following before the cut"
    det_slave = first(t, st == PAUSED, t_cut) - t_cut
    det_console = first(tc, stc == PAUSED, t_cut) - t_cut
    det_lease = first(t, link[:, 1] == 0, t_cut) - t_cut
    t_back = first(t, ok == 1, t_res)
    # from the pause (samples already in flight are still followed before it) to the restore
    during = (t >= t_cut + det_slave) & (t < t_res)
    retract_mm = 1e3 * (target[during, 0][0] - target[during, 0].min())
    f_hold = float(np.linalg.norm(f_env[during], axis=1).max())
    f_at_cut, f_at_restore = float(f_env[k_cut, 0]), float(f_env[during][-1, 0])
    stale = link[(link[:, 0] > t_res) & (link[:, 2] > 100.0), 2]  # [ms]
    report = (
        f"cut: slave PAUSED after {1e3 * det_slave:.0f} ms, console PAUSED after "
        f"{1e3 * det_console:.0f} ms, slave saw the console's liveliness go after "
        f"{det_lease:.2f} s (lease 1 s); retracted {retract_mm:.1f} mm; f_env {f_at_cut:.2f} N at "
        f"the cut, peak {f_hold:.2f} N while cut, {f_at_restore:.2f} N at the restore; "
        f"link back {t_back - t_res:.2f} s after restore (monitor: "
        f"{(ev['slave_heard'] or np.nan) - t_res:.2f} s); {stale.size} master samples older "
        f"than 100 ms arrived after the restore (oldest {stale.max() if stale.size else 0:.0f} ms)"
    )
    print(report)
    # both watchdogs hold their invariant: never ENGAGED on a peer sample older than the timeout
    assert np.all(SL.get(s, "master_age")[st == ENGAGED, 0] <= WATCHDOG_S)
    age_c = CL.get(c, "slave_age")[:, 0]  # NaN until the first slave sample (engaged before it)
    assert np.all(age_c[np.isfinite(age_c) & (stc == ENGAGED)] <= WATCHDOG_S)
    assert np.all(st[(t >= t_cut + det_slave) & (t < t_res)] == PAUSED)
    # not asserted: the peer's liveliness token is seen to go only when the link is back (a
    # TLS write blocked on the dead link keeps the session from expiring); the stations do not
    # rely on it for a link cut, sample age (above) detects it
    assert retract_mm >= 3.0  # after 1 s of hold, at 5 mm/s
    assert np.all(np.diff(target[during, 0]) <= 1e-12)  # only away from the tissue (-x)
    # the control loop keeps running through the cut (with Zenoh's lowlatency transport a put
    # blocked on the dead link and the slave's loop stopped for the whole cut)
    # (a put blocked on the dead link stopped the loop for the cut's whole length: that, and not
    # this machine's scheduling, is what the bound tells apart)
    gap_ms = 1e3 * float(np.diff(t[(t > t_cut) & (t < t_res + 1.0)]).max())
    print(f"longest slave tick gap from the cut to 1 s after the restore: {gap_ms:.1f} ms")
    assert gap_ms < 1e3 * hold_cut / 2
    assert f_at_cut > 0.3, "in contact when the link was cut"
    assert f_hold < 3.0 and f_at_restore < 0.5 * f_at_cut  # bounded, then backed off
    # TCP retransmits at rto_min * (2^k - 1) after the cut: the link is back by the second
    # retransmission after the restore (the first one may be lost to the emulated 1 %)
    assert t_back is not None and t_back - t_res < _second_retry_after(hold_cut) - hold_cut
    k_back = int(np.searchsorted(t, t_back))
    k_eng = int(np.searchsorted(t, ev["engage"]))
    still = 1e3 * float(np.abs(target[k_back:k_eng] - target[k_back]).max())
    assert np.all(st[k_back:k_eng] == PAUSED) and still < 1e-3, "nothing moves until re-engage"
    if not have_operator:
        print("no `bht operator` in this tree: re-engage not tested")
        assert np.all(st[k_back:] == PAUSED)
        return
    assert op is not None and op.returncode == 0, op.stderr[-1500:] if op else ""
    assert res["info"]["console"]["link"]["operator_commands"] == ["engage"]
    t_eng = first(t, st == ENGAGED, ev["engage"])
    assert t_eng is not None, "the slave re-engaged after the console's engage"
    k = int(np.searchsorted(t, t_eng))
    end = int(np.searchsorted(t, min(t_eng + 2.0, t[-1])))
    step_mm = 1e3 * float(np.linalg.norm(np.diff(target[k - 1 : end], axis=0), axis=1).max())
    print(
        f"re-engage: engaged {t_eng - ev['engage']:.2f} s after `bht operator console engage`, "
        f"largest reference step in the 2 s after it {step_mm:.3f} mm"
    )
    assert step_mm < 1.0
