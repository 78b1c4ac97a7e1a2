"""Band scheduling on `ramp` with the lab plant (heart_band.schedule = true; docs/heart.md,
Scheduling): both stations switch to the same designed bands, the console at most 0.3 s after the
slave (the heart_rate message every 250 ms), and the hand feels no step: the true f_sur changes
across each switch (either station's) by no more than its largest two-tick change within 0.5 s around."""

import pytest

from sim.scheduling import run_ramp, switch_steps

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scheduled():
    return run_ramp(True)


def test_both_stations_switch_to_the_same_bands(scheduled):
    result, switches = scheduled
    slave, console = switches["slave"], switches["console"]
    assert len(slave) >= 1 and len(console) == len(slave)
    dt = result.config.dt
    for (ks, bs), (kc, bc) in zip(slave, console, strict=True):
        assert (bs.hr_min_bpm, bs.hr_max_bpm) == (bc.hr_min_bpm, bc.hr_max_bpm)
        assert 0 < (kc - ks) * dt <= 0.3
    assert slave[-1][1].hr_max_bpm >= 150.0  # the last band takes the ramp's 150 bpm in


def test_no_step_in_the_force_the_hand_feels(scheduled):
    result, switches = scheduled
    ticks = [k for name in ("slave", "console") for k, _ in switches[name]]
    for s in switch_steps(result, ticks):
        assert s["step_n"] <= s["max_around_n"], s
