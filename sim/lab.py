"""The lab plant profile: what a real PHANToM / slave arm and their drivers add to the ideal plant.

``plant.profile = "ideal"`` is the plant of sim.plant as it was (exact joint velocities, torque
acting at once, physics at the control rate, welded hand). ``plant.profile = "lab"``, the
default, adds, each element configurable and documented with its source in docs/plant.md:

- encoders: joint angles quantised to a resolution (``Quantiser``);
- velocity estimated in the driver from the quantised angles: backward difference through a
  first-order low-pass (``VelocityEstimator``); the controllers never see MuJoCo's qvel;
- force sensor: bias, white noise, ADC quantisation and a driver-side first-order low-pass
  (``ForceSensor``);
- compute/actuation delay of whole control periods with zero-order hold (``TorqueDelay``);
- physics substeps (the plant integrates at ``substeps / dt``);
- reflected motor inertia (joint armature), Stribeck joint friction (``stribeck``), model error
  beyond one scale per body (link lengths, centres of mass, inertia shape: ``perturb_spec``);
- the surgeon's hand coupled to the stylus by a spring-damper grip (sim.lab_plant).

The pieces here are small and pure enough to test against closed forms; sim.lab_plant assembles
them into devices behind common.devices.Device.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Literal

import mujoco
import numpy as np
from pydantic import Field

from common import jit
from common.config import Frozen, NonNegFloat, PositiveFloat

# ---------------------------------------------------------------------------------------------
# Configuration (frozen, unknown keys rejected; SI units)
# ---------------------------------------------------------------------------------------------
PerJoint = tuple[PositiveFloat, ...]


class StribeckConfig(Frozen):
    """Joint friction tau_f = [F_c + (F_s - F_c) exp(-(|v|/v_s)^delta)] sgn(v) + b v (per joint).

    sgn is smoothed as tanh(v / v_eps) so the explicit force stays bounded in slope.
    """

    coulomb: NonNegFloat = Field(description="F_c, kinetic (Coulomb) level [N m]")
    static: NonNegFloat = Field(description="F_s, break-away level [N m]")
    stribeck_velocity: PositiveFloat = Field(default=0.05, description="v_s [rad/s]")
    exponent: PositiveFloat = Field(default=2.0, description="delta (Gaussian Stribeck: 2) [-]")
    viscous: NonNegFloat = Field(description="b [N m s/rad]")
    v_eps: PositiveFloat = Field(default=1e-3, description="sgn smoothing [rad/s]")


class ForceSensorConfig(Frozen):
    """A force/torque sensor of a named class and the driver's filter on its force channels."""

    name: str = Field(default="ATI Nano17 SI-25-0.25", description="sensor class (documentation)")
    noise_std_n: NonNegFloat = Field(default=0.003, description="white noise per axis [N]")
    bias_n: NonNegFloat = Field(
        default=0.02, description="residual bias after taring, drawn U(-b, b) per axis [N]"
    )
    resolution_n: NonNegFloat = Field(default=1.0 / 320.0, description="ADC step [N]; 0 = none")
    cutoff_hz: PositiveFloat = Field(default=200.0, description="driver low-pass cut-off [Hz]")


class ModelErrorConfig(Frozen):
    """How the plant's body differs from the nominal model the controllers use (beyond the
    per-body scale of ``Plant.param_error``, which stays on the controllers' side)."""

    link_length_m: NonNegFloat = Field(
        default=0.001, le=0.01, description="each link length off by +/- this (random sign) [m]"
    )
    com_shift_m: NonNegFloat = Field(
        default=0.003, le=0.05, description="each body's centre of mass moved this far [m]"
    )
    inertia_shape: NonNegFloat = Field(
        default=0.2, lt=1.0, description="second moments scaled by U(1-r, 1+r) per axis [-]"
    )


class LabDevice(Frozen):
    """One robot's lab-plant elements."""

    encoder_step_rad: PerJoint = Field(description="joint encoder resolution per joint [rad]")
    velocity_cutoff_hz: PositiveFloat = Field(
        default=200.0, description="driver's velocity low-pass cut-off [Hz]"
    )
    armature: tuple[NonNegFloat, ...] = Field(
        description="reflected motor/capstan inertia per joint [kg m^2]"
    )
    friction: StribeckConfig
    force_sensor: ForceSensorConfig = ForceSensorConfig()
    model_error: ModelErrorConfig = ModelErrorConfig()


