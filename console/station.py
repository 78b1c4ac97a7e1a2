"""The surgeon console station: master device, master impedance model (9), master BRAIC (14).

One `step` per control period: read the master (q, q', f_sur), take the latest slave sample (f_env),
advance Eq. (9), compute the BRAIC torque (or the DFR torque), and return the torque, the sample to
publish and a telemetry row. No I/O, no clock: the caller (lockstep runner or real-time process)
owns the device, the link and time.

Safety (common.safety): the reflected force k_f f_env is multiplied by a factor that ramps (over
force_ramp_s) to 1 while ENGAGED with fresh slave samples and to 0 otherwise, so the surgeon's hand
never feels a force step. A slave sample older than link_timeout_s pauses the console (PAUSED);
clutch() pauses it on purpose (the master moves freely, the slave holds); engage() resumes. A
hand-presence (dead-man) sensor that reads False pauses it too, and engage() is refused until the
hand is back. Non-finite inputs or torques -> FAULT (zero torque) until reset().

On the compiled path (common.jit) in BRAIC mode without the passivity layer, everything after
the state bookkeeping runs in two kernels, one after each group of Pinocchio calls (the
kinematics pass, then the two torque regressors): ``_front_kernel`` ends in BRAIC's
``front_kernel`` and ``_back_kernel`` starts with BRAIC's ``back_kernel``. They do the reference
code's operations in its order, so the same bits (tests/console/test_fused.py).
"""

from __future__ import annotations

import math

import numpy as np

from common import dfr, jit, ordered
from common.band_monitor import redesigned
from common.braic import Braic, BraicOutput, BraicState, Matrix, back_kernel, front_kernel
from common.config import Bilateral, HeartBand, Impedance
from common.devices import Reading
from common.dynamics import RobotDynamics
from common.impedance import ImpedanceOutput, ImpedanceState, MasterImpedance, advance_kernel
from common.messages import MasterSample, OperatingState, SlaveSample
from common.passivity import PortState, port_step
from common.passivity import enabled as passivity_enabled
from common.safety import (
    SafetyConfig,
    finite,
    finite_compiled,
    finite_kernel,
    plausible,
    plausible_compiled,
    plausible_kernel,
    ramp,
    saturate_torque,
    saturate_torque_compiled,
    saturation_kernel,
)
from common.safety import warm_kernels as warm_safety_kernels
from common.telemetry import Layout
from common.wire import HeartRateMessage

S = OperatingState

# The master moves in 3-D; the paper's task lives in x-y. The out-of-plane axis z is held by its own
# stiff impedance (Sec. 6: "the master (Phantom) robot is controlled to move in the same 2D space").
PLANE_HOLD = Impedance(m=0.5, c=2 * 0.7 * (0.5 * 200.0) ** 0.5, k=200.0)

# PHANToM-like limits: about 8.5 N peak force (FACTS: from memory, unverified), small motors
# and a workspace box of +-9 cm about home, inside the PHANToM 1.5's 38 x 27 x 19 cm workspace
# and away from its stretched (singular) configurations
MASTER_SAFETY = SafetyConfig(tau_max=1.0, f_max=8.5, workspace_half=0.09)

