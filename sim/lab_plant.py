"""The lab plant: MuJoCo robots with the elements of sim.lab, behind common.devices.Device.

Two layers, as on real hardware:
- the *plant* (``LabMaster``, ``LabSlave``): physics at ``substeps`` steps per control period,
  reflected rotor inertia (armature), Stribeck joint friction evaluated every substep, the
  model error of ``perturb_spec`` and, on the master, the hand on its own three slide joints,
  coupled to the stylus by a spring-damper grip;
- the *driver* (``LabDriver``): what the station reads and writes, quantised encoder angles,
  the velocity estimated from them, the force sensor's chain, the torque delay line.

The controllers get only the driver's Reading: never MuJoCo's qvel, never the true force.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from common import jit, ordered
from common.devices import Reading
from common.trocar import lugre_advance, lugre_force
from sim import mjc
from sim.lab import (
    ForceSensor,
    GripConfig,
    LabDevice,
    TorqueDelay,
    VelocityEstimator,
    quantise,
    quantise_compiled,
    stribeck,
    stribeck_joints_kernel,
)
from sim.plant import SimMaster, SimSlave
from sim.robots import MASTER

_ZERO3 = np.zeros(3)


def _unchanged(plant: object, base: type, methods: tuple[str, ...]) -> bool:
    """True when plant's class takes each of these methods from `base` (no subclass overrides
    it): the condition for a compiled substep loop that reproduces them."""
    return all(getattr(type(plant), name) is getattr(base, name) for name in methods)


# the methods a substep of each plant runs, which its compiled loop reproduces
_MASTER_SUBSTEP = ("_apply_torque", "_grip_compiled", "_grip_force")
_SLAVE_SUBSTEP = ("_drive_stage", "_push_tissue", "_tissue_force", "_substeps")


class _StribeckJoints:
    """The lab plants' joint torque: the command, Stribeck friction of `self.lab.friction` (in place
    of the ideal plant's viscous + Coulomb) and the bounded disturbance."""

    def _warm_kernel(self) -> None:
        """Pack the kernel's constants and load (or compile) it now, not on the first period."""
        if self._compiled:
            f, d = self.lab.friction, self.dist
            self._w_dist = 2 * math.pi * d.freq_hz  # the same product as the reference's, first
            self._fric = np.array([d.amplitude, f.coulomb, f.static, f.stribeck_velocity,
                                   f.exponent, f.viscous, f.v_eps])  # fmt: skip
            self._phases = np.asarray(d.phases, dtype=float)
            _stribeck_packed(self._qvel_n, self._phases, 0.0, self._fric, self._qfrc_n.copy())

    def _apply_torque(self, tau: np.ndarray) -> None:
        self._ctrl_n[:] = tau
        if self._compiled:  # the kernel (common.jit); the loop below is its reference
            _stribeck_packed(self._qvel_n, self._phases, self._w_dist * self.t, self._fric,
                             self._qfrc_n)  # fmt: skip
            return
        f, qfrc = self.lab.friction, []
        dist = self.dist.values(self.t)
        for v, dq in zip(self._qvel_n.tolist(), dist, strict=True):
            qfrc.append(-stribeck(v, f) + dq)
        self._qfrc_n[:] = qfrc


@jit.kernel
def _stribeck_packed(qvel, phases, wt, p, out):  # type: ignore[no-untyped-def]
    """``stribeck_joints_kernel`` with its constants in one array p = (amplitude, coulomb, static,
    stribeck_velocity, exponent, viscous, v_eps): five arguments to dispatch in place of eleven."""
    stribeck_joints_kernel(qvel, phases, wt, p[0], p[1], p[2], p[3], p[4], p[5], p[6], out)


