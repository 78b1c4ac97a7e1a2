"""The bounds issue 16 asks of a heart scenario, in one place (tests/sim/test_heart_scenarios.py,
tests/sim/test_trocar_bounds.py)."""


def assert_bounds(m: dict, contact: str, peak: str, attenuation: tuple[str, ...]) -> None:
    """Tracking < 2 mm on both robots, contact loss (key `contact`) <= 0.02, force peak (key
    `peak`) <= 3 N, heartbeat attenuation (each key of `attenuation`) >= 10 dB."""
    assert m["tracking_error_master_max_mm"] < 2.0
    assert m["tracking_error_slave_max_mm"] < 2.0
    assert m[contact] <= 0.02
    assert m[peak] <= 3.0
    for key in attenuation:
        assert m[key] >= 10.0, key