LAYOUT = Layout(
    [
        ("t", 1),
        ("x_m", 3),  # master handle position re home [m]
        ("v_m", 3),
        ("x_imp_m", 3),  # response of Eq. (9) [m]
        ("f_sur", 3),  # [N]
        ("f_env", 3),  # latest f_env received from the slave [N]
        ("kf_f_env", 3),  # k_f f_env [N]
        ("eps_m", 3),  # sliding surface (10) [m/s]
        ("mu_m", 1),  # robust gain mu_hat_m [N]
        ("tau_m", 3),  # joint torques [N m]
        ("latency", 1),  # one-way latency of the latest slave sample [s] (NaN if none)
        ("slave_age", 1),  # time since the latest slave sample arrived [s]
        ("state", 1),  # OperatingState
        ("link_ok", 1),  # 1 while slave samples are fresh
        ("reflection", 1),  # ramp factor on k_f f_env in [0, 1]
        ("hr_est", 1),  # the slave's heart-rate estimate (kind 5 message) [beats/min], NaN: none
        ("hr_band_warning", 1),  # 1 while the slave warns the rate is out of the designed band
        ("tdpa_e_in", 1),  # energy into the link at the master port (common.passivity) [J]
        ("tdpa_e_out", 1),  # energy out of the link at the master port, after the controller [J]
        ("tdpa_w", 1),  # passivity observer W_m = E_in^S (received) - E_out^M [J]
        ("tdpa_diss", 1),  # energy the master's passivity controller dissipated [J]
        ("tdpa_alpha", 1),  # its damping alpha this tick [N s/m] (master frame)
    ]
)
_TAIL = LAYOUT.slices["hr_est"].start  # the fields after those _row_kernel writes
TDPA_AXES = 2  # the link carries the x-y task (the slave's plane); z is the console's own hold