class LabMaster(_StribeckJoints, SimMaster):
    """The master plant with a compliant grip: the 0.55 kg hand moves on world x/y/z slides and
    pulls the stylus through f_grip = k (p_hand - p_handle) + c (v_hand - v_handle).

    f_sur (the force of the hand on the stylus) is f_grip. The grip force is applied to the
    stylus body at its centre of mass, which is the handle site (the stylus keeps ipos = 0).
    """

    HAND_JOINTS = ("hand_x", "hand_y", "hand_z")

    def __init__(self, *args, grip: GripConfig, lab: LabDevice, **kwargs) -> None:
        self.grip, self.lab = grip, lab
        self._compiled = jit.enabled()  # BHT_KERNELS (common.jit)
        super().__init__(*args, **kwargs)
        self._warm_kernel()
        m, d = self.model, self.data
        self._stylus_xfrc = d.xfrc_applied[m.body("stylus").id, :3]  # view
        adr = m.joint(self.HAND_JOINTS[0]).dofadr[0]
        self._hand_q, self._hand_v = d.qpos[adr : adr + 3], d.qvel[adr : adr + 3]  # views
        self._hand_home = np.array(m.body(self.HAND).pos)
        self._scratch3 = np.empty(3)  # the kernel's hand output, unused by _update_force
        if self._compiled:  # load (or compile) the kernel now, not on the first period
            z = np.zeros(3)
            _grip_kernel(z, z, z, z, z, 0.0, 0.0, z, z.copy(), z.copy())
        # the whole substep loop as one kernel calling MuJoCo itself (sim.mjc), where it can:
        # a subclass that changes a piece of the substep keeps the Python loop
        self._round = (
            self._compiled and mjc.AVAILABLE and _unchanged(self, LabMaster, _MASTER_SUBSTEP)
        )
        if self._round:
            self._mj = (mjc.address(m), mjc.address(d))
            self._arrays = (d.qpos, d.qvel, d.site_xpos, d.xfrc_applied)  # views, fixed memory
            self._ids = np.array([self._ee_id, m.body("stylus").id, self.hand_id, adr])
            # load (or compile) it now, not on the first period: no substep, nothing changes
            _master_round(*self._mj, 0, self.t, self.dt, self._w_dist, self._ids, self._jac,
                          *self._arrays, self._hand_home, 1.0, 1.0, np.zeros(3),
                          np.zeros(self.n), self._ctrl_n, self._phases, self._fric,
                          self._qfrc_n)  # fmt: skip
        mujoco.mj_step1(m, d)
        self._update_force()

    def _add_hand(self, spec: mujoco.MjSpec, hand_mass: float) -> None:
        probe = mujoco.MjData(spec.compile())
        probe.qpos[:3] = MASTER.home_qpos
        mujoco.mj_forward(probe.model, probe)
        at = probe.site("handle").xpos.copy()
        hand = spec.worldbody.add_body(name=self.HAND, pos=at)
        for name, axis in zip(self.HAND_JOINTS, np.eye(3), strict=True):
            hand.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis)
        self._dress_hand(hand, hand_mass)

    def hand(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and velocity of the hand (3,), (3,)."""
        return self._hand_home + self._hand_q, self._hand_v.copy()

    def _grip_force(self) -> np.ndarray:
        """f_grip (3,) world from the current kinematics (mj_step1 has run)."""
        p, v = self.handle()
        ph, vh = self.hand()
        return self.grip.stiffness * (ph - p) + self.grip.damping * (vh - v)

    def _grip_compiled(self, push: np.ndarray, stylus: np.ndarray, hand: np.ndarray) -> None:
        """f_grip into stylus and push - f_grip into hand, by the kernel (current kinematics)."""
        m, d = self.model, self.data
        mujoco.mj_jacSite(m, d, self._jac, None, self._ee_id)
        v = np.empty(3)
        ordered.matvec_k(self._jac, d.qvel, v)
        _grip_kernel(d.site_xpos[self._ee_id], v, self._hand_home, self._hand_q, self._hand_v,
                     self.grip.stiffness, self.grip.damping, push, stylus, hand)  # fmt: skip

    def _update_force(self) -> None:
        # SimMaster's constructor calls this before the hand exists
        if not hasattr(self, "_hand_q"):
            return
        if self._round:  # the two calls below in one (mj_jacSite from the kernel)
            f = np.empty(3)
            qpos, qvel, site_xpos, _ = self._arrays
            _grip_at(*self._mj, self._ids, self._jac, qpos, qvel, site_xpos, self._hand_home,
                     self.grip.stiffness, self.grip.damping, _ZERO3, np.empty(3), f,
                     self._scratch3)  # fmt: skip
            self._f_sur = f
        elif self._compiled:
            f = np.empty(3)
            self._grip_compiled(_ZERO3, f, self._scratch3)
            self._f_sur = f
        else:
            self._f_sur = self._grip_force()

    def write(self, tau: np.ndarray) -> None:
        ph, vh = self.hand()
        # The hand feels the stylus pulling on it: -f_grip; its muscle force acts on the hand.
        muscle = self.surgeon.step(self.t, ph, vh, -self._f_sur)
        h, m, d = self.dt / self.substeps, self.model, self.data
        push = muscle + self.hand_weight  # the hand's force besides the grip's
        if self._round:  # the loop below, compiled whole (same calls, same order)
            qpos, qvel, site_xpos, xfrc = self._arrays
            self.t = _master_round(*self._mj, self.substeps, self.t, h, self._w_dist, self._ids,
                                   self._jac, qpos, qvel, site_xpos, xfrc, self._hand_home,
                                   self.grip.stiffness, self.grip.damping, push, tau,
                                   self._ctrl_n, self._phases, self._fric,
                                   self._qfrc_n)  # fmt: skip
            self.t = round(self.t / self.dt) * self.dt
            self._update_force()
            return
        for _ in range(self.substeps):
            if self._compiled:  # the three lines below, compiled around the Jacobian's product
                self._grip_compiled(push, self._stylus_xfrc, self._hand_xfrc)
            else:
                f_grip = self._grip_force()
                self._stylus_xfrc[:] = f_grip
                self._hand_xfrc[:] = push - f_grip
            self._apply_torque(tau)
            mujoco.mj_step2(m, d)
            self.t += h
            mujoco.mj_step1(m, d)
        self.t = round(self.t / self.dt) * self.dt  # no drift of the substep sum
        self._update_force()


@jit.kernel
def _grip_kernel(p, v, home, hand_q, hand_v, k, c, push, stylus_xfrc, hand_xfrc):  # type: ignore[no-untyped-def]
    """``LabMaster.write``'s grip forces in place, given the handle's position p and velocity v
    (3,): f_grip = k (home + hand_q - p) + c (hand_v - v) on the stylus, push - f_grip on the
    hand (the reference is ``_grip_force`` and the two assignments after it)."""
    for i in range(3):
        f = k * (home[i] + hand_q[i] - p[i]) + c * (hand_v[i] - v[i])
        stylus_xfrc[i] = f
        hand_xfrc[i] = push[i] - f


@jit.kernel
def _grip_at(m, d, ids, jac, qpos, qvel, site_xpos, home, k, c, push, v, stylus_xfrc, hand_xfrc):  # type: ignore[no-untyped-def]
    """``LabMaster._grip_compiled`` with its Jacobian (mj_jacSite) called from here, on the
    model and data at the addresses m, d: the handle's velocity into v (3,), f_grip of the
    current kinematics into stylus_xfrc and push - f_grip into hand_xfrc; ids as
    ``_master_round``'s."""
    ee, adr = ids[0], ids[3]
    mjc.mj_jacSite(m, d, jac.ctypes.data, 0, ee)
    ordered.matvec_k(jac, qvel, v)
    _grip_kernel(site_xpos[ee], v, home, qpos[adr : adr + 3], qvel[adr : adr + 3], k, c, push,
                 stylus_xfrc, hand_xfrc)  # fmt: skip


@jit.kernel
def _master_round(m, d, n_sub, t, h, w_dist, ids, jac, qpos, qvel, site_xpos, xfrc, home, k, c,  # type: ignore[no-untyped-def]
                  push, tau, ctrl, phases, fric, qfrc):  # fmt: skip
    """``LabMaster.write``'s substep loop, compiled whole: per substep the grip forces from the
    handle's Jacobian (``_grip_at``), the command and the joint friction
    (``_StribeckJoints._apply_torque``), then ``mj_step2`` and ``mj_step1`` on the model and
    data at the addresses m, d. ids = (handle site, stylus body, hand body, the hand's first
    dof); ctrl and qfrc are the first n entries of d.ctrl and d.qfrc_applied. Returns t."""
    stylus, hand = ids[1], ids[2]
    v = np.empty(3)  # the handle's velocity
    for _ in range(n_sub):
        _grip_at(m, d, ids, jac, qpos, qvel, site_xpos, home, k, c, push, v, xfrc[stylus, :3],
                 xfrc[hand, :3])  # fmt: skip
        ctrl[:] = tau
        _stribeck_packed(qvel[: ctrl.shape[0]], phases, w_dist * t, fric, qfrc)
        mjc.mj_step2(m, d)
        t += h
        mjc.mj_step1(m, d)
    return t


class LabSlave(_StribeckJoints, SimSlave):
    """The slave plant with substeps and Stribeck friction; the heart stage and the tissue force
    are updated every substep."""

    def __init__(self, *args, lab: LabDevice, **kwargs) -> None:
        self.lab = lab
        self._compiled = jit.enabled()  # BHT_KERNELS (common.jit)
        super().__init__(*args, **kwargs)
        self._warm_kernel()
        # the whole substep loop as one kernel calling MuJoCo itself (sim.mjc), where it can:
        # a subclass that changes a piece of the substep keeps the Python loop, unless the
        # kernel reproduces its joint torque (_ROUND_TORQUE: sim.trocar's)
        self._round = (
            self._compiled
            and mjc.AVAILABLE
            and _unchanged(self, LabSlave, _SLAVE_SUBSTEP)
            and type(self)._apply_torque is type(self)._ROUND_TORQUE
        )
        # the trocar's LuGre constants for the kernel (entry 0 = 0: no trocar) and its bristle state
        self._tro, self._z = self._round_trocar()
        if self._round:
            m, d = self.model, self.data
            self._mj = (mjc.address(m), mjc.address(d))
            self._arrays = (d.qpos, d.qvel, d.site_xpos)  # views, fixed memory
            self._ids = np.array([self.stage_q, self.stage_v, self.site_id])
            self._hx, self._hv = np.empty(self.substeps), np.empty(self.substeps)
            # load (or compile) it now, not on the first period: no substep, nothing changes
            _slave_round(*self._mj, 0, self.t, self.dt, self._w_dist, np.zeros(self.n),
                         self._ctrl_n, self._phases, self._fric, self._qfrc_n, self._ids,
                         *self._arrays, self._hx, self._hv, self._jac, 0.0, 0.0, 0.0, 0.0,
                         self._tip_xfrc, self._tro, self._z.copy())  # fmt: skip

    _ROUND_TORQUE = _StribeckJoints._apply_torque  # the joint torque _slave_round reproduces

    def _round_trocar(self) -> tuple[np.ndarray, np.ndarray]:
        """_slave_round's trocar constants and the (1,) array of its bristle state, which the
        kernel advances in place: none on this plant (sim.trocar.TrocarSlave's)."""
        return np.zeros(8), np.zeros(1)

    def write(self, tau: np.ndarray) -> None:
        m, d, h = self.model, self.data, self.dt / self.substeps
        if self._round:  # the loop below, compiled whole (same calls, same order)
            # the heart is a function of time alone: its stage states at the substeps' ends first
            hx, hv = self._hx, self._hv
            self.heart.stage_states(self.t, h, hx, hv)
            qpos, qvel, site_xpos = self._arrays
            self.t, f = _slave_round(*self._mj, self.substeps, self.t, h, self._w_dist, tau,
                                     self._ctrl_n, self._phases, self._fric, self._qfrc_n,
                                     self._ids, qpos, qvel, site_xpos, hx, hv, self._jac,
                                     self.tip_r, self.surface_rest_x, self.k_t, self.c_t,
                                     self._tip_xfrc, self._tro, self._z)  # fmt: skip
            self._heart = (float(hx[-1]), float(hv[-1]))
            self._contact = np.array([f, 0.0, 0.0])
        else:
            self._substeps(tau)
        self.t = round(self.t / self.dt) * self.dt
        # The acceleration stage at the final state, for the force sensor (_update_force).
        mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_VEL, 0)
        self._update_force()

    def _substeps(self, tau: np.ndarray) -> None:
        """The substep loop driven from Python: the reference of ``_slave_round``."""
        m, d, h = self.model, self.data, self.dt / self.substeps
        for _ in range(self.substeps):
            self._apply_torque(tau)
            mujoco.mj_step2(m, d)
            self.t += h
            self._drive_stage()
            # SimSlave._refresh's state, one position stage cheaper: mj_step1 runs the position
            # and velocity stages the tissue force needs (site, Jacobian), and the next mj_step2
            # the acceleration stage, which is the first to read xfrc_applied.
            mujoco.mj_step1(m, d)
            self._push_tissue()


