"""Safety of the stations in lockstep: link loss, clutch, re-engage, garbage input, stiff/fast heart.

A fault-injection loop drives the very station loop (runtime.StationLoop) and station classes the
processes run, over the in-process transport, cut in either direction on demand.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from common.devices import Reading
from common.messages import OperatingState as S
from console.role import CONSOLE
from console.station import LAYOUT as CL
from runtime.loop import StationLoop
from runtime.transport import InProcessTransport
from sim.lockstep import WIRE_OFFSET_S, ephemeral_keys
from sim.scenario import build_console, build_slave, load_config
from slave_station.role import SLAVE
from slave_station.station import LAYOUT as SL

pytestmark = pytest.mark.slow
DT = 1e-3


class _Glitching:
    """The slave device with its force sensor reading NaN at one instant (a glitch)."""

    def __init__(self, device, t_bad: float | None) -> None:
        self.device, self.t_bad = device, t_bad

    def read(self) -> Reading:
        r = self.device.read()
        if self.t_bad is not None and abs(r.t - self.t_bad) < DT / 2:
            r = Reading(r.t, r.q, r.v, np.array([np.nan, 0.0]))
        return r

    def write(self, tau: np.ndarray) -> None:
        self.device.write(tau)


def run_faults(
    overrides,
    duration,
    cut_to_slave=None,
    cut_to_console=None,
    events: dict[float, Callable] | None = None,
    corrupt_slave_at: float | None = None,
    device_events: dict[float, Callable] | None = None,
):
    """Lockstep run of the two station loops (runtime.StationLoop over the in-process transport,
    as sim.lockstep runs them); cut_*: (t0, t1) during which what that side publishes is dropped;
    events: {t: f(console, slave)}; device_events: {t: f(master device, slave device)}."""
    cfg = load_config("table1", [f"duration_s={duration}", *overrides])
    console, mdev = build_console(cfg)
    slave, sdev = build_slave(cfg)
    keys = ephemeral_keys()
    tc, ts = InProcessTransport.pair("console", "slave", 1)
    n = int(round(duration / DT))
    cl = StationLoop(CONSOLE, console, mdev, tc, n, wire_offset_s=WIRE_OFFSET_S,
                     key=keys["console"], peer_key=keys["slave"])  # fmt: skip
    sl = StationLoop(SLAVE, slave, _Glitching(sdev, corrupt_slave_at), ts, n,
                     wire_offset_s=WIRE_OFFSET_S, key=keys["slave"],
                     peer_key=keys["console"])  # fmt: skip
    truth = np.empty(n)
    pending = dict(sorted((events or {}).items()))
    pending_dev = dict(sorted((device_events or {}).items()))
    for i in range(n):
        t = i * DT
        for te in [te for te in pending if te <= t]:
            pending.pop(te)(console, slave)
        for te in [te for te in pending_dev if te <= t]:
            pending_dev.pop(te)(mdev, sdev)
        tc.cut = bool(cut_to_slave and cut_to_slave[0] <= t < cut_to_slave[1])
        ts.cut = bool(cut_to_console and cut_to_console[0] <= t < cut_to_console[1])
        tc.deliver(i, t + WIRE_OFFSET_S)
        ts.deliver(i, t + WIRE_OFFSET_S)
        tau_m, tau_s = cl.sense(i, t), sl.sense(i, t)
        truth[i] = sdev.contact_force()[0]
        cl.actuate(tau_m)
        sl.actuate(tau_s)
    return cfg, console, slave, cl.table, sl.table, truth


def _first(mask: np.ndarray) -> int:
    assert mask.any()
    return int(np.argmax(mask))


@pytest.fixture(scope="module")
def link_cut():
    """Cut both directions at 20 s for 4 s, during the hold; re-engage at 27 s."""
    return run_faults(
        [],
        32.0,
        cut_to_slave=(20.0, 24.0),
        cut_to_console=(20.0, 24.0),
        events={27.0: lambda c, s: c.engage()},
    )


def test_link_loss_is_detected_within_the_timeout(link_cut):
    _, console, slave, c, s, _ = link_cut
    t = SL.get(s, "t")[:, 0]
    state_s = SL.get(s, "state")[:, 0]
    assert state_s[(t > 15) & (t < 20)].min() == S.ENGAGED  # following before the cut
    i_pause = _first((t >= 20.0) & (state_s == S.PAUSED))
    detect = t[i_pause] - 20.0
    assert detect <= 0.050 + 2 * DT, detect  # last sample sent at 20 - dt, timeout 50 ms
    tc = CL.get(c, "t")[:, 0]
    i_cp = _first((tc >= 20.0) & (CL.get(c, "state")[:, 0] == S.PAUSED))
    assert tc[i_cp] - 20.0 <= 0.050 + 2 * DT
    assert slave.link_losses == 1 and console.link_losses == 1


def test_contact_force_stays_bounded_and_tool_retracts_during_loss(link_cut):
    _, _, _, _, s, truth = link_cut
    t = SL.get(s, "t")[:, 0]
    cut = (t >= 20.0) & (t < 24.0)
    assert truth[cut].max() < 3.0  # the heart keeps beating; Eq. (8) stays compliant
    target_x = SL.get(s, "kp_x_m")[:, 0]
    i0 = _first(t >= 20.0)
    held = target_x[i0 + 60]
    # retraction starts after link_timeout + retract_after (1 s) at 5 mm/s, bounded speed
    assert target_x[_first(t >= 23.99)] < held - 0.010
    assert np.max(np.abs(np.diff(target_x[cut]))) <= 0.005 * DT + 1e-12
    assert truth[(t > 23.0) & (t < 24.0)].max() < truth[(t > 19.0) & (t < 20.0)].max()


def test_nothing_moves_after_the_link_returns_until_reengage(link_cut):
    _, _, _, _, s, _ = link_cut
    t = SL.get(s, "t")[:, 0]
    state = SL.get(s, "state")[:, 0]
    target = SL.get(s, "kp_x_m")
    waiting = (t > 24.1) & (t < 27.0)
    assert np.all(state[waiting] == S.PAUSED)
    assert np.ptp(target[waiting], axis=0).max() < 1e-9  # the reference holds still
    i_eng = _first((t >= 27.0) & (state == S.ENGAGED))
    assert t[i_eng] - 27.0 < 0.01
    step = np.abs(np.diff(target, axis=0)).max(axis=1)
    assert step[i_eng - 5 : i_eng + 5].max() < 1e-3  # no reference step above 1 mm


def test_master_stops_at_the_workspace_wall_while_nothing_is_reflected(link_cut):
    """With no reflected force the surgeon keeps pushing for the contact he no longer feels; the
    console's virtual wall holds the handle at the workspace box (it used to drift toward the
    arm's stretched configurations, 13 cm out, with the torques saturating)."""
    _, console, _, c, _, _ = link_cut
    t = CL.get(c, "t")[:, 0]
    x, f_sur = CL.get(c, "x_m"), CL.get(c, "f_sur")
    h = console.safety.workspace_half
    cut = (t > 20.0) & (t < 27.0)
    assert np.abs(x[cut]).max() > h - 1e-3  # the hand did reach the wall in this run
    assert np.abs(x[cut]).max() < h + 1e-3  # and the handle stayed on it
    assert np.linalg.norm(f_sur[cut], axis=1).max() < 3.0  # no fight, no ringing
    assert not np.any(CL.get(c, "state")[:, 0] == S.FAULT)


