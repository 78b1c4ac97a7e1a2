"""The patients' rhythms (issue 16: hrv, pvc, af, ramp; docs/heart.md) with BRAIC on the lab
plant, table1's tuning: the bounds the issue asks of every new heart scenario, asserted (the
table in docs/heart.md gives the measured figures)."""

import pytest

from sim.lockstep import run
from sim.scenario import load_config
from tests.sim.bounds import assert_bounds

pytestmark = pytest.mark.slow
SCENARIOS = ("hrv", "pvc", "af", "ramp")


@pytest.fixture(scope="module")
def metrics():
    return {name: run(load_config(name)).metrics(realtime_factor=0.0) for name in SCENARIOS}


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
