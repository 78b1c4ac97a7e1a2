"""The patients' rhythms (issue 16: hrv, pvc, af, ramp; docs/heart.md) with BRAIC on the lab
plant, table1's tuning: the bounds the issue asks of every new heart scenario, asserted (the
table in docs/heart.md gives the measured figures); and, on the same runs, the slave's heart-rate
estimate and band warning against the simulator's own rate (truth column heart_rate_bpm)."""

import numpy as np
import pytest

from sim.lockstep import TRUTH_FIELDS, run
from sim.scenario import load_config
from slave_station.station import LAYOUT as SL
from tests.sim.bounds import assert_bounds

pytestmark = pytest.mark.slow
SCENARIOS = ("hrv", "pvc", "af", "ramp")


@pytest.fixture(scope="module")
def runs():
    return {name: run(load_config(name)) for name in SCENARIOS}


@pytest.fixture(scope="module")
def metrics(runs):
    return {name: r.metrics(realtime_factor=0.0) for name, r in runs.items()}


@pytest.mark.parametrize("name", SCENARIOS)
def test_bounds_hold_on_every_heart_scenario(metrics, name):
    """Tracking < 2 mm (both robots), contact loss in the hold <= 0.02, f_env peak <= 3 N,
    heartbeat attenuation at the hand >= 10 dB from the sensed and from the true forces."""
    assert_bounds(
        metrics[name],
        "contact_loss_fraction",
        "f_env_peak_n",
        ("hf_attenuation_db", "hf_attenuation_true_db"),
    )


def test_ramp_estimate_within_3_bpm(metrics):
    """60 -> 150 bpm: RMS error against the instantaneous rate from 10 s after first contact."""
    m = metrics["ramp"]
    assert m["heart_rate_est_error_bpm"] <= 3.0
    assert m["heart_rate_est_converge_s"] is not None


def test_ramp_warns_within_10_s_of_leaving_the_band(runs):
    """The closed loop's band warning (table1's band, 60-100 bpm) rises within 10 s of the
    simulator's rate passing 100 bpm, not before."""
    r = runs["ramp"]
    t = SL.get(r.slave, "t")[:, 0]
    truth = r.truth[:, TRUTH_FIELDS.index("heart_rate_bpm")]
    band = r.config.heart_band
    warn = SL.get(r.slave, "hr_band_warning")[:, 0] > 0.5
    t_leave = t[np.flatnonzero(truth > band.hr_max_bpm)[0]]
    t_warn = t[np.flatnonzero(warn)[0]]
    print(f"\nramp: left the band at {t_leave:.2f} s, warned at {t_warn:.2f} s")
    assert t_leave < t_warn <= t_leave + 10.0


@pytest.mark.parametrize("name", ["hrv", "pvc", "af"])
def test_no_band_warning_while_the_mean_rate_is_in_the_band(runs, name):
    """PVCs, AF (mean 80 bpm) and HRV around 70 bpm stay in table1's band: no warning."""
    assert not (SL.get(runs[name].slave, "hr_band_warning")[:, 0] > 0.5).any()
