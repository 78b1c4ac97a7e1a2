"""Trocar friction compensation (issue 16 part 4, Sec. 6.5.2) on the lab plant: the `trocar`
scenario without a trocar, with it uncompensated and compensated (sim.trocar_metrics.run_cases,
the runs of scripts/trocar_compare.py; figures in docs/heart.md). Bounds from the plant's true
forces: the wrist sensor's f_env holds the friction."""

import pytest

from sim.trocar_metrics import run_cases
from tests.sim.bounds import assert_bounds

pytestmark = pytest.mark.slow
NONE, RAW, COMP = "no trocar", "trocar, uncompensated", "trocar, compensated"


@pytest.fixture(scope="module")
def reports():
    return {name: rep for name, (rep, _) in run_cases(seed=0).items()}


def test_friction_identified_within_15_percent_of_the_plant(reports):
    for name, err in reports[COMP]["identified_rel_error"].items():
        assert err <= 0.15, name


def test_compensation_removes_at_least_70_percent_of_the_force_error(reports):
    """The force in Eqs. (8), (9) against the true tissue force, and the force the surgeon feels
    against Eq. (9) driven by the true tissue force (hold window): each error at most 30 % of the
    uncompensated one."""
    raw, comp = reports[RAW], reports[COMP]
    assert comp["model_force_error_n"] <= 0.3 * raw["model_force_error_n"]
    assert comp["felt_error_eq9_n"] <= 0.3 * raw["felt_error_eq9_n"]


def test_compensated_run_keeps_the_bounds_and_the_attenuation(reports):
    """Tracking < 2 mm, contact loss <= 0.02, tissue force <= 3 N, attenuation >= 10 dB; no
    chatter at the reversals: attenuation within 2 dB of the run without a trocar."""
    comp = reports[COMP]
    assert_bounds(comp, "contact_loss_true", "f_env_peak_true_n", ("hf_attenuation_true_db",))
    assert abs(comp["hf_attenuation_true_db"] - reports[NONE]["hf_attenuation_true_db"]) <= 2.0


def test_uncompensated_friction_in_eq8_loses_contact(reports):
    """Sec. 6.5.2's case without compensation: Eq. (8) yields to the friction as to a tissue
    force, the tool sticks in the port while the heart beats and leaves the tissue."""
    assert reports[RAW]["contact_loss_true"] > 0.1
    assert reports[NONE]["contact_loss_true"] <= 0.02