class ConsoleStation:
    """Master side of the bilateral controller (BRAIC of Eq. 14, or DFR of Sec. 6.3)."""

    layout = LAYOUT

    def __init__(
        self,
        cfg: Bilateral,
        dyn: RobotDynamics,
        beta0: np.ndarray,
        dt: float,
        home: np.ndarray,
        mode: str = "braic",
        plane_hold: Impedance = PLANE_HOLD,
        safety: SafetyConfig | None = None,
        passivity: str = "none",
    ) -> None:
        """passivity: "tdpa" puts common.passivity's master port on the reflected force."""
        if mode not in ("braic", "dfr"):
            raise ValueError(f"mode must be 'braic' or 'dfr', got {mode!r}")
        self.tdpa, self.port, self.alpha = passivity_enabled(passivity), PortState(), 0.0
        self._e_peer: float | None = None
        if dyn.k != 3:
            raise ValueError(f"the console expects a 3-D master task, got k={dyn.k}")
        self.cfg, self.dyn, self.dt, self.mode = cfg, dyn, dt, mode
        self.safety = safety or MASTER_SAFETY
        self.home = np.asarray(
            home, dtype=float
        ).copy()  # (3,) world position of the handle at home
        self.plane_hold = plane_hold
        self.impedance = self._master_impedance(cfg)
        self.braic = Braic(dyn, cfg.master.gains, dt, "master")
        # the safety checks of the BRAIC path: compiled with it (common.jit), else the reference
        fast = self.braic.compiled and mode == "braic"
        self._plausible = plausible_compiled if fast else plausible
        self._finite3 = finite_compiled if fast else finite
        self._saturate = saturate_torque_compiled if fast else saturate_torque
        self._fast_row = fast  # the telemetry row by _row_kernel
        if fast:
            warm_safety_kernels(dyn.n, dyn.k)
            z = np.zeros(3)
            _row_kernel(
                np.zeros(LAYOUT.width), 0.0, z, z, z, z, z, 1.0, z, 0.0, z, 0.0, 0.0, 0.0, 0.0, 0.0
            )
        self.imp_state = self.impedance.initial_state()
        self.ctrl_state: BraicState = self.braic.initial_state(beta0)
        # the step fused around its Pinocchio calls (_step_fused): BRAIC on the compiled path
        # without the passivity layer; its operands, and its constants (_front_kernel's P)
        self._ops = self.braic.fused_operands() if fast and not self.tdpa else None
        sf = self.safety
        self._fused_p = np.array([sf.force_range, sf.joint_speed_max, 1.0 / sf.force_ramp_s, dt,
                                  cfg.scaling.k_f, sf.workspace_half, sf.tau_max,
                                  sf.f_max])  # fmt: skip
        self._ref_x = np.zeros(3)  # scratch: home + x_imp_m
        if self._ops is not None:
            _warm_fused(self)
        self.beta0 = np.asarray(beta0, dtype=float).copy()
        self.imp_out = self.impedance.model.output(self.imp_state)
        self.f_env = np.zeros(3)
        self.seq = 0
        self.state = S.ENGAGED
        self.row = LAYOUT.row()
        self.reflection = 0.0  # ramps to 1 once the slave is heard
        self.heart: HeartRateMessage | None = None  # the slave's latest heart-rate message
        self.reschedules = 0
        self._t_rx = -np.inf
        self._heard = False  # a slave sample has arrived at least once
        self.link_losses = 0
        self._v_prev = np.zeros(3)
        self._a_filt = np.zeros(3)
        self._last_slave: SlaveSample | None = None
        self._latency = float("nan")
        self._presence: bool | None = None  # last hand-presence reading (None: no sensor)
        self.presence_pauses = 0

    @property
    def presence(self) -> bool | None:
        """The last hand-presence reading (None: the master has no such sensor)."""
        return self._presence

    def _master_impedance(self, cfg: Bilateral) -> MasterImpedance:
        """Eq. (9) of `cfg` in x, y and the plane hold on z."""
        m, p = cfg.master.impedance, self.plane_hold
        imp3 = Impedance(
            m=(m.m[0], m.m[-1], p.m[0]), c=(m.c[0], m.c[-1], p.c[0]), k=(m.k[0], m.k[-1], p.k[0])
        )
        return MasterImpedance(imp3, cfg.scaling.k_f, 3, self.dt)

    def peer_heart(self, msg: HeartRateMessage) -> bool:
        """Take the slave's heart-rate message (runtime.loop); returns the warning it replaces.
        With heart_band.schedule, a slave running on another band re-designs Eq. (9) for it."""
        before = self.heart is not None and self.heart.warning
        self.heart = msg
        band = self.cfg.heart_band
        other = (msg.band_min_bpm, msg.band_max_bpm) != (band.hr_min_bpm, band.hr_max_bpm)
        if band.schedule and other and 0.0 < msg.band_min_bpm <= msg.band_max_bpm:
            new = HeartBand(hr_min_bpm=msg.band_min_bpm, hr_max_bpm=msg.band_max_bpm)
            self.reschedule(redesigned(self.cfg, new))
        return before

    def reschedule(self, cfg: Bilateral) -> None:
        """Run Eq. (9) of `cfg` from now on: x_imp_m, its rate and the input history are kept,
        so the reference stays continuous (bumpless)."""
        self.cfg = cfg
        self.impedance = self._master_impedance(cfg)
        self._fused_p[4] = cfg.scaling.k_f
        self.reschedules += 1

    def peer_lost(self) -> None:
        """The transport saw the peer's liveliness token go (crash, kill): stale at once."""
        self._t_rx = -np.inf

    # ---- operator commands (pedal / buttons) ----------------------------------------------
    def clutch(self) -> None:
        """Pause following: the master moves freely, the slave holds, reflection ramps out."""
        if self.state == S.ENGAGED:
            self.state = S.PAUSED

    def engage(self) -> None:
        """(Re-)engage following; the slave re-indexes its mapping, so nothing jumps.

        Refused while the hand-presence sensor reports no hand on the handle.
        """
        if self.state in (S.PAUSED, S.ENABLED) and self._presence is not False:
            self.state = S.ENGAGED

    def reset(self) -> None:
        """Leave FAULT explicitly: ENABLED, controller integrals cleared."""
        if self.state == S.FAULT:
            self.state = S.ENABLED
            self.ctrl_state = BraicState(
                np.zeros(3), self.ctrl_state.beta_hat, self.ctrl_state.mu_hat
            )

    def step(
        self, t: float, reading: Reading, slave: SlaveSample | None
    ) -> tuple[np.ndarray, MasterSample, np.ndarray]:
        """One control period at time t [s]; `slave` is the latest sample received (or None)."""
        if slave is not None:
            self._last_slave, self._t_rx, self._heard = slave, t, True
            self._latency = t - slave.t_send
            self.f_env = slave.f_env
            self._e_peer = slave.e_in
        fresh = (t - self._t_rx) <= self.safety.link_timeout_s
        if self.state == S.ENGAGED and not fresh and self._heard:
            self.state = S.PAUSED  # link lost: stop reflecting, wait for an explicit engage
            self.link_losses += 1
        self._presence = reading.presence
        if reading.presence is False and self.state == S.ENGAGED:
            self.state = S.PAUSED  # dead-man: the hand left the handle; engage() needs it back
            self.presence_pauses += 1
        f_sur = reading.force
        if self._ops is not None and self.state != S.FAULT:
            return self._step_fused(t, reading, fresh)
        if (
            self.state == S.FAULT
            or not self._plausible(reading.q, reading.v, f_sur, self.safety)
            or not finite(self.f_env)
        ):
            return self._fault(t, reading)
        target = 1.0 if (self.state == S.ENGAGED and fresh) else 0.0
        self.reflection = ramp(self.reflection, target, 1.0 / self.safety.force_ramp_s, self.dt)
        f_reflect = self.reflection * self.f_env
        if self.tdpa:
            f_reflect = self._passivity(reading, f_reflect)
        self.imp_state, self.imp_out = self.impedance.step(self.imp_state, f_sur, f_reflect)
        self._workspace_wall()
        if self.mode == "braic":
            ref = ImpedanceOutput(x=self.home + self.imp_out.x, v=self.imp_out.v, a=self.imp_out.a)
            new_ctrl, out = self.braic.step(self.ctrl_state, reading.q, reading.v, ref, f_sur)
            return self._braic_tail(t, reading, new_ctrl, out, fresh)
        else:
            x, xd, J, _ = self.dyn.kinematics(reading.q, reading.v)
            tau = dfr.master_torque(
                self.dyn, reading.q, reading.v, self.beta0, f_reflect, self.cfg.scaling.k_f
            )
            eps = np.zeros(3)
            a_est = self._accel_estimate(xd)
            J_inv = self.dyn.task_inverse(J)
        return self._finish(t, reading, tau, J_inv, x, xd, a_est, eps, fresh)

    def _braic_tail(
        self, t: float, reading: Reading, new_ctrl: BraicState, out: BraicOutput, fresh: bool
    ) -> tuple[np.ndarray, MasterSample, np.ndarray]:
        """After BRAIC (14): the estimate's check, the limits, the sample and the row."""
        if not self._finite3(out.tau, new_ctrl.beta_hat, new_ctrl.mu_hat):
            return self._fault(t, reading)  # the estimate is kept as it was
        self.ctrl_state = new_ctrl
        return self._finish(t, reading, out.tau, out.J_inv, out.x, out.x_dot, self.imp_out.a,
                            out.eps, fresh)  # fmt: skip

    def _finish(
        self,
        t: float,
        reading: Reading,
        tau: np.ndarray,
        J_inv: Matrix,
        x: np.ndarray,
        xd: np.ndarray,
        a_est: np.ndarray,
        eps: np.ndarray,
        fresh: bool,
    ) -> tuple[np.ndarray, MasterSample, np.ndarray]:
        """The torque limits, the sample to publish and the telemetry row."""
        tau = self._saturate(tau, J_inv, self.safety.tau_max, self.safety.f_max)
        if not finite(tau):
            return self._fault(t, reading)
        self.seq += 1
        sample = MasterSample(
            self.seq, t, self.state, x - self.home, xd.copy(), a_est.copy(), self.port.e_in
        )
        self._telemetry(t, x - self.home, xd, reading.force, eps, tau, fresh)
        return tau, sample, self.row

    def _step_fused(
        self, t: float, reading: Reading, fresh: bool
    ) -> tuple[np.ndarray, MasterSample, np.ndarray]:
        """The rest of ``step`` (BRAIC mode, compiled, no passivity layer) in two kernels, one
        after each group of Pinocchio calls: ``_front_kernel`` (the reading's check, the ramp,
        Eq. (9) and the workspace wall, then BRAIC's front_kernel) and ``_back_kernel`` (BRAIC's
        back_kernel, the estimate's check, the torque limits, the sample's arrays and the row).
        The same operations in the same order as the rest of ``step``, so the same bits
        (tests/console/test_fused.py); a J the fast inverse refuses takes that rest from BRAIC
        on (its SVD)."""
        ops, dyn, b = self._ops, self.dyn, self.braic
        assert ops is not None
        q = np.asarray(reading.q, dtype=np.float64)
        v = np.asarray(reading.v, dtype=np.float64)
        f_sur = reading.force
        st, ctrl = self.imp_state, self.ctrl_state
        t3, J6, dJ6 = dyn.frame_jacobians(q, v)
        imp = np.empty((4, 3))  # x_imp_m, its rate and acceleration, the input u: new
        rows = np.empty((5, 3))  # BRAIC's x, x', x~, int x~ dt, eps: new
        Ji = np.empty((dyn.n, 3))
        target = 1.0 if (self.state == S.ENGAGED and fresh) else 0.0
        w, mck = self.impedance.model.kernel_operands
        code, refl = _front_kernel(
            q, v, f_sur, self.f_env, st.e, st.e_dot, st.u_prev, st.u_curr, w, mck, self.home,
            self._fused_p, self.reflection, target, imp, self._ref_x, t3, J6, dJ6, ops.rows,
            ctrl.x_int, ops.front_p, rows, ops.JJ, Ji, ops.S,
        )  # fmt: skip
        if code == _IMPLAUSIBLE:
            return self._fault(t, reading)
        e, ed, a = imp[0], imp[1], imp[2]
        self.reflection = refl
        self.imp_state = ImpedanceState(e=e, e_dot=ed, u_prev=st.u_curr, u_curr=imp[3])
        self.imp_out = ImpedanceOutput(x=e, v=ed, a=a)
        if code == _REFUSED:  # near a singularity: BRAIC's own step (the SVD) from here on
            ref = ImpedanceOutput(x=self._ref_x.copy(), v=ed, a=a)  # home + x_imp_m
            new_ctrl, out = b.step(ctrl, q, v, ref, f_sur)
            return self._braic_tail(t, reading, new_ctrl, out, fresh)
        Ya, Yb = dyn.torque_regressors(q, ops.w1, ops.psi1, ops.w2)
        mu = ctrl.mu_hat
        slope, leak = b.rates(mu)
        tau, beta = np.empty(dyn.n), np.empty(dyn.n_params)  # BRAIC's: new
        tau_s, smp = np.empty(dyn.n), np.empty((3, 3))  # limited torque; sample x, v, a: new
        age = t - self._t_rx if math.isfinite(self._t_rx) else np.nan
        code, mu_new, adapted = _back_kernel(
            Ya, Yb, v, ops.Y, tau, ctrl.beta_hat, ops.JJ, Ji, rows[4], f_sur, ops.w, beta,
            ops.back_c, ops.back_p, mu, slope, leak, self._fused_p, tau_s, rows[0], rows[1], a,
            self.home, smp, self.row, t, e, self.f_env, self._latency, age,
            float(int(self.state)), float(fresh), refl,
        )  # fmt: skip
        if code == _ESTIMATE:
            return self._fault(t, reading)  # the estimate is kept as it was
        self.ctrl_state = BraicState(x_int=rows[3], beta_hat=beta if adapted else ctrl.beta_hat,
                                     mu_hat=mu_new)  # fmt: skip
        if code == _TORQUE:
            return self._fault(t, reading)
        self.seq += 1
        sample = MasterSample(self.seq, t, self.state, smp[0], smp[1], smp[2], self.port.e_in)
        self.row[_TAIL:] = self._tail()
        return tau_s, sample, self.row

    def _passivity(self, reading: Reading, f_reflect: np.ndarray) -> np.ndarray:
        """The master port of the TDPA two-port (common.passivity): effort -k_f f_reflect on the
        master, flow its handle velocity (the one sent); the controller adds damping alpha v_m
        to the reflected force when the observer would go negative."""
        kf, n = self.cfg.scaling.k_f, TDPA_AXES
        v = ordered.matvec(self.dyn.jacobian(reading.q), reading.v)[:n]
        effort = [-kf * f for f in f_reflect.tolist()[:n]]
        self.port, out = port_step(self.port, effort, v, self._e_peer, self.dt, "effort")
        self._e_peer, self.alpha = None, out.gain
        if out.gain == 0.0:
            return f_reflect
        f = f_reflect.copy()
        f[:n] = [-e / kf for e in out.effort]
        return f

    def _workspace_wall(self) -> None:
        """Virtual wall: the reference model (9) stops at the workspace box about home.

        Without a reflected force (a link loss or a clutch) nothing resists the surgeon but the
        soft spring k_m, and the hand can push the handle toward the arm's singular, stretched
        configurations. On the faces of the box |x_imp_m,j| <= workspace_half the model's position
        is held and its outward velocity and acceleration dropped; BRAIC then holds the handle
        there as stiffly as it tracks (Eq. 14 cancels f_sur), which the hand feels as a wall.
        """
        h = self.safety.workspace_half
        e = self.imp_state.e.tolist()
        if -h <= min(e) and max(e) <= h:  # (a NaN state faults on the torque check instead)
            return
        ed, a = self.imp_state.e_dot.tolist(), self.imp_out.a.tolist()
        for j, x in enumerate(e):
            if x > h:
                e[j], ed[j], a[j] = h, min(ed[j], 0.0), min(a[j], 0.0)
            elif x < -h:
                e[j], ed[j], a[j] = -h, max(ed[j], 0.0), max(a[j], 0.0)
        pos, vel = np.array(e), np.array(ed)
        self.imp_state = self.imp_state._replace(e=pos, e_dot=vel)
        self.imp_out = ImpedanceOutput(x=pos, v=vel, a=np.array(a))

    def _fault(self, t: float, reading: Reading) -> tuple[np.ndarray, MasterSample, np.ndarray]:
        self.state = S.FAULT
        self.reflection = 0.0
        tau = np.zeros(self.dyn.n)
        self.seq += 1
        z = np.zeros(3)
        sample = MasterSample(self.seq, t, self.state, z, z, z, self.port.e_in)
        self._telemetry(t, np.full(3, np.nan), np.full(3, np.nan), z, z, tau, False)
        return tau, sample, self.row

    def _accel_estimate(self, xd: np.ndarray) -> np.ndarray:
        """First-order filtered derivative of the handle velocity (30 Hz), for the DFR slave's x_ref''."""
        alpha = self.dt / (self.dt + 1.0 / (2 * np.pi * 30.0))
        raw = (xd - self._v_prev) / self.dt
        self._v_prev = xd.copy()
        self._a_filt = self._a_filt + alpha * (raw - self._a_filt)
        return self._a_filt

    def _telemetry(self, t, x, xd, f_sur, eps, tau, fresh) -> None:
        """Fill the row in LAYOUT's field order with one assignment (cheaper than per-field slices).

        tests/console/test_station.py checks that each field holds what it names.
        """
        kf_f = self.cfg.scaling.k_f  # k_f f_env as measured, before the ramp
        age = t - self._t_rx if math.isfinite(self._t_rx) else np.nan
        tail = self._tail()
        if self._fast_row:
            _row_kernel(self.row, t, x, xd, self.imp_out.x, f_sur, self.f_env, kf_f, eps,
                        self.ctrl_state.mu_hat, tau, self._latency, age, float(int(self.state)),
                        float(fresh), self.reflection)  # fmt: skip
            self.row[_TAIL:] = tail
            return
        f_env = self.f_env.tolist()
        # DFR has no master reference model: the slot holds NaN so no metric pretends otherwise
        x_imp = self.imp_out.x.tolist() if self.mode == "braic" else [np.nan] * 3
        self.row[:] = [
            t,
            *x.tolist(),
            *xd.tolist(),
            *x_imp,
            *f_sur.tolist(),
            *f_env,
            *[kf_f * f for f in f_env],
            *eps.tolist(),
            self.ctrl_state.mu_hat,
            *tau.tolist(),
            self._latency,
            age,
            int(self.state),
            float(fresh),
            self.reflection,
            *tail,
        ]

    def _tail(self) -> list[float]:
        """The row's fields after those _row_kernel writes (from hr_est on)."""
        h, port = self.heart, self.port
        return [
            h.bpm if h is not None and h.valid else np.nan,
            float(h is not None and h.warning),
            port.e_in,
            port.e_out,
            port.observed,
            port.e_diss,
            self.alpha,
        ]


