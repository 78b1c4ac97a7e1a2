"""The real-device drivers (console.drivers) against fake vendor modules: frames and units against
hand-computed values, the master model's kinematics against Pinocchio's, the force limit, the
command watchdog and the stop of the SDK's samples, each bound taken from the configuration."""

import importlib.util
import math

import numpy as np
import pytest

from common.errors import ConfigError, DeviceError
from console.drivers import forcedimension, geomagic
from console.drivers.forcedimension import OMEGA, ForceDimension, watchdog_steps
from console.drivers.geomagic import TOUCH, GeomagicTouch
from console.drivers.handle import HOME, L1, L2, forward, inverse, jacobian
from sim.scenario import master_dynamics


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class FakeHD:
    """pyOpenHaptics.hd as the driver uses it: the transform (mm), buttons, the force (N)."""

    def __init__(self) -> None:
        self.p_mm, self.buttons, self.forces = (0.0, 0.0, 0.0), 0, []

    def get_transform(self):
        m = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
        m[3][:3] = self.p_mm
        return m

    def get_buttons(self):
        return self.buttons

    def set_force(self, f):
        self.forces.append(list(f))


def touch(**kw):
    clock, hd = Clock(), FakeHD()
    return GeomagicTouch(hd, TOUCH.model_copy(update=kw), clock), hd, clock


# ---- the master model ----------------------------------------------------------------------
def test_the_model_kinematics_are_pinocchios_of_the_master_mjcf():
    dyn = master_dynamics()
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform([-0.8, -0.6, -0.6], [0.8, 0.6, 0.6])
        np.testing.assert_allclose(forward(q), dyn.task_position(q), atol=1e-12)
        np.testing.assert_allclose(jacobian(q), dyn.jacobian(q), atol=1e-12)
        q_back, reach = inverse(forward(q))
        assert reach
        np.testing.assert_allclose(q_back, q, atol=1e-9)


# ---- Geomagic Touch: frames and units -------------------------------------------------------
def test_touch_maps_sdk_millimetres_onto_the_model_world_frame():
    dev, hd, clock = touch()
    # a handle 30 deg round the base at the home radius: world (L1 cos 30, L1 sin 30, 0) m;
    # in the SDK's frame (x = world y, y = world z, z = world x) and mm, relative to HOME
    th = math.pi / 6
    hd.p_mm = (1e3 * L1 * math.sin(th), 0.0, 1e3 * (L1 * math.cos(th) - L1))
    dev.servo()
    r = dev.read()
    np.testing.assert_allclose(r.q, [th, 0.0, 0.0], atol=1e-12)
    assert r.presence is None and r.force.tolist() == [0.0, 0.0, 0.0]


def test_touch_velocity_is_the_low_passed_difference_of_the_sdk_positions():
    dev, hd, clock = touch(velocity_cutoff_hz=100.0)
    dev.servo()  # at HOME, t = 0
    clock.t, hd.p_mm = 0.001, (0.0, 0.0, 0.1)  # 0.1 mm along SDK z = world x in 1 ms
    dev.servo()
    a = 1 - math.exp(-2 * math.pi * 100.0 * 0.001)
    v_world = np.array([a * 0.1e-3 / 0.001, 0.0, 0.0])
    r = dev.read()
    # at (almost) home, J = [[0, L2, L2], [L1, 0, 0], [0, L1, 0]]: q3' = vx / L2 - q2'
    np.testing.assert_allclose(jacobian(r.q) @ r.v, v_world, atol=1e-12)
    np.testing.assert_allclose(r.v, [0.0, 0.0, v_world[0] / L2], atol=2e-3 * v_world[0] / L2)


def test_touch_force_command_is_j_inverse_transpose_tau_in_the_sdk_frame():
    dev, hd, clock = touch()
    dev.servo()
    dev.read()  # q = 0
    f_world = (1.0, -0.5, 2.0)  # hand-computed tau = J(0)^T f_world
    dev.write(np.array([L1 * -0.5, L2 * 1.0 + L1 * 2.0, L2 * 1.0]))
    dev.servo()
    np.testing.assert_allclose(hd.forces[-1], [f_world[1], f_world[2], f_world[0]], atol=1e-12)


def test_touch_force_is_limited_in_norm_keeping_its_direction():
    dev, hd, clock = touch(force_max_n=3.3)
    dev.servo()
    dev.read()
    dev.write(jacobian(np.zeros(3)).T @ np.array([4.0, 0.0, 3.0]))  # 5 N
    dev.servo()
    np.testing.assert_allclose(hd.forces[-1], [0.0, 3.3 * 0.6, 3.3 * 0.8], atol=1e-12)
    assert dev.summary()["force_clipped"] == 1


def test_touch_presence_is_the_configured_button():
    dev, hd, clock = touch(presence_button=1)
    hd.buttons = 0b10
    dev.servo()
    assert dev.read().presence is True
    hd.buttons = 0b01
    dev.servo()
    assert dev.read().presence is False


# ---- watchdogs -------------------------------------------------------------------------------
def test_touch_servo_callback_zeroes_a_stale_command_within_the_watchdog_time():
    period = 0.001
    dev, hd, clock = touch(watchdog_s=0.01)
    dev.servo()
    dev.read()
    dev.write(jacobian(np.zeros(3)).T @ np.array([1.0, 0.0, 0.0]))  # at t = 0
    applied = []
    for k in range(1, 30):
        clock.t = k * period
        dev.servo()
        applied.append((clock.t, any(f != 0.0 for f in hd.forces[-1])))
    first_zero = min(t for t, on in applied if not on)
    assert TOUCH.watchdog_s < first_zero <= 0.01 + period + 1e-12
    assert all(on for t, on in applied if t < first_zero)
    assert not any(on for t, on in applied if t >= first_zero)
    assert dev.summary()["watchdog_trips"] == 1


