"""Trocar friction compensation (issue 16 part 4, Sec. 6.5.2) on the lab plant: the `trocar`
scenario without a trocar, with it uncompensated and compensated (sim.trocar_metrics.run_cases,
the runs of scripts/trocar_compare.py; figures in docs/trocar.md), on seeds 0, 1 and 2. Bounds
from the plant's true forces: the wrist sensor's f_env holds the friction.

Kept short: the scenario's 20 s hold cut to 8 s (17.8-25.8 s, about nine beats), the run to 27 s;
identification (free motion, to the first contact at ~12 s) is the scenario's own."""

import pytest

from sim.trocar_metrics import run_cases
from tests.sim.bounds import assert_bounds

pytestmark = pytest.mark.slow
NONE, RAW, COMP = "no trocar", "trocar, uncompensated", "trocar, compensated"
SHORT = ("surgeon.hold_s=8", "duration_s=27")


@pytest.fixture(scope="module", params=[0, 1, 2], ids=lambda s: f"seed{s}")
def reports(request):
    return {name: rep for name, (rep, _) in run_cases(request.param, SHORT).items()}


def test_friction_identified_within_15_percent_of_the_plant(reports):
    for name, err in reports[COMP]["identified_rel_error"].items():
        assert err <= 0.15, name


def test_compensation_removes_at_least_70_percent_of_the_force_error(reports):
    """The force the surgeon feels against k_f times the true tissue force (hold window): its
    error against Eq. (9) driven by the true tissue force, and the raw f_sur - k_f f_tissue's
    excess over the run without a trocar (the raw error holds Eq. (9)'s own spring k_m x_imp_m);
    and the force in Eqs. (8), (9) against the true tissue force. Each at most 30 % of the
    uncompensated one."""
    none, raw, comp = reports[NONE], reports[RAW], reports[COMP]
    assert comp["felt_error_eq9_n"] <= 0.3 * raw["felt_error_eq9_n"]
    excess = comp["felt_error_n"] - none["felt_error_n"]
    assert excess <= 0.3 * (raw["felt_error_n"] - none["felt_error_n"])
    assert comp["model_force_error_n"] <= 0.3 * raw["model_force_error_n"]


def test_compensated_run_keeps_the_bounds_and_does_not_chatter(reports):
    """Tracking < 2 mm, contact loss <= 0.02, tissue force <= 3 N, attenuation >= 10 dB; no
    chatter at the reversals: attenuation within 2 dB of the run without a trocar, and the slave's
    sensed axial velocity above 80 Hz (the chatter was ~150 Hz, 9.8 mm/s RMS on seed 1 with an
    observer without sigma1) at most 3 mm/s RMS over the hold."""
    comp = reports[COMP]
    assert_bounds(comp, "contact_loss_true", "f_env_peak_true_n", ("hf_attenuation_true_db",))
    assert abs(comp["hf_attenuation_true_db"] - reports[NONE]["hf_attenuation_true_db"]) <= 2.0
    assert comp["slave_velocity_hf_rms_mm_s"] <= 3.0


def test_uncompensated_friction_in_eq8_loses_contact(reports):
    """Sec. 6.5.2's case without compensation: Eq. (8) yields to the friction as to a tissue
    force, the tool sticks in the port while the heart beats and leaves the tissue."""
    assert reports[RAW]["contact_loss_true"] > 0.1
    assert reports[NONE]["contact_loss_true"] <= 0.02