# ---- the fused step's kernels (common.jit); the reference is the rest of ConsoleStation.step ----

_OK, _IMPLAUSIBLE, _REFUSED, _ESTIMATE, _TORQUE = 0, 1, 2, 3, 4  # the kernels' codes


def _warm_fused(c: ConsoleStation) -> None:
    """Call the fused step's kernels once on the station's own operand types."""
    ops, n, z = c._ops, c.dyn.n, np.zeros(3)
    assert ops is not None
    st, ctrl = c.imp_state, c.ctrl_state
    w, mck = c.impedance.model.kernel_operands
    rows, Ji = np.zeros((5, 3)), np.zeros((n, 3))
    _front_kernel(z, z, z, z, st.e, st.e_dot, st.u_prev, st.u_curr, w, mck, c.home, c._fused_p,
                  0.0, 0.0, np.zeros((4, 3)), np.zeros(3), z, np.zeros((6, n)),
                  np.zeros((6, n)), ops.rows, ctrl.x_int, ops.front_p, rows, ops.JJ.copy(), Ji,
                  ops.S.copy())  # fmt: skip
    Ya = np.zeros((n, c.dyn.n_inertial))
    _back_kernel(Ya, Ya, z, ops.Y.copy(), np.zeros(n), ctrl.beta_hat, ops.JJ.copy(), Ji, z, z,
                 np.zeros(n), ctrl.beta_hat.copy(), ops.back_c, ops.back_p, 0.0, 1.0, 0.0,
                 c._fused_p, np.zeros(n), z, z, z, z, np.zeros((3, 3)), np.zeros(LAYOUT.width),
                 0.0, z, z, 0.0, 0.0, 0.0, 0.0, 0.0)  # fmt: skip


