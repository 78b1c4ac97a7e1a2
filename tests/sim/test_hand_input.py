"""Hands moved by a person (sim.hand_input) and the 3-D mouse device (sim.spacemouse), against a
fake pyspacemouse: intents and forces against hand-computed values, the axis mapping, the errors."""

import importlib.util
import math
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from common.errors import ConfigError, DeviceError
from sim import spacemouse
from sim.hand_input import MouseHand, PerturbationHand
from sim.scenario import load_config

K, C, DT = 135.0, 6.5, 0.001
HOME = np.array([0.215, 0.0, 0.0])


def test_rate_mode_moves_the_intent_at_the_deflection_times_the_speed():
    hand = MouseHand(lambda: np.array([0.5, 0.0, -1.0]), HOME, DT, "rate", K, C, speed_m_s=0.05)
    for _ in range(100):
        f = hand.step(0.0, HOME, np.zeros(3), np.zeros(3))
    moved = np.array([0.5, 0.0, -1.0]) * 0.05 * DT * 100  # 2.5 mm along x, -5 mm along z
    np.testing.assert_allclose(hand.intent, HOME + moved, atol=1e-15)
    # the hand at home, at rest: k_h (intent - home) + c_h v_intent
    np.testing.assert_allclose(f, K * moved + C * np.array([0.5, 0.0, -1.0]) * 0.05, atol=1e-12)


def test_position_mode_puts_the_intent_at_the_deflection_times_the_reach_within_it():
    hand = MouseHand(lambda: np.array([0.5, 1.7, 0.02]), HOME, DT, "position", K, C, reach_m=0.06)
    f = hand.step(0.0, HOME + [0.0, 0.01, 0.0], np.array([0.1, 0.0, 0.0]), np.zeros(3))
    # y clipped to full scale, z inside the dead-band (0.05)
    np.testing.assert_allclose(hand.intent, HOME + [0.03, 0.06, 0.0], atol=1e-15)
    v_intent = np.array([0.03, 0.06, 0.0]) / DT
    np.testing.assert_allclose(
        f, K * np.array([0.03, 0.05, 0.0]) + C * (v_intent - [0.1, 0.0, 0.0]), atol=1e-9
    )


class _State(SimpleNamespace):
    pass


class FakeMouse:
    def __init__(self, xyz=(0.0, 0.0, 0.0)) -> None:
        self.xyz = xyz

    def read(self):
        return _State(x=self.xyz[0], y=self.xyz[1], z=self.xyz[2])


class FakePyspacemouse:
    AxisConvention = SimpleNamespace(HID_Z_UP="hid-z-up")

    def __init__(self, mouse=None) -> None:
        self.mouse, self.convention = mouse, None

    def open(self, axis_convention=None):
        self.convention = axis_convention
        if self.mouse is None:
            raise RuntimeError("No connected or supported devices found.")
        return self.mouse


def test_the_reader_maps_the_mouse_axes_onto_the_world_frame():
    reader = spacemouse.MouseReader(FakeMouse((0.2, 0.4, -0.6)))
    reader.poll()
    # mouse x right, y away from the operator, z up -> world x toward the operator, y, z
    np.testing.assert_allclose(reader.axes(), [-0.4, 0.2, -0.6])


def test_no_mouse_connected_is_one_line():
    with pytest.raises(DeviceError) as e:
        spacemouse.open_mouse(FakePyspacemouse(None))
    assert "no 3-D mouse found" in str(e.value) and "\n" not in str(e.value)


def test_a_missing_extra_is_named_in_one_line():
    if importlib.util.find_spec("pyspacemouse") is not None:
        pytest.skip("pyspacemouse is installed here")
    with pytest.raises(ConfigError) as e:
        spacemouse.open_mouse()
    assert "[devices]" in str(e.value) and "\n" not in str(e.value)


def test_the_mouse_pushed_away_moves_the_simulated_handle_toward_the_operator():
    fake = FakePyspacemouse(FakeMouse((0.0, -1.0, 0.0)))  # pulled toward the operator
    dev = spacemouse.make_device("console", load_config("table1", []), "rate", fake)
    dev.mouse.close()
    dev.mouse.poll()
    assert fake.convention == "hid-z-up"
    x0 = dev.plant.handle()[0].copy()
    for _ in range(500):  # 0.5 s with no motor torque: the hand carries the arm
        r = dev.read()
        dev.write(np.zeros(3))
    assert r.presence is True
    moved = dev.plant.handle()[0] - x0
    # the intent moved 25 mm along +x (0.05 m/s for 0.5 s); the arm follows, lagging
    assert 0.005 < moved[0] < 0.025 and abs(moved[1]) < 0.2 * moved[0]


def test_the_perturbation_hand_is_mujocos_perturbation_spring_with_the_hands_mass():
    xml = """<mujoco><worldbody><body name="hand" pos="0 0 0.2">
      <joint type="slide" axis="1 0 0"/><joint type="slide" axis="0 1 0"/>
      <joint type="slide" axis="0 0 1"/><geom size="0.02" mass="0.55"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qvel[:] = [0.1, -0.05, 0.02]
    mujoco.mj_forward(m, d)
    pert = mujoco.MjvPerturb()
    pert.select, pert.active = 1, int(mujoco.mjtPertBit.mjPERT_TRANSLATE)
    pert.localmass = 0.55
    delta = np.array([0.01, 0.0, -0.02])
    pert.refselpos[:] = d.xpos[1] + delta
    mujoco.mjv_applyPerturbForce(m, d, pert)
    hand = PerturbationHand(lambda: delta, m.vis.map.stiffness, 0.55)
    f = hand.step(0.0, d.xpos[1], d.qvel[:3], np.zeros(3))
    np.testing.assert_allclose(f, d.xfrc_applied[1, :3], atol=1e-12)
    assert math.isclose(m.vis.map.stiffness, 100.0)


def test_the_perturbation_hand_is_absent_and_idle_while_nothing_is_held():
    dev = SimpleNamespace(hand_present=True)
    held = [None]
    hand = PerturbationHand(lambda: held[0], 100.0, 0.55)
    hand.bind(dev)
    assert dev.hand_present is False
    assert hand.step(0.0, HOME, np.ones(3), np.zeros(3)).tolist() == [0.0, 0.0, 0.0]
    held[0] = np.array([0.01, 0.0, 0.0])
    hand.step(0.0, HOME, np.zeros(3), np.zeros(3))
    assert dev.hand_present is True
