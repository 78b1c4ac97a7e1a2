"""Band scheduling (heart_band.schedule) at the stations, step by step: the new models are the
design for the band (hand-computed from Sec. 3.2-3.3's rules), the response Eq. (8) / (9) runs on
is kept across the switch (no jump, where a restart of the model would jump by the whole
deflection), and nothing switches with the flag off."""

import math

import numpy as np

from common.config import PRESETS, HeartBand
from common.devices import Reading
from common.messages import MasterSample, OperatingState, SlaveSample
from common.wire import HeartRateMessage
from console.station import ConsoleStation
from sim.robots import MASTER, SLAVE
from slave_station.station import SlaveStation
from tests.station_checks import DT, MD, SD

S = OperatingState


def _cfg(schedule: bool):
    band = HeartBand(hr_min_bpm=60.0, hr_max_bpm=100.0, schedule=schedule)
    return PRESETS["table1"].model_copy(update={"heart_band": band})


def _console(schedule: bool) -> ConsoleStation:
    return ConsoleStation(
        _cfg(schedule), MD, MD.parameters(), DT, MD.task_position(MASTER.home_qpos)
    )


def _msg(band_max: float) -> HeartRateMessage:
    return HeartRateMessage(1, 1.0, 150.0, True, True, 60.0, 160.0, 60.0, band_max)


def _run_console(c: ConsoleStation, ticks: int, t0: int = 0) -> list[np.ndarray]:
    """Steps with a steady felt force and a beating f_env: x_imp_m of each tick (x axis)."""
    q = np.array(MASTER.home_qpos)
    out = []
    for i in range(t0, t0 + ticks):
        t = i * DT
        f_env = np.array([1.0 + 0.4 * math.sin(2 * math.pi * 2.5 * t), 0.0, 0.0])
        slave = SlaveSample(i + 1, t, S.ENGAGED, f_env, np.zeros(3), np.zeros(3))
        c.step(t, Reading(t, q, np.zeros(3), np.array([2.5, 0.0, 0.0]), True), slave)
        out.append(c.imp_out.x[0])
    return out


def test_console_redesigns_eq9_for_the_slaves_band_bumplessly():
    c = _console(True)
    before = _run_console(c, 2000)
    c.peer_heart(_msg(160.0))
    after = _run_console(c, 50, 2000)
    # the design for 60-160 bpm: omega_nm = omega_min / 10, m = k / w^2, c = 2 * 0.7 * sqrt(m k)
    w = 2 * math.pi * 60.0 / 60.0 / 10.0
    m = 4.0 / w**2
    np.testing.assert_allclose(c.impedance.model.m[:2], m, rtol=1e-12)
    np.testing.assert_allclose(c.impedance.model.c[:2], 2 * 0.7 * math.sqrt(m * 4.0), rtol=1e-12)
    assert (
        c.cfg.heart_band.hr_max_bpm == 160.0
        and c.cfg.master.gains == PRESETS["table1"].master.gains
    )
    steps = np.abs(np.diff(before[-50:] + after))
    assert steps[49] <= 2.0 * steps[:49].max()  # the switch: no larger than a normal tick's change
    assert abs(before[-1]) > 100 * steps[:49].max()  # a restart at 0 would have jumped this far
    c.peer_heart(_msg(160.0))
    assert c.reschedules == 1  # the same band again: nothing to do


def test_console_without_the_flag_keeps_its_models():
    c = _console(False)
    c.peer_heart(_msg(160.0))
    assert c.reschedules == 0 and c.cfg.heart_band.hr_max_bpm == 100.0


def test_slave_redesigns_eq8_when_its_monitor_warns_and_keeps_the_response():
    s = SlaveStation(_cfg(True), SD, SD.parameters(), DT, SD.task_position(SLAVE.home_qpos))
    q = np.array(SLAVE.home_qpos)
    master = MasterSample(1, 0.0, S.ENGAGED, np.zeros(3), np.zeros(3), np.zeros(3))
    for i in range(500):
        s.step(i * DT, Reading(i * DT, q, np.zeros(2), np.array([1.0, 0.0])), master)
    e_before = s.imp_state.e.copy()
    # the monitor raises its warning on the next step (its own rules: tests/common/test_band_monitor.py)
    s.band_monitor.step = lambda st, bpm, valid: st._replace(warning=True, worst_bpm=150.0)
    s.step(0.5, Reading(0.5, q, np.zeros(2), np.array([1.0, 0.0])), master)
    assert s.reschedules == 1 and s.cfg.heart_band.hr_max_bpm == 160.0
    w = 10.0 * 2 * math.pi * 160.0 / 60.0  # omega_ns = 10 omega_max
    np.testing.assert_allclose(s.impedance.m, 100.0 / w**2, rtol=1e-12)
    assert abs(s.imp_state.e[0] - e_before[0]) < 1e-3 * abs(e_before[0])  # steady: no jump
