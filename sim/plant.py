"""Simulated hardware: MuJoCo master (with the surgeon's hand) and slave (with heart and tissue).

Both implement common.devices.Device: `read()` returns joint state and the force sensor on the task
axes, `write(tau)` applies the torques and advances the physics by one control period. What the
controllers never see lives here: the true inertial parameters (the controllers get a perturbed
copy), joint friction (viscous + Coulomb), a bounded joint disturbance and force-sensor noise.

Scenes are composed with mjSpec from the same robot MJCF files Pinocchio loads:
- master: a 0.55 kg hand body welded to the stylus, with a force sensor "grip_force" on the grip
  site. The surgeon model (sim.surgeon) supplies the muscle force, applied to the hand body, plus the
  hand's own weight support. f_sur = force of the hand on the stylus = -(sensor, rotated to world).
- slave: a heart stage on a slide joint along world x, driven kinematically (qpos/qvel written
  every step; FACTS: a mocap body gives contact no velocity); the tissue on it is a unilateral
  spring-damper with physical stiffness and damping [N/m, N s/m], so contact stiffness does not depend on the
  arm's configuration. f_env = force of the tool on the tissue = sensor "tip_force" rotated to world
  (the sensor reads the force link2 exerts on the tool, which balances the contact).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from common import jit, ordered
from common.devices import Reading
from sim.heart import HeartMotion
from sim.robots import MASTER, SLAVE
from sim.surgeon import Surgeon

V_EPS = 1e-3  # [rad/s] smoothing of the plant's Coulomb friction sign


@dataclass(frozen=True)
class Disturbance:
    """Bounded joint disturbance d_q of Eqs. (1)-(2): a slow sinusoid per joint [N m]."""

    amplitude: float
    freq_hz: float
    phases: np.ndarray  # (n,)

    def __call__(self, t: float) -> np.ndarray:
        return self.amplitude * np.sin(2 * np.pi * self.freq_hz * t + self.phases)

    def values(self, t: float) -> list[float]:
        """The same as ``self(t)``, as Python floats (the plant's per-step form)."""
        wt, amp, out = 2 * math.pi * self.freq_hz * t, self.amplitude, []
        for p in self.phases.tolist():
            out.append(amp * math.sin(wt + p))
        return out


class _Plant:
    """Shared MuJoCo stepping: torques + friction + disturbance on the robot joints."""

    def __init__(
        self,
        model: mujoco.MjModel,
        n: int,
        dt: float,
        fv: float,
        fc: float,
        dist: Disturbance,
        noise_n: float,
        rng: np.random.Generator,
        substeps: int = 1,
    ) -> None:
        if abs(model.opt.timestep * substeps - dt) > 1e-12:
            raise ValueError(
                f"MuJoCo timestep {model.opt.timestep} x {substeps} substeps != control period {dt}"
            )
        self.model, self.data = model, mujoco.MjData(model)
        self.n, self.dt, self.substeps = n, dt, substeps
        self.fv, self.fc, self.dist = fv, fc, dist
        self.noise_n, self.rng = noise_n, rng
        self.t = 0.0
        d = self.data
        # Views into mjData (its buffers never move), so the step does no name look-ups.
        self._qpos_n, self._qvel_n = d.qpos[:n], d.qvel[:n]
        self._ctrl_n, self._qfrc_n = d.ctrl[:n], d.qfrc_applied[:n]
        self._sensor_views: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
        self._sensor_compiled = jit.enabled()  # BHT_KERNELS (common.jit)

    def _apply_torque(self, tau: np.ndarray) -> None:
        """ctrl = tau; qfrc_applied = -fv v - fc tanh(v / V_EPS) + d(t) (friction, disturbance)."""
        fv, fc, qfrc = self.fv, self.fc, []
        self._ctrl_n[:] = tau
        for v, dq in zip(self._qvel_n.tolist(), self.dist.values(self.t), strict=True):
            qfrc.append(-fv * v - fc * math.tanh(v / V_EPS) + dq)
        self._qfrc_n[:] = qfrc

    def _sensor_world(self, sensor: str, site: str) -> np.ndarray:
        views = self._sensor_views.get((sensor, site))
        if views is None:
            R = self.data.site(site).xmat.reshape(3, 3)
            views = self._sensor_views[(sensor, site)] = (R, self.data.sensor(sensor).data)
        if self._sensor_compiled:  # the same sums, compiled
            out = np.empty(3)
            ordered.matvec_k(views[0], views[1], out)
            return out
        return np.array(ordered.matvec(views[0], views[1]))

    def _noise(self, k: int) -> np.ndarray:
        # standard_normal * sigma draws the same numbers as normal(0, sigma), a little faster
        return self.rng.standard_normal(k) * self.noise_n if self.noise_n > 0 else np.zeros(k)


class SimMaster(_Plant):
    """PHANToM-like master with the surgeon's hand; force = f_sur (3,) world."""

    GRIP_SITE, GRIP_SENSOR, HAND = "grip", "grip_force", "hand"

    def __init__(
        self,
        surgeon_factory,
        dt: float,
        rng: np.random.Generator,
        fv: float = 0.002,
        fc: float = 0.002,
        disturbance: float = 0.005,
        noise_n: float = 0.005,
        hand_mass: float = 0.55,
        edit: Callable[[mujoco.MjSpec], None] | None = None,
        substeps: int = 1,
    ) -> None:
        spec = mujoco.MjSpec.from_file(str(MASTER.mjcf))
        if edit is not None:
            edit(spec)
        if substeps > 1:
            spec.option.timestep = dt / substeps
        self._add_hand(spec, hand_mass)
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        model = spec.compile()
        n = 3
        dist = Disturbance(disturbance, 0.7, rng.uniform(0, 2 * np.pi, n))
        super().__init__(model, n, dt, fv, fc, dist, noise_n, rng, substeps)
        self.data.qpos[:n] = MASTER.home_qpos
        mujoco.mj_forward(model, self.data)
        self.hand_id = model.body(self.HAND).id
        self.hand_weight = hand_mass * -model.opt.gravity  # (3,) support of the hand's weight
        self.home = self.data.site(MASTER.ee_site).xpos.copy()
        self.surgeon: Surgeon = surgeon_factory(self.home.copy())
        self._f_sur = np.zeros(3)
        self._ee_id = model.site(MASTER.ee_site).id
        self._jac = np.zeros((3, model.nv))
        self._hand_xfrc = self.data.xfrc_applied[self.hand_id, :3]  # view
        # the stylus's hand-presence (dead-man) sensor: the simulated hand holds it throughout;
        # tests set this False to play a hand that lets go
        self.hand_present = True
        self._update_force()

    def _add_hand(self, spec: mujoco.MjSpec, hand_mass: float) -> None:
        """The hand body welded to the stylus, with the grip force sensor on it."""
        hand = spec.body("stylus").add_body(name=self.HAND, pos=[0, 0, 0])
        self._dress_hand(hand, hand_mass)
        spec.add_sensor(
            name=self.GRIP_SENSOR,
            type=mujoco.mjtSensor.mjSENS_FORCE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=self.GRIP_SITE,
        )

    def _dress_hand(self, hand, hand_mass: float) -> None:  # type: ignore[no-untyped-def]
        """The hand body's massive, contact-free sphere and its grip site (both plants)."""
        hand.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[0.02, 0, 0],
            contype=0,
            conaffinity=0,
            rgba=[0.9, 0.75, 0.6, 0.6],
            mass=hand_mass,
        )
        hand.add_site(name=self.GRIP_SITE, pos=[0, 0, 0])

    @property
    def hold_window(self) -> tuple[float, float] | None:
        return self.surgeon.hold_window

    @property
    def hold_windows(self) -> list[tuple[float, float]]:
        return self.surgeon.hold_windows

    def handle(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and velocity of the handle site (3,), (3,)."""
        d = self.data
        mujoco.mj_jacSite(self.model, d, self._jac, None, self._ee_id)
        return d.site_xpos[self._ee_id].copy(), np.array(ordered.matvec(self._jac, d.qvel))

    def _update_force(self) -> None:
        self._f_sur = -self._sensor_world(self.GRIP_SENSOR, self.GRIP_SITE)

    def true_force(self) -> np.ndarray:
        """f_sur (3,) world as the plant has it, before any sensor model."""
        return self._f_sur.copy()

    def read(self) -> Reading:
        f = self._f_sur + self._noise(3)
        return Reading(self.t, self._qpos_n.copy(), self._qvel_n.copy(), f, self.hand_present)

    def write(self, tau: np.ndarray) -> None:
        pos, vel = self.handle()
        # The hand feels the stylus pushing on it: -f_sur (Newton's third law).
        muscle = self.surgeon.step(self.t, pos, vel, -self._f_sur)
        np.add(muscle, self.hand_weight, out=self._hand_xfrc)
        self._apply_torque(tau)
        mujoco.mj_step(self.model, self.data)
        self.t += self.dt
        self._update_force()


class SimSlave(_Plant):
    """Quanser-like planar slave touching beating tissue; force = f_env (2,) world x-y.

    Tissue: a unilateral spring-damper in physical units on the moving surface,
    f = max(0, k d + c d') along x with d the tip's indentation into the surface (tip sphere
    included) and d' its rate relative to the heart; applied to the tip body, so the tip sensor
    sees it. (A MuJoCo contact against a light tissue body made the position-controlled tool
    bounce at 500 Hz; real tissue has no rigid surface mass.)
    """

    STAGE = "heart_stage"

    def __init__(
        self,
        heart: HeartMotion,
        dt: float,
        rng: np.random.Generator,
        tissue_k: float = 300.0,
        tissue_c: float = 3.0,
        surface_offset: float = 0.035,
        fv: float = 0.03,
        fc: float = 0.02,
        disturbance: float = 0.02,
        noise_n: float = 0.005,
        edit: Callable[[mujoco.MjSpec], None] | None = None,
        substeps: int = 1,
    ) -> None:
        spec = mujoco.MjSpec.from_file(str(SLAVE.mjcf))
        if edit is not None:
            edit(spec)
        if substeps > 1:
            spec.option.timestep = dt / substeps
        self.tip_r = float(spec.geom("tip").size[0])
        probe = mujoco.MjData(spec.compile())
        probe.qpos[:2] = SLAVE.home_qpos
        mujoco.mj_forward(probe.model, probe)
        home = probe.site(SLAVE.ee_site).xpos.copy()
        self.surface_rest_x = float(home[0] + surface_offset)
        half = 0.005
        stage = spec.worldbody.add_body(
            name=self.STAGE, pos=[self.surface_rest_x + half, home[1], 0]
        )
        stage.add_joint(
            name="heart_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0], armature=10.0
        )
        stage.add_geom(
            name="tissue_surface",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[half, 0.04, 0.04],
            contype=0,
            conaffinity=0,
            mass=1.0,
            rgba=[0.9, 0.4, 0.4, 0.8],
        )
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        model = spec.compile()
        n = 2
        dist = Disturbance(disturbance, 0.4, rng.uniform(0, 2 * np.pi, n))
        super().__init__(model, n, dt, fv, fc, dist, noise_n, rng, substeps)
        self.heart, self.k_t, self.c_t = heart, tissue_k, tissue_c
        self.stage_q = model.joint("heart_slide").qposadr[0]
        self.stage_v = model.joint("heart_slide").dofadr[0]
        self.tip_id = model.body(SLAVE.tool_body).id
        self.site_id = model.site(SLAVE.ee_site).id
        self._jac = np.zeros((3, model.nv))
        self._jac_x = self._jac[0]  # view: x row of the tip site's Jacobian
        self._tip_xfrc = self.data.xfrc_applied[self.tip_id]  # view
        self._contact = np.zeros(3)
        self.data.qpos[:n] = SLAVE.home_qpos
        self._drive_stage()
        self._refresh()
        self.home = self.data.site(SLAVE.ee_site).xpos[:2].copy()
        self._f_env = np.zeros(2)
        self._update_force()

    def _drive_stage(self) -> None:
        x, v, _ = self.heart.state(self.t)
        self.data.qpos[self.stage_q] = x
        self.data.qvel[self.stage_v] = v
        self._heart = (x, v)

    def _tissue_force(self) -> np.ndarray:
        """Force (3,) world the tool applies to the tissue (the tissue pushes back with minus it)."""
        d = self.data
        mujoco.mj_jacSite(self.model, d, self._jac, None, self.site_id)
        x_tip = float(d.site_xpos[self.site_id, 0]) + self.tip_r
        v_tip = ordered.dot(self._jac_x, d.qvel)
        depth = x_tip - (self.surface_rest_x + self._heart[0])
        f = 0.0
        if depth > 0.0:
            f = max(0.0, self.k_t * depth + self.c_t * (v_tip - self._heart[1]))
        return np.array([f, 0.0, 0.0])

    def _refresh(self) -> None:
        """Forward kinematics, tissue force for this state, then sensors consistent with both."""
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        self._push_tissue()
        mujoco.mj_forward(self.model, self.data)

    def _push_tissue(self) -> None:
        """The tissue force of the current kinematics (site and Jacobian stages done), applied."""
        self._contact = self._tissue_force()
        self._tip_xfrc[0] = -self._contact[0]  # the tissue pushes back along world x only

    def _update_force(self) -> None:
        self._f_env = self._sensor_world(SLAVE.force_sensor, "ft_site")[:2]

    def true_force(self) -> np.ndarray:
        """f_env (2,) world as the plant has it, before any sensor model."""
        return self._f_env.copy()

    def read(self) -> Reading:
        return Reading(
            self.t, self._qpos_n.copy(), self._qvel_n.copy(), self._f_env + self._noise(2)
        )

    def write(self, tau: np.ndarray) -> None:
        self._apply_torque(tau)
        # _refresh ran mj_forward at this very state (qpos, qvel, xfrc_applied): only ctrl and
        # qfrc_applied changed since, so the step needs only the stages from actuation on.
        mujoco.mj_step2(self.model, self.data)
        self.t += self.dt
        self._drive_stage()
        self._refresh()
        self._update_force()

    # ---- ground truth for tests and metrics ---------------------------------------------
    def contact_force(self) -> np.ndarray:
        """Force (3,) world the tool applies to the tissue, as the plant computed it."""
        return self._contact.copy()

    def truth(self) -> tuple[float, float, float, float, float]:
        """(stage_position, contact_force x, contact_force y, tissue_surface_x, heart rate
        [beats/min] of the beat in progress), as floats."""
        f = self._contact
        return (
            self.stage_position(),
            float(f[0]),
            float(f[1]),
            self.tissue_surface_x(),
            self.heart.rate_bpm_at(self.t),
        )

    def stage_position(self) -> float:
        return float(self.data.qpos[self.stage_q])

    def tissue_surface_x(self) -> float:
        """World x of the (undeformed) tissue surface."""
        return self.surface_rest_x + self._heart[0]