# Master: 0.03 mm at the tip (PHANToM Premium 1.5 nominal resolution, vendor sheet) over the
# distance the tip moves per radian of each joint at home (upper arm horizontal, forearm
# vertical): yaw l1 = 0.215 m (the horizontal reach), shoulder hypot(l1, l2) = 0.274 m, elbow
# l2 = 0.170 m.
MASTER_TIP_RESOLUTION_M = 0.03e-3
MASTER_LEVERS_M = (0.215, math.hypot(0.215, 0.170), 0.170)
# Reflected rotor inertia: a Maxon RE 25-class rotor, 10.8 g cm^2 = 1.08e-6 kg m^2 (from memory,
# unverified), through the capstan ratios 13.3 / 11.2 / 11.2 (FACTS: Cavusoglu et al. 2002),
# plus the capstan drum on the motor shaft (ASSUMPTION: as much again as the rotor).
MASTER_ROTOR_KGM2 = 1.08e-6
MASTER_RATIOS = (13.3, 11.2, 11.2)
# Slave: ASSUMPTION, Quanser SRV02-class drive: motor rotor 3.9e-7 kg m^2 through a 70:1 gear
# (from memory of the SRV02 manual, unverified); a 1024-line encoder in quadrature (4096
# counts/rev) on the motor shaft, i.e. 4096 * 70 counts per joint revolution.
SLAVE_ROTOR_KGM2 = 3.9e-7
SLAVE_RATIO = 70.0
SLAVE_COUNTS_PER_REV = 4096 * 70

MASTER_LAB = LabDevice(
    encoder_step_rad=tuple(MASTER_TIP_RESOLUTION_M / lever for lever in MASTER_LEVERS_M),
    armature=tuple(2.0 * MASTER_ROTOR_KGM2 * r * r for r in MASTER_RATIOS),
    # ASSUMPTION: PHANToM joint friction of the order of its backdrive friction (~0.04 N at the
    # tip, from memory) times a 0.2 m lever. v_eps: the smoothed sign's slope F_s / v_eps is an
    # explicit damper; h F_s / v_eps < I_min (6.5e-4 kg m^2, the elbow) keeps it stable at 4 kHz.
    friction=StribeckConfig(coulomb=0.004, static=0.008, viscous=0.002, v_eps=0.005),
)
SLAVE_LAB = LabDevice(
    encoder_step_rad=(2 * math.pi / SLAVE_COUNTS_PER_REV,) * 2,
    armature=(SLAVE_ROTOR_KGM2 * SLAVE_RATIO**2,) * 2,
    # ASSUMPTION: the ideal plant's levels (Coulomb 0.02, viscous 0.03) with a break-away
    # level twice the Coulomb one.
    friction=StribeckConfig(coulomb=0.02, static=0.04, viscous=0.03),
)


class GripConfig(Frozen):
    """The surgeon's fingers on the stylus: a spring-damper between hand and handle (ASSUMPTION:
    fingertip-pad stiffness of order 1 kN/m; damping for a damping ratio ~0.3 on the handle)."""

    stiffness: PositiveFloat = Field(default=1000.0, le=1e5, description="[N/m]")
    damping: NonNegFloat = Field(default=5.0, le=1e3, description="[N s/m]")


class PlantProfile(Frozen):
    """Which plant the simulation runs: ``lab`` (this module, the default) or ``ideal`` (sim.plant
    as before, kept for comparison and the closed-form tests).

    The lab fields are ignored on the ideal profile.
    """

    profile: Literal["ideal", "lab"] = "lab"
    substeps: int = Field(default=4, ge=1, le=100, description="physics steps per control period")
    actuation_delay_ticks: int = Field(
        default=1, ge=0, le=100, description="torque of tick i acts over tick i + this"
    )
    grip: GripConfig = GripConfig()
    master: LabDevice = MASTER_LAB
    slave: LabDevice = SLAVE_LAB