def test_console_reflection_ramps_without_a_force_step(link_cut):
    _, console, _, c, _, _ = link_cut
    refl = CL.get(c, "reflection")[:, 0]
    tc = CL.get(c, "t")[:, 0]
    assert refl[(tc > 15) & (tc < 20)].min() == 1.0
    assert refl[(tc > 21) & (tc < 27)].max() == 0.0
    assert np.max(np.abs(np.diff(refl))) <= DT / console.safety.force_ramp_s + 1e-12
    assert refl[-1] == 1.0  # re-engaged


def test_clutch_holds_the_slave_and_reengages_without_a_jump():
    _, _, slave, _, s, truth = run_faults(
        [], 26.0, events={18.0: lambda c, s: c.clutch(), 22.0: lambda c, s: c.engage()}
    )
    t = SL.get(s, "t")[:, 0]
    state = SL.get(s, "state")[:, 0]
    target = SL.get(s, "kp_x_m")
    clutched = (t > 18.01) & (t < 22.0)
    assert np.all(state[clutched] == S.PAUSED)
    assert np.ptp(target[clutched], axis=0).max() < 1e-9  # holds (link fine: no retraction)
    assert truth[clutched].max() < 3.0
    assert np.abs(np.diff(target, axis=0)).max() < 1e-3
    assert state[-1] == S.ENGAGED