@jit.kernel
def _front_kernel(q, v, f_sur, f_env, e, ed, up, uc, w, mck, home, P, refl, target, imp, ref_x, t3, J6, dJ6, rows, x_int, bP, R, JJ, Ji, S):  # type: ignore[no-untyped-def]  # fmt: skip
    """``ConsoleStation.step`` from the reading's check to BRAIC's front_kernel; returns (code,
    the new reflection factor).

    P: force_range, joint_speed_max, 1 / force_ramp_s, dt, k_f, workspace_half, tau_max, f_max.
    imp (4, 3) receives x_imp_m, its rate and acceleration (after the wall) and the input u of
    Eq. (9); ref_x home + x_imp_m; the rest is BRAIC's (front_kernel). Codes: _IMPLAUSIBLE (a
    reading out of range or a non-finite f_env: nothing written), _REFUSED (BRAIC's fast
    inverse refused J: imp and the factor are written), _OK.
    """
    if not plausible_kernel(q, v, f_sur, P[0], P[1]) or not finite_kernel(f_env, f_env, 0.0):
        return _IMPLAUSIBLE, refl
    step = P[2] * P[3]  # common.safety.ramp
    if refl < target:
        r = refl + step
        refl = r if r < target else target
    else:
        r = refl - step
        refl = r if r > target else target
    u = imp[3]
    for j in range(3):
        u[j] = f_sur[j] - P[4] * (refl * f_env[j])  # Eq. (9)'s input f_sur - k_f f_reflect
    advance_kernel(w, mck, e, ed, up, uc, u, imp[0], imp[1], imp[2])
    h = P[5]  # the workspace wall (ConsoleStation._workspace_wall)
    for j in range(3):
        x = imp[0, j]
        if x > h:
            imp[0, j] = h
            if imp[1, j] > 0.0:
                imp[1, j] = 0.0
            if imp[2, j] > 0.0:
                imp[2, j] = 0.0
        elif x < -h:
            imp[0, j] = -h
            if imp[1, j] < 0.0:
                imp[1, j] = 0.0
            if imp[2, j] < 0.0:
                imp[2, j] = 0.0
        ref_x[j] = home[j] + imp[0, j]
    if not front_kernel(t3, J6, dJ6, rows, v, ref_x, imp[1], imp[2], x_int, bP, R, JJ, Ji, S):
        return _REFUSED, refl
    return _OK, refl