_lugre_force = jit.kernel(lugre_force)
_lugre_advance = jit.kernel(lugre_advance)


@jit.kernel
def _slave_round(m, d, n_sub, t, h, w_dist, tau, ctrl, phases, fric, qfrc, ids, qpos, qvel,  # type: ignore[no-untyped-def]
                 site_xpos, hx, hv, jac, tip_r, rest_x, k_t, c_t, tip_xfrc, tro, z):  # fmt: skip
    """``LabSlave._substeps`` compiled whole: per substep the command and the joint friction,
    with tro[0] != 0 the trocar's LuGre force on the joints (``TrocarSlave._apply_torque``;
    tro = (on, F_c, F_s, v_s, delta, sigma2, sigma0, sigma1), z[0] its bristle state),
    ``mj_step2``, the heart stage's state (hx, hv: its position and velocity at the substeps'
    ends, precomputed), ``mj_step1``, then the tissue force of ``SimSlave._tissue_force``
    applied to the tip (tip_xfrc). ids = (stage qpos index, stage dof, tip site). Returns
    (t, the last tissue force along x)."""
    stage_q, stage_v, site = ids[0], ids[1], ids[2]
    n = ctrl.shape[0]
    jp = jac.ctypes.data
    f = 0.0
    for i in range(n_sub):
        ctrl[:] = tau
        _stribeck_packed(qvel[:n], phases, w_dist * t, fric, qfrc)
        if tro[0] != 0.0:  # the tip's velocity along the port from the last substep's Jacobian
            v = ordered.dot_k(jac[0, :n], qvel[:n])
            # g(v), as sim.trocar.TrocarConfig.level computes it
            g = tro[1] + (tro[2] - tro[1]) * math.exp(-((abs(v) / tro[3]) ** tro[4]))
            fr = _lugre_force(z[0], v, g, tro[6], tro[7], tro[5])
            for j in range(n):
                qfrc[j] -= fr * jac[0, j]
            z[0] = _lugre_advance(z[0], v, h, g, tro[6])
        mjc.mj_step2(m, d)
        t += h
        qpos[stage_q] = hx[i]
        qvel[stage_v] = hv[i]
        mjc.mj_step1(m, d)
        mjc.mj_jacSite(m, d, jp, 0, site)
        x_tip = site_xpos[site, 0] + tip_r
        v_tip = ordered.dot_k(jac[0], qvel)
        depth = x_tip - (rest_x + hx[i])
        f = 0.0
        if depth > 0.0:
            f = max(0.0, k_t * depth + c_t * (v_tip - hv[i]))
        tip_xfrc[0] = -f
    return t, f