def test_console_silence_like_a_crash_retracts_the_slave():
    """The console stops sending for good (crash): detection, hold, then retraction."""
    _, _, slave, _, s, truth = run_faults([], 26.0, cut_to_slave=(20.0, 99.0))
    t = SL.get(s, "t")[:, 0]
    assert SL.get(s, "state")[-1, 0] == S.PAUSED
    target_x = SL.get(s, "kp_x_m")[:, 0]
    assert target_x[-1] <= target_x[_first(t >= 20.0)] - 0.019  # full 20 mm retraction
    assert truth[t > 20.0].max() < 3.0


def test_garbage_reading_faults_until_reset():
    _, console, slave, _, s, _ = run_faults(
        [], 16.0, corrupt_slave_at=14.0, events={15.0: lambda c, s: s.reset()}
    )
    t = SL.get(s, "t")[:, 0]
    state = SL.get(s, "state")[:, 0]
    tau = SL.get(s, "tau_s")
    faulted = (t >= 14.0) & (t < 15.0)
    assert np.all(state[faulted] == S.FAULT) and np.all(tau[faulted] == 0.0)
    # after reset: ENABLED and waiting for an explicit re-engage from the console
    assert np.all(state[(t > 15.01)] == S.ENABLED)


@pytest.mark.parametrize(
    "override,must_alarm",
    [
        (["tissue.stiffness=1000"], False),  # measured peak 1.4 N
        (["heart.rate_bpm=180"], False),  # measured peak 1.4 N
        (["tissue.stiffness=1000", "surgeon.target_felt_force_n=7"], True),  # pushes for ~3.5 N
    ],
)
def test_stiffer_or_faster_heart_stays_bounded_with_alarm(override, must_alarm):
    _, _, slave, c, s, truth = run_faults(override, 30.0)
    for table, layout in ((c, CL), (s, SL)):
        for name in ("x_m", "eps_m", "tau_m") if layout is CL else ("x_s", "eps_s", "tau_s"):
            assert np.all(np.isfinite(layout.get(table, name))), name
    f = np.linalg.norm(SL.get(s, "f_env"), axis=1)
    assert f.max() < 10.0
    alarm = SL.get(s, "alarm")[:, 0]
    np.testing.assert_array_equal(alarm == 1.0, f > slave.safety.f_env_alarm_n)
    assert slave.alarm_events == int(np.sum(np.diff(np.r_[0.0, alarm]) > 0))
    assert np.max(np.abs(SL.get(s, "tau_s"))) <= slave.safety.tau_max + 1e-12
    assert (slave.alarm_events >= 1) == must_alarm


def test_hand_presence_sensor_pauses_following_and_blocks_engage_until_the_hand_is_back():
    """Dead-man: at 15 s (in contact, holding) the stylus's presence sensor reads no hand. The
    console stops following at once, the slave holds its reference (compliant), the reflection
    ramps out; engage() is refused while the hand is away; with the hand back it re-engages and
    the slave re-indexes (no reference step)."""
    refused = []

    def engage_without_hand(c, s) -> None:
        c.engage()  # the surgeon presses engage without holding the stylus
        refused.append(c.state)

    def hand(present: bool):
        return lambda m, s: setattr(m, "hand_present", present)

    _, console, _, c_tab, s_tab, _ = run_faults(
        [], 22.0, events={17.0: engage_without_hand, 19.5: lambda c, s: c.engage()},
        device_events={15.0: hand(False), 19.0: hand(True)},
    )  # fmt: skip
    tc, cs = CL.get(c_tab, "t")[:, 0], CL.get(c_tab, "state")[:, 0]
    ss_, target = SL.get(s_tab, "state")[:, 0], SL.get(s_tab, "kp_x_m")
    assert np.all(cs[(tc > 14.0) & (tc < 15.0)] == S.ENGAGED)
    assert np.all(cs[(tc >= 15.0) & (tc < 19.5)] == S.PAUSED)  # at once, and engage refused
    assert refused == [S.PAUSED] and console.presence_pauses == 1
    assert np.all(ss_[(tc > 15.01) & (tc < 19.5)] == S.PAUSED)  # the slave holds
    assert np.ptp(target[(tc > 15.01) & (tc < 19.5)], axis=0).max() < 1e-9
    refl = CL.get(c_tab, "reflection")[:, 0]
    assert refl[(tc > 15.6) & (tc < 19.5)].max() == 0.0  # ramped out within force_ramp_s
    assert np.all(cs[tc > 19.6] == S.ENGAGED) and np.all(ss_[tc > 19.6] == S.ENGAGED)
    i_eng = int(np.argmax((tc > 19.5) & (ss_ == S.ENGAGED)))
    step = np.abs(np.diff(target, axis=0)).max(axis=1)
    assert step[i_eng - 5 : i_eng + 5].max() < 1e-3  # re-indexed: no reference jump