# ---------------------------------------------------------------------------------------------
# Driver-side signal chain
# ---------------------------------------------------------------------------------------------
def quantise(x: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Mid-tread quantiser: step * round(x / step) (a step of 0 passes x through)."""
    step = np.asarray(step, dtype=float)
    safe = np.where(step > 0, step, 1.0)
    return np.where(step > 0, safe * np.round(np.asarray(x) / safe), x)


def quantise_compiled(x: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``quantise`` compiled (common.jit) for float (n,) arrays x and step."""
    out = np.empty(x.shape[0])
    _quantise_kernel(x, step, out)
    return out


def lowpass_coefficient(cutoff_hz: float, dt: float) -> float:
    """a of y[k] = a y[k-1] + (1 - a) x[k]: the step-invariant first-order low-pass, a = e^(-w dt)."""
    return math.exp(-2.0 * math.pi * cutoff_hz * dt)


def velocity_lag_s(cutoff_hz: float, dt: float) -> float:
    """Low-frequency delay of ``VelocityEstimator``: dt/2 (backward difference) + a dt / (1 - a)
    (the low-pass's group delay at DC)."""
    a = lowpass_coefficient(cutoff_hz, dt)
    return 0.5 * dt + a * dt / (1.0 - a)


class VelocityEstimator:
    """v[k] = a v[k-1] + (1 - a) (q[k] - q[k-1]) / dt, i.e. H(z) = (1-a)(1 - z^-1) / (dt (1 - a z^-1)).

    Starts at rest at the first angle it is given.
    """

    def __init__(self, cutoff_hz: float, dt: float, q0: np.ndarray) -> None:
        self.a, self.dt = lowpass_coefficient(cutoff_hz, dt), dt
        self.q_prev = np.array(q0, dtype=float)
        self.v = np.zeros_like(self.q_prev)
        self.compiled = jit.enabled()  # BHT_KERNELS (common.jit)
        if self.compiled:  # load (or compile) the kernel now, not on the first period
            _velocity_kernel(self.q_prev, self.q_prev.copy(), self.v.copy(), self.a, dt)

    def update(self, q: np.ndarray) -> np.ndarray:
        if self.compiled:  # the same update in place, compiled
            _velocity_kernel(q, self.q_prev, self.v, self.a, self.dt)
            return self.v.copy()
        diff = (q - self.q_prev) / self.dt
        self.v = self.a * self.v + (1.0 - self.a) * diff
        self.q_prev = np.array(q, dtype=float)
        return self.v.copy()


class ForceSensor:
    """f = LPF(quantise(f_true + bias + noise)); bias drawn once from U(-b, b) per axis."""

    def __init__(self, cfg: ForceSensorConfig, k: int, dt: float, rng: np.random.Generator):
        self.cfg, self.rng, self.k = cfg, rng, k
        self.bias = rng.uniform(-cfg.bias_n, cfg.bias_n, k)
        self.a = lowpass_coefficient(cfg.cutoff_hz, dt)
        self.y: np.ndarray | None = None
        self._step = np.full(k, cfg.resolution_n)
        self.compiled = jit.enabled()  # BHT_KERNELS (common.jit)
        if self.compiled:  # load (or compile) the kernel now, not on the first period
            z = np.zeros(k)
            _sensor_kernel(z, z, z.copy(), 0.0, self._step, z.copy(), self.a, True)

    def raw(self, f_true: np.ndarray) -> np.ndarray:
        """The ADC sample before the driver's filter."""
        noisy = f_true + self.bias + self.rng.standard_normal(self.k) * self.cfg.noise_std_n
        return quantise(noisy, np.full(self.k, self.cfg.resolution_n))

    def update(self, f_true: np.ndarray) -> np.ndarray:
        if self.compiled:  # the same chain compiled; the noise drawn here, in the same order
            noise = self.rng.standard_normal(self.k)
            first = self.y is None
            if self.y is None:
                self.y = np.empty(self.k)
            _sensor_kernel(f_true, self.bias, noise, self.cfg.noise_std_n, self._step, self.y,
                           self.a, first)  # fmt: skip
            return self.y.copy()
        x = self.raw(f_true)
        self.y = x if self.y is None else self.a * self.y + (1.0 - self.a) * x
        return self.y.copy()


class TorqueDelay:
    """A delay line of whole control periods: push(tau_i) returns tau_{i - ticks} (zeros first).

    The plant holds the returned torque over the whole next period (zero-order hold).
    """

    def __init__(self, ticks: int, n: int) -> None:
        self.ticks = ticks
        self._line: deque[np.ndarray] = deque(np.zeros(n) for _ in range(ticks))

    def push(self, tau: np.ndarray) -> np.ndarray:
        if self.ticks == 0:
            return np.asarray(tau, dtype=float)
        self._line.append(np.array(tau, dtype=float))
        return self._line.popleft()


def stribeck(v: float, f: StribeckConfig) -> float:
    """Friction torque [N m] opposing joint velocity v [rad/s] (it is subtracted from the drive)."""
    level = f.coulomb + (f.static - f.coulomb) * math.exp(
        -((abs(v) / f.stribeck_velocity) ** f.exponent)
    )
    return level * math.tanh(v / f.v_eps) + f.viscous * v


# ---------------------------------------------------------------------------------------------
# Model error and reflected inertia on the plant's MJCF (the controllers keep the nominal file)
# ---------------------------------------------------------------------------------------------
def _random_unit(rng: np.random.Generator) -> np.ndarray:
    u = rng.standard_normal(3)
    return u / np.linalg.norm(u)


def reshape_inertia(diag: np.ndarray, factors: np.ndarray) -> np.ndarray:
    """Principal inertias after scaling the body's second moments of mass S_i = sum_j I_j / 2 - I_i
    by ``factors``: I_i = sum_{j != i} S_j stays physically valid (triangle inequality) for any
    positive factors."""
    s = 0.5 * diag.sum() - diag
    s = np.maximum(s, 0.0) * factors
    return s.sum() - s


def perturb_spec(
    spec: mujoco.MjSpec,
    cfg: ModelErrorConfig,
    rng: np.random.Generator,
    links: tuple[str, ...],
    bodies: tuple[str, ...],
) -> dict[str, object]:
    """Edit ``spec`` in place: each body in ``links`` moves along its offset from its parent by
    +/- link_length_m (so that parent's link is longer or shorter); each body in ``bodies`` gets
    its centre of mass moved by com_shift_m in a random direction and its inertia reshaped.
    Returns what was drawn (for tests and docs)."""
    drawn: dict[str, object] = {}
    for name in links:
        body = spec.body(name)
        pos = np.array(body.pos, dtype=float)
        delta = cfg.link_length_m * (1.0 if rng.uniform() < 0.5 else -1.0)
        body.pos = pos + delta * pos / np.linalg.norm(pos)
        drawn[f"{name}.link_delta_m"] = delta
    for name in bodies:
        body = spec.body(name)
        shift = cfg.com_shift_m * _random_unit(rng)
        body.ipos = np.array(body.ipos, dtype=float) + shift
        factors = rng.uniform(1.0 - cfg.inertia_shape, 1.0 + cfg.inertia_shape, 3)
        body.inertia = reshape_inertia(np.array(body.inertia, dtype=float), factors)
        drawn[f"{name}.com_shift_m"] = shift
    return drawn


def set_armature(spec: mujoco.MjSpec, joints: tuple[str, ...], armature: tuple[float, ...]) -> None:
    """Reflected rotor inertia on each joint [kg m^2] (MuJoCo adds it to M's diagonal)."""
    if len(armature) != len(joints):
        raise ValueError(f"armature has {len(armature)} values; expected {len(joints)}")
    for j, a in zip(joints, armature, strict=True):
        spec.joint(j).armature = a


# ---------------------------------------------------------------------------------------------
# Compiled kernels (common.jit); the references are quantise, VelocityEstimator.update,
# ForceSensor.update and stribeck above
# ---------------------------------------------------------------------------------------------
@jit.kernel
def _quantise_kernel(x, step, out):  # type: ignore[no-untyped-def]
    """``quantise`` on (n,) arrays into out (round half to even, as np.round)."""
    for i in range(x.shape[0]):
        out[i] = step[i] * np.round(x[i] / step[i]) if step[i] > 0 else x[i]


@jit.kernel
def _velocity_kernel(q, q_prev, v, a, dt):  # type: ignore[no-untyped-def]
    """``VelocityEstimator.update`` in place: v (n,) becomes the new estimate, q_prev q."""
    for i in range(q.shape[0]):
        diff = (q[i] - q_prev[i]) / dt
        v[i] = a * v[i] + (1.0 - a) * diff
        q_prev[i] = q[i]


@jit.kernel
def _sensor_kernel(f_true, bias, noise, std, step, y, a, first):  # type: ignore[no-untyped-def]
    """``ForceSensor.update`` given the drawn standard-normal noise (k,), in place: noise
    becomes the ADC sample, y the filtered force (the sample itself when first)."""
    for i in range(f_true.shape[0]):
        noise[i] = f_true[i] + bias[i] + noise[i] * std
    _quantise_kernel(noise, step, noise)
    for i in range(f_true.shape[0]):
        y[i] = noise[i] if first else a * y[i] + (1.0 - a) * noise[i]


@jit.kernel
def stribeck_joints_kernel(  # type: ignore[no-untyped-def]
    qvel, phases, wt, amp, coulomb, static, v_s, exponent, viscous, v_eps, out
):
    """out[i] = -stribeck(qvel[i]) + amp sin(wt + phases[i]): the lab plants' joint torque
    besides the command (``_StribeckJoints._apply_torque``), in place."""
    for i in range(qvel.shape[0]):
        v = qvel[i]
        level = coulomb + (static - coulomb) * math.exp(-((abs(v) / v_s) ** exponent))
        out[i] = -(level * math.tanh(v / v_eps) + viscous * v) + amp * math.sin(wt + phases[i])