class LabDriver:
    """A device driver over a lab plant: what a station reads and writes (common.devices.Device).

    read(): quantised angles, the velocity estimated from them (call it once per control
    period, as a station does), the sensed force. write(tau): the torque enters the delay line;
    the plant holds the torque that leaves it over the next period. Anything else (home,
    hold_window, truth, contact_force, ...) is the plant's ground truth, for tests and metrics.
    """

    def __init__(
        self,
        plant: LabMaster | LabSlave,
        lab: LabDevice,
        k: int,
        delay_ticks: int,
        rng: np.random.Generator,
    ) -> None:
        n = plant.n
        if len(lab.encoder_step_rad) != n:
            raise ValueError(
                f"encoder_step_rad has {len(lab.encoder_step_rad)} values; expected {n}"
            )
        self.plant = plant
        self._quantise = quantise_compiled if jit.enabled() else quantise  # BHT_KERNELS
        self.step = np.array(lab.encoder_step_rad)
        self.velocity = VelocityEstimator(lab.velocity_cutoff_hz, plant.dt, self.angles())
        self.sensor = ForceSensor(lab.force_sensor, k, plant.dt, rng)
        self.delay = TorqueDelay(delay_ticks, n)

    def angles(self) -> np.ndarray:
        """The encoder reading: the plant's joint angles quantised (n,) [rad]."""
        return self._quantise(self.plant._qpos_n, self.step)

    def read(self) -> Reading:
        q = self.angles()
        v = self.velocity.update(q)
        f = self.sensor.update(self.plant.true_force())
        presence = getattr(self.plant, "hand_present", None)
        return Reading(self.plant.t, q, v, f, presence)

    def write(self, tau: np.ndarray) -> None:
        self.plant.write(self.delay.push(tau))

    @property
    def hand_present(self) -> bool:
        return self.plant.hand_present  # type: ignore[union-attr]

    @hand_present.setter
    def hand_present(self, value: bool) -> None:
        self.plant.hand_present = value  # type: ignore[union-attr]

    def __getattr__(self, name: str):
        if name == "plant":  # not yet set: avoid recursion during construction
            raise AttributeError(name)
        return getattr(self.plant, name)
