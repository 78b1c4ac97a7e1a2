"""The paper's bounds on the lab plant beyond seed 0 and beyond its nominal figures (issue 12).

tests/sim/test_experiments.py checks the five scenarios on the default (lab) plant, seed 0. Here:
table2, the harder of the two (150 bpm, Table 2's 11 g slave reference), on two other seeds; and
table1 and table2 on the margin variant, where the driver's velocity filters have half their
cut-off (100 Hz), the force sensors twice their noise (6 mN) and the torque lands two control
periods late instead of one: the gains of docs/gains.md must hold there too, or the design would
sit on a knife edge. The bounds are Sec. 6.1/6.4's, as in test_experiments.py, plus the heartbeat
attenuation from the plant's true forces (not only from what the sensors read).
"""

import pytest

from sim.lockstep import run
from sim.scenario import load_config

MARGIN = [
    "plant.master.velocity_cutoff_hz=100",
    "plant.slave.velocity_cutoff_hz=100",
    "plant.master.force_sensor.noise_std_n=0.006",
    "plant.slave.force_sensor.noise_std_n=0.006",
    "plant.actuation_delay_ticks=2",
]
CASES = {
    "table2-seed1": ("table2", ["seed=1"]),
    "table2-seed2": ("table2", ["seed=2"]),
    "table1-margin": ("table1", MARGIN),
    "table2-margin": ("table2", MARGIN),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_the_bounds_of_the_paper_hold_on_the_lab_plant(case):
    name, overrides = CASES[case]
    cfg = load_config(name, overrides)
    assert cfg.plant.profile == "lab"
    m = run(cfg).metrics()
    print(f"{case}: " + ", ".join(f"{k} {m[k]}" for k in (
        "tracking_error_master_max_mm", "tracking_error_slave_max_mm", "hf_attenuation_db",
        "hf_attenuation_true_db", "contact_loss_fraction", "f_env_peak_n")))  # fmt: skip
    assert m["tracking_error_master_max_mm"] < 2.0
    assert m["tracking_error_slave_max_mm"] < 2.0
    assert m["hf_attenuation_db"] >= 10.0
    assert m["hf_attenuation_true_db"] >= 10.0
    assert m["contact_loss_fraction"] <= 0.02
    assert m["f_env_peak_n"] <= 3.0