@jit.kernel
def _back_kernel(Ya, Yb, v, Y, tau, beta_hat, JJ, Ji, eps, f_sur, w, beta, C, bP, mu, slope, leak, P, tau_s, x, xd, a, home, smp, row, t, x_imp, f_env, latency, age, state, fresh, refl):  # type: ignore[no-untyped-def]  # fmt: skip
    """``ConsoleStation.step`` from BRAIC's back_kernel to the row; returns (code, mu_hat new,
    adapted). Codes: _ESTIMATE (a non-finite torque or estimate: the estimate is to be kept),
    _TORQUE (a non-finite limited torque), _OK: tau_s the limited torque, smp (3, 3) the
    sample's x - home, x' and x_imp_m'', the row but for its tail (``_row_kernel``).
    """
    mu_new, adapted = back_kernel(Ya, Yb, v, Y, tau, beta_hat, JJ, Ji, eps, f_sur, w, beta, C,
                                  bP, mu, slope, leak)  # fmt: skip
    if not adapted:
        mu_new = mu - leak
    if not finite_kernel(tau, beta if adapted else beta_hat, mu_new):
        return _ESTIMATE, mu_new, adapted
    scale = saturation_kernel(tau, Ji, P[6], P[7])  # common.safety.saturate_torque
    for i in range(tau.shape[0]):
        tau_s[i] = tau[i] * scale if scale < 1.0 else tau[i]
    if not finite_kernel(tau_s, tau_s, 0.0):
        return _TORQUE, mu_new, adapted
    for j in range(3):
        smp[0, j] = x[j] - home[j]
        smp[1, j] = xd[j]
        smp[2, j] = a[j]
    _row_kernel(row, t, smp[0], xd, x_imp, f_sur, f_env, P[4], eps, mu_new, tau_s, latency, age,
                state, fresh, refl)  # fmt: skip
    return _OK, mu_new, adapted


@jit.kernel
def _row_kernel(row, t, x, xd, x_imp, f_sur, f_env, kf, eps, mu, tau, latency, age, state, fresh,
                reflection):  # type: ignore[no-untyped-def]  # fmt: skip
    """``ConsoleStation._telemetry``'s row (BRAIC mode) in LAYOUT's field order, compiled."""
    row[0] = t
    for j in range(3):
        row[1 + j], row[4 + j], row[7 + j] = x[j], xd[j], x_imp[j]
        row[10 + j], row[13 + j], row[16 + j] = f_sur[j], f_env[j], kf * f_env[j]
        row[19 + j], row[23 + j] = eps[j], tau[j]
    row[22] = mu
    row[26], row[27], row[28], row[29], row[30] = latency, age, state, fresh, reflection