def test_a_reading_after_the_sdk_callback_stopped_raises_and_zeroes_the_command():
    dev, hd, clock = touch(sample_timeout_s=0.02, watchdog_s=0.5)
    dev.servo()
    dev.read()
    dev.write(jacobian(np.zeros(3)).T @ np.array([1.0, 0.0, 0.0]))
    clock.t = 0.02 - 1e-6
    dev.read()  # the last sample is just within the bound
    clock.t = 0.02 + 1e-6
    with pytest.raises(DeviceError, match="stopped sending samples.*bound 20 ms"):
        dev.read()
    dev.servo()  # the callback comes back: the old command is gone
    assert hd.forces[-1] == [0.0, 0.0, 0.0]


def test_a_non_finite_torque_is_refused_with_the_force_zeroed():
    dev, hd, clock = touch()
    dev.servo()
    dev.read()
    dev.write(np.array([0.1, 0.1, 0.1]))
    with pytest.raises(DeviceError, match="refused torque command"):
        dev.write(np.array([0.1, math.nan, 0.1]))
    dev.servo()
    assert hd.forces[-1] == [0.0, 0.0, 0.0]


# ---- Force Dimension -------------------------------------------------------------------------
class FakeDHD:
    """forcedimension_core.dhd as the driver uses it (SI units, -1 on failure)."""

    def __init__(self) -> None:
        self.p, self.v, self.mask, self.fail = [0.0] * 3, [0.0] * 3, 0, False
        self.forces, self.watchdog, self.window = [], None, None
        outer = self

        class Expert:
            @staticmethod
            def setWatchdog(duration, ID=-1):
                outer.watchdog = duration
                return 0

        self.expert = Expert()

    def configLinearVelocity(self, ms, ID=-1):
        self.window = ms
        return 0

    def getPosition(self, out, ID=-1):
        out[:] = self.p
        return -1 if self.fail else 0

    def getLinearVelocity(self, out, ID=-1):
        out[:] = self.v
        return 0

    def getButtonMask(self, ID=-1):
        return self.mask

    def setForce(self, f, ID=-1):
        self.forces.append(list(f))
        return 0

    def errorGetLastStr(self):
        return "communication error between the host and the haptic device"


def omega(**kw):
    clock, dhd = Clock(), FakeDHD()
    return ForceDimension(dhd, OMEGA.model_copy(update=kw), clock), dhd, clock


def test_omega_maps_sdk_metres_and_its_velocity_estimate_onto_the_model():
    dev, dhd, clock = omega()
    dhd.p, dhd.v = [0.0, 0.0, 0.0], [0.1, 0.2, 0.3]  # at HOME; SDK frame = world frame
    r = dev.read()
    np.testing.assert_allclose(r.q, [0.0, 0.0, 0.0], atol=1e-12)
    q2d = 0.3 / L1
    np.testing.assert_allclose(r.v, [0.2 / L1, q2d, 0.1 / L2 - q2d], atol=1e-12)
    assert dhd.window == 5
    np.testing.assert_allclose(dev.home, HOME)


def test_omega_firmware_watchdog_is_the_configured_time_in_125_us_steps():
    for watchdog_s, steps in ((0.01, 80), (0.001, 8), (0.05, 255)):
        dev, dhd, _ = omega(watchdog_s=watchdog_s)
        assert dhd.watchdog == steps == watchdog_steps(watchdog_s)
        assert dev.firmware_watchdog_s <= watchdog_s
    assert watchdog_steps(0.0101) * 125e-6 > 0.0101 - 125e-6


def test_omega_read_zeroes_a_stale_command_after_the_watchdog_time():
    dev, dhd, clock = omega(watchdog_s=0.01)
    dev.read()
    dev.write(jacobian(np.zeros(3)).T @ np.array([0.0, 2.0, 0.0]))
    np.testing.assert_allclose(dhd.forces[-1], [0.0, 2.0, 0.0], atol=1e-12)
    clock.t = 0.01 - 1e-6
    dev.read()
    assert dhd.forces[-1] != [0.0, 0.0, 0.0]
    clock.t = 0.01 + 1e-6
    dev.read()
    assert dhd.forces[-1] == [0.0, 0.0, 0.0]


def test_omega_failing_sdk_call_raises_naming_it_and_zeroes_the_force():
    dev, dhd, clock = omega()
    dev.read()
    dhd.fail = True
    with pytest.raises(DeviceError, match="dhdGetPosition failed: communication error"):
        dev.read()
    assert dhd.forces[-1] == [0.0, 0.0, 0.0]


# ---- the factories without the extras --------------------------------------------------------
@pytest.mark.parametrize(
    "module, package",
    [(geomagic, "pyOpenHaptics"), (forcedimension, "forcedimension_core")],
)
def test_a_missing_extra_is_named_in_one_line(module, package):
    if importlib.util.find_spec(package) is not None:
        pytest.skip(f"{package} is installed here")
    with pytest.raises(ConfigError) as e:
        module.make_device("console", None)
    text = str(e.value)
    assert f"[{module.EXTRA}]" in text and "\n" not in text


def test_a_driver_is_a_console_device():
    with pytest.raises(ConfigError, match="master \\(console\\) device"):
        geomagic.make_device("slave", None)
