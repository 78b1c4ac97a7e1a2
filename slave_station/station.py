"""The slave station: slave device, slave impedance model (8), slave BRAIC (15), safety layer.

One `step` per control period: read the slave (q, q', f_env), take the latest master sample (x_m),
advance Eq. (8) around the registered, scaled master position, compute the BRAIC torque, and
return the torque, the sample to publish and a telemetry row. The heart rate is estimated from
f_env along the approach axis (common.heart_rate), for telemetry (hr_est, hr_valid), and its mean
compared with the band the impedances were designed for (common.band_monitor: hr_band_warning,
advised_design()). In DFR mode the reference is the
rigid k_p x_m (Sec. 6.3). No I/O, no clock: `t` is the caller's time.

Trocar friction (Sec. 6.5.2, cfg.trocar_compensation.enabled): the friction f_fric of a trocar on
the instrument is identified online from the sensed force in free motion (common.trocar) and
f_env - f_fric is what enters Eq. (8), is published to the console for Eq. (9), and feeds the
heart-rate estimate, the alarm and the f_env telemetry; BRAIC (15) keeps the sensed f_env, the
force the robot's dynamics (4) really meet. Off by default (f_fric = 0).

Safety (common.safety): the slave follows only while ENGAGED with fresh master samples. Without a
fresh sample for link_timeout_s, or when the console is not ENGAGED, it holds its last reference
(PAUSED) with Eq. (8) still active, so the contact stays compliant while the heart beats; after
retract_after_s of link loss it retracts from the tissue at bounded speed. It re-engages only after
the console has left ENGAGED and come back (an explicit re-engage), re-indexing the mapping so the
reference does not jump. Non-finite inputs or torques -> FAULT (zero torque) until reset().

On the compiled path (common.jit) in BRAIC mode for a 2-D task, without the passivity layer or
the trocar identifier, everything after the heart-rate estimate and the state supervision runs
in two kernels around the Pinocchio calls (the reference's box and rate limit, Eq. (8) and
BRAIC's ``front_kernel``; BRAIC's ``back_kernel``, the limits, the alarm, sample and row), in the
reference code's operations and order, so the same bits (tests/slave_station/test_fused.py).
"""

from __future__ import annotations

import math

import numpy as np

from common import jit, ordered
from common.band_monitor import (
    BandMonitor,
    BandMonitorParams,
    BandState,
    advised_band,
    advised_design,
    scheduled,
)
from common.braic import Braic, BraicOutput, BraicState, back_kernel, front_kernel
from common.config import Bilateral
from common.devices import Reading
from common.dynamics import RobotDynamics
from common.heart_rate import HeartRateEstimator, HeartRateParams, HeartRateState
from common.impedance import ImpedanceModel, ImpedanceOutput, ImpedanceState, advance_kernel
from common.messages import MasterSample, OperatingState, SlaveSample
from common.passivity import PortState, drift_flow, drift_step, keeps, port_step
from common.passivity import enabled as passivity_enabled
from common.safety import (
    SafetyConfig,
    finite,
    finite_compiled,
    finite_kernel,
    plausible,
    plausible_compiled,
    rate_limit,
    saturate_torque,
    saturate_torque_compiled,
    saturation_kernel,
)
from common.safety import warm_kernels as warm_safety_kernels
from common.telemetry import Layout
from common.trocar import TrocarIdentifier, TrocarState
from common.wire import HeartRateMessage

S = OperatingState

# The slave's limits: the generic ones, but a Cartesian command force of 20 N instead of 10. The
# 11 g reference mass of Table 2 makes Eq. (15) command about (M_x / m_s) f_env, 45x the
# tissue force along x, while the tool re-touches the 150 bpm tissue: 10 N clipped that command
# and left the slave 2.2-2.8 mm behind x_imp_s on the lab plant (docs/plant.md). 20 N stays
# inside what the 5 N m joint limit gives along x at home (28 N; 14 N along y, where tau_max
# clips first). The tissue's own safety is the 3 N alarm on f_env, which this does not change.
SLAVE_SAFETY = SafetyConfig(f_max=20.0)

LAYOUT = Layout(
    [
        ("t", 1),
        ("x_s", 2),  # slave tip position, world [m]
        ("v_s", 2),
        ("x_imp_s", 2),  # response of Eq. (8), world [m]
        ("kp_x_m", 2),  # registration + k_p x_m (held while PAUSED), world [m]
        ("f_env", 2),  # [N]
        ("eps_s", 2),  # sliding surface (10) [m/s]
        ("mu_s", 1),  # robust gain mu_hat_s [N]
        ("tau_s", 2),  # [N m]
        ("latency", 1),  # one-way latency of the latest master sample [s]
        ("master_age", 1),  # time since the latest master sample arrived [s]
        ("state", 1),  # OperatingState
        ("link_ok", 1),  # 1 while master samples are fresh
        ("alarm", 1),  # 1 while |f_env| exceeds the alarm threshold
        ("hr_est", 1),  # heart rate estimated from f_env (common.heart_rate) [beats/min], NaN: none
        ("hr_valid", 1),  # 1 while there is an estimate (in steady contact with a periodic force)
        ("hr_band_warning", 1),  # 1 while the mean rate is out of the designed band (band_monitor)
        ("f_fric", 2),  # trocar friction taken out of the sensed force (common.trocar), world [N]
        ("tdpa_e_in", 1),  # energy into the link at the slave port (common.passivity) [J]
        ("tdpa_e_out", 1),  # energy out of the link at the slave port, after the controller [J]
        ("tdpa_w", 1),  # passivity observer W_s = E_in^M (received) + E_kept^S - E_out^S [J]
        ("tdpa_diss", 1),  # energy the slave's passivity controller dissipated [J]
        ("tdpa_beta", 1),  # its admittance beta this tick [m/(N s)] (master frame)
        ("tdpa_drift", 2),  # position drift delta: target minus k_p x_m, in the master frame [m]
    ]
)
_TAIL = LAYOUT.slices["f_fric"].start  # the fields after those _row_kernel writes


class SlaveStation:
    """Slave side of the bilateral controller (BRAIC of Eq. 15 with Eq. 8, or rigid DFR)."""

    layout = LAYOUT

    def __init__(
        self,
        cfg: Bilateral,
        dyn: RobotDynamics,
        beta0: np.ndarray,
        dt: float,
        registration: np.ndarray,
        mode: str = "braic",
        safety: SafetyConfig | None = None,
        passivity: str = "none",
    ) -> None:
        """registration: world position (k,) the master's home maps to (x = registration + k_p x_m);
        passivity: "tdpa" puts common.passivity's slave port (with drift compensation) on the
        master's motion."""
        if mode not in ("braic", "dfr"):
            raise ValueError(f"mode must be 'braic' or 'dfr', got {mode!r}")
        self.tdpa, self.port, self.beta = passivity_enabled(passivity), PortState(), 0.0
        self._e_peer: float | None = None
        self.cfg, self.dyn, self.dt, self.mode = cfg, dyn, dt, mode
        self.safety = safety or SLAVE_SAFETY
        self.k = k = dyn.k
        self.drift = [0.0] * k  # TDPA position drift, master frame [m]
        self._zero3 = np.zeros(3)
        self._flow = [0.0] * k  # the velocity the slave port let through this tick (master frame)
        self.home = np.asarray(registration, dtype=float).reshape(k).copy()
        self.registration = self.home.copy()
        self.impedance = ImpedanceModel(cfg.slave.impedance, k, dt)  # Eq. (8) in x~
        self.braic = Braic(dyn, cfg.slave.gains, dt, "slave")
        # the safety checks: compiled with the controller (common.jit), else the reference
        fast = self.braic.compiled
        self._plausible = plausible_compiled if fast else plausible
        self._finite3 = finite_compiled if fast else finite
        self._saturate = saturate_torque_compiled if fast else saturate_torque
        self._fast_row = fast and k == 2  # the telemetry row by _row_kernel
        if fast:
            warm_safety_kernels(dyn.n, k)
        if self._fast_row:
            z = np.zeros(2)
            _row_kernel(np.zeros(LAYOUT.width), 0.0, z, z, z, z, z, z, 0.0, z, 0.0, 0.0, 0.0, 0.0,
                        0.0, 0.0, 0.0, 0.0)  # fmt: skip
        self.imp_state = self.impedance.initial_state()
        self.ctrl_state: BraicState = self.braic.initial_state(beta0)
        self._beta0 = np.asarray(beta0, dtype=float).copy()
        self.seq = 0
        self.state = S.ENABLED
        self.row = LAYOUT.row()
        self._zero = np.zeros(k)
        self._master: MasterSample | None = None
        self._t_rx = -np.inf  # local time the latest master sample arrived [s]
        self._latency = float("nan")
        self._armed = True  # may engage on the next ENGAGED master sample
        self._target = self.home.copy()  # reference before Eq. (8), world (k,)
        self._held = self.home.copy()
        self._t_paused = 0.0
        self._link_lost = False
        axis = np.asarray(self.safety.approach_axis, dtype=float)[:k]
        self._approach = axis / max(float(np.linalg.norm(axis)), 1e-12)
        self._retract_dir = -self._approach
        self.heart_rate = HeartRateEstimator(HeartRateParams(dt=dt))
        self.hr_state: HeartRateState = self.heart_rate.initial_state()
        self.band_monitor = BandMonitor(BandMonitorParams(cfg.heart_band, dt))
        self.band_state: BandState = self.band_monitor.initial_state()
        self.reschedules = 0
        self.trocar: TrocarIdentifier | None = None
        if cfg.trocar_compensation.enabled:
            self.trocar = TrocarIdentifier(cfg.trocar_compensation, dt)
        self.trocar_state: TrocarState | None = self.trocar and self.trocar.initial_state()
        self._f_fric = np.zeros(k)
        self.alarm = False
        self.alarm_events = 0
        self.link_losses = 0
        # the step fused around its Pinocchio calls (_step_fused): BRAIC on the compiled path,
        # k = 2, without the passivity layer or the trocar identifier; its operands and constants
        fused = self._fast_row and mode == "braic" and not self.tdpa and self.trocar is None
        self._ops = self.braic.fused_operands() if fused else None
        sf = self.safety
        self._fused_p = np.array([sf.workspace_half, sf.v_ref_max, dt, sf.tau_max, sf.f_max])
        self._ref = np.zeros((3, k))  # scratch: x_imp_s, its rate and acceleration
        if self._ops is not None:
            _warm_fused(self)

    def advised_design(self) -> Bilateral | None:
        """While the band warning is up: the design `bht tune --design` gives for a band that
        takes in the worst mean rate seen (common.band_monitor); else None."""
        b = self.band_state
        return advised_design(self.cfg, b.worst_bpm) if b.warning else None

    def reschedule(self, cfg: Bilateral) -> None:
        """Run Eq. (8) of `cfg` from now on (heart_band.schedule): the response e, e' and the input
        history are kept, so the reference stays continuous (bumpless); the band monitor starts
        over on the new band."""
        self.cfg = cfg
        self.impedance = ImpedanceModel(cfg.slave.impedance, self.k, self.dt)
        self.band_monitor = BandMonitor(BandMonitorParams(cfg.heart_band, self.dt))
        self.band_state = self.band_monitor.initial_state()
        self.reschedules += 1

    def heart_message(self, seq: int, t_send: float) -> HeartRateMessage:
        """The heart-rate estimate and band warning for the console (kind 5; runtime.loop sends
        it every 250 ms); the advised band is the one advised_design() designs for."""
        hr, b = self.hr_state, self.band_state
        lo = hi = 0.0
        if b.warning:
            band = advised_band(self.cfg.heart_band, b.worst_bpm)
            lo, hi = band.hr_min_bpm, band.hr_max_bpm
        bpm = hr.bpm if hr.valid and math.isfinite(hr.bpm) else 0.0
        band = self.cfg.heart_band
        return HeartRateMessage(
            seq, t_send, bpm, bpm > 0.0, b.warning, lo, hi, band.hr_min_bpm, band.hr_max_bpm
        )

    def peer_lost(self) -> None:
        """The transport saw the peer's liveliness token go (crash, kill): stale at once."""
        self._t_rx = -np.inf

    # ---- operator commands -------------------------------------------------------------
    def reset(self) -> None:
        """Leave FAULT (explicitly): back to ENABLED, controller memory cleared, needs re-engage."""
        if self.state == S.FAULT:
            self.state = S.ENABLED
            self.imp_state = self.impedance.initial_state()
            self.ctrl_state = BraicState(
                np.zeros(self.k), self.ctrl_state.beta_hat, self.ctrl_state.mu_hat
            )
            self._armed = False

    # ---- one control period ------------------------------------------------------------
    def step(
        self, t: float, reading: Reading, master: MasterSample | None
    ) -> tuple[np.ndarray, SlaveSample, np.ndarray]:
        """One control period at time t [s]; `master` is the newest sample received (or None)."""
        if master is not None:
            self._master, self._t_rx = master, t
            self._latency = t - master.t_send
            self._e_peer = master.e_in
        fresh = (t - self._t_rx) <= self.safety.link_timeout_s
        f_sensed = reading.force
        if self.state == S.FAULT or not self._plausible(
            reading.q, reading.v, f_sensed, self.safety
        ):
            return self._fault(t, reading)
        f_env = f_sensed if self.trocar is None else self._without_trocar(reading)
        # (the fused path's f_env is the reading's float array: the same sum, compiled)
        dot = ordered.dot_k if self._ops is not None else ordered.dot
        f_axis = dot(f_env, self._approach)
        self.hr_state = self.heart_rate.step(self.hr_state, f_axis)
        hr = self.hr_state
        warned = self.band_state.warning
        self.band_state = self.band_monitor.step(self.band_state, hr.bpm, hr.valid)
        if self.cfg.heart_band.schedule and self.band_state.warning and not warned:
            self.reschedule(scheduled(self.cfg, self.band_state.worst_bpm))
        self._supervise(t, fresh)
        if self._ops is not None:
            return self._step_fused(t, reading, f_env, fresh)
        if self.tdpa:
            self._passivity(f_env)
        target, v_t, a_t = self._reference(t)
        if self.mode == "braic":
            self.imp_state, o = self.impedance.step(self.imp_state, -f_env)  # Eq. (8)
            ref_x, ref_v, ref_a = target + o.x, v_t + o.v, a_t + o.a
        else:
            ref_x, ref_v, ref_a = target, v_t, a_t
        ref = ImpedanceOutput(x=ref_x, v=ref_v, a=ref_a)
        new_ctrl, out = self.braic.step(self.ctrl_state, reading.q, reading.v, ref, f_sensed)
        return self._braic_tail(t, reading, f_env, ref_x, new_ctrl, out, fresh)

    def _braic_tail(
        self,
        t: float,
        reading: Reading,
        f_env: np.ndarray,
        ref_x: np.ndarray,
        new_ctrl: BraicState,
        out: BraicOutput,
        fresh: bool,
    ) -> tuple[np.ndarray, SlaveSample, np.ndarray]:
        """After BRAIC (15): the estimate's check, the limits, the alarm, sample and row."""
        if not self._finite3(out.tau, new_ctrl.beta_hat, new_ctrl.mu_hat):
            return self._fault(t, reading)  # the estimate is kept as it was (as the console's)
        self.ctrl_state = new_ctrl
        tau = self._saturate(out.tau, out.J_inv, self.safety.tau_max, self.safety.f_max)
        if not finite(tau):
            return self._fault(t, reading)
        self._update_alarm(f_env)
        return (
            tau,
            self._publish(t, f_env, out.x, out.x_dot),
            self._telemetry(t, out.x, out.x_dot, ref_x, f_env, out.eps, tau, fresh),
        )

    def _step_fused(
        self, t: float, reading: Reading, f_env: np.ndarray, fresh: bool
    ) -> tuple[np.ndarray, SlaveSample, np.ndarray]:
        """The rest of ``step`` (BRAIC mode, compiled, k = 2, no passivity layer or trocar
        identifier) in two kernels, one after each group of Pinocchio calls: ``_front_kernel``
        (the reference's box and rate limit, Eq. (8), then BRAIC's front_kernel) and
        ``_back_kernel`` (BRAIC's back_kernel, the estimate's check, the torque limits, the
        alarm, the sample's arrays and the row). The same operations in the same order as the
        rest of ``step``, so the same bits (tests/slave_station/test_fused.py); a J the fast
        inverse refuses takes that rest from BRAIC on (its SVD)."""
        ops, dyn, b, k = self._ops, self.dyn, self.braic, self.k
        assert ops is not None
        q = np.asarray(reading.q, dtype=np.float64)
        v = np.asarray(reading.v, dtype=np.float64)
        st, ctrl, m = self.imp_state, self.ctrl_state, self._master
        if self.state == S.ENGAGED and m is not None:  # raw = registration + k_p x_m, in the kernel
            follow, raw, v_raw, mx, mv, ma = True, self._zero, self._zero, m.x, m.v, m.a
        else:  # held (and retracting): _reference's own
            follow, (raw, v_raw), mx = False, self._held_reference(t), self._zero3
            mv = ma = mx
        t3, J6, dJ6 = dyn.frame_jacobians(q, v)
        imp = np.empty((4, k))  # x~ (8), its rate and acceleration, the input u = -f_env: new
        pre = np.empty((3, k))  # the reference before (8), its rate and acceleration: new
        rows = np.empty((5, k))  # BRAIC's x, x', x~, int x~ dt, eps: new
        Ji = np.empty((dyn.n, k))
        w, mck = self.impedance.kernel_operands
        ok = _front_kernel(
            follow, self.registration, self.cfg.scaling.k_p, mx, mv, ma, raw, v_raw, self.home,
            self._target, self._fused_p, pre, f_env, st.e, st.e_dot, st.u_prev, st.u_curr, w,
            mck, imp, self._ref, v, t3, J6, dJ6, ops.rows, ctrl.x_int, ops.front_p, rows,
            ops.JJ, Ji, ops.S,
        )  # fmt: skip
        self._target = pre[0]
        self.imp_state = ImpedanceState(e=imp[0], e_dot=imp[1], u_prev=st.u_curr, u_curr=imp[3])
        if not ok:  # near a singularity: BRAIC's own step (the SVD) from here on
            ref = ImpedanceOutput(*self._ref.copy())  # x_imp_s, its rate and acceleration
            new_ctrl, out = b.step(ctrl, q, v, ref, reading.force)
            return self._braic_tail(t, reading, f_env, ref.x, new_ctrl, out, fresh)
        Ya, Yb = dyn.torque_regressors(q, ops.w1, ops.psi1, ops.w2)
        mu = ctrl.mu_hat
        slope, leak = b.rates(mu)
        tau, beta = np.empty(dyn.n), np.empty(dyn.n_params)  # BRAIC's: new
        tau_s, smp = np.empty(dyn.n), np.zeros((3, 3))  # limited torque; sample f, x, v: new
        age = t - self._t_rx if math.isfinite(self._t_rx) else np.nan
        hr, band = self.hr_state, self.band_state
        code, mu_new, adapted, alarm = _back_kernel(
            Ya, Yb, v, ops.Y, tau, ctrl.beta_hat, ops.JJ, Ji, rows[4], reading.force, ops.w,
            beta, ops.back_c, ops.back_p, mu, slope, leak, self._fused_p, tau_s, f_env,
            self.safety.f_env_alarm_n, smp, self.row, t, rows[0], rows[1], self._ref[0], pre[0],
            self._latency, age, float(int(self.state)), float(fresh), hr.bpm, float(hr.valid),
            float(band.warning),
        )  # fmt: skip
        if code == _ESTIMATE:
            return self._fault(t, reading)  # the estimate is kept as it was (as the console's)
        self.ctrl_state = BraicState(x_int=rows[3], beta_hat=beta if adapted else ctrl.beta_hat,
                                     mu_hat=mu_new)  # fmt: skip
        if code == _TORQUE:
            return self._fault(t, reading)
        self.alarm_events += int(alarm and not self.alarm)
        self.alarm = alarm
        self.seq += 1
        sample = SlaveSample(self.seq, t, self.state, smp[0], smp[1], smp[2], self.port.e_in)
        self.row[_TAIL:] = self._tail()
        return tau_s, sample, self.row

    def _without_trocar(self, reading: Reading) -> np.ndarray:
        """f_env - f_fric (k,): the identifier stepped on the axial velocity and sensed force."""
        axis = self._approach
        v = ordered.dot(axis, ordered.matvec(self.dyn.jacobian(reading.q), reading.v))
        f = ordered.dot(axis, reading.force)
        assert self.trocar is not None and self.trocar_state is not None
        self.trocar_state = self.trocar.step(self.trocar_state, v, f)
        self._f_fric = self.trocar.compensation(self.trocar_state, v, f) * axis
        return reading.force - self._f_fric  # type: ignore[no-any-return]

    def _supervise(self, t: float, fresh: bool) -> None:
        """State transitions from link freshness and the console's state."""
        m = self._master
        peer_engaged = fresh and m is not None and m.state == S.ENGAGED
        if fresh and m is not None and m.state != S.ENGAGED:
            self._armed = True  # the console left ENGAGED: a later ENGAGED is a re-engage
        if self.state == S.ENGAGED and not peer_engaged:
            self.state = S.PAUSED
            self._held, self._t_paused = self._target.copy(), t
            self._link_lost = not fresh
            self.link_losses += int(not fresh)
            self._armed = False
        elif self.state in (S.ENABLED, S.PAUSED) and peer_engaged and self._armed:
            # re-index: the current reference is where the master is now (the drift with it)
            self.registration = self._target - self.cfg.scaling.k_p * m.x[: self.k]
            self.drift = [0.0] * self.k
            self.state = S.ENGAGED
        if self.state == S.PAUSED and not fresh and not self._link_lost:
            # the link went (again) while holding: hold here and restart the retraction timer
            self._held, self._t_paused, self._link_lost = self._target.copy(), t, True
            self.link_losses += 1
        elif self.state == S.PAUSED and fresh and self._link_lost:
            self._held, self._link_lost = self._target.copy(), False  # link back: hold here

    def _reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference before Eq. (8) (world), its rate and acceleration, limited and boxed."""
        sc, dt = self.safety, self.dt
        kp = self.cfg.scaling.k_p
        m = self._master
        if self.state == S.ENGAGED and m is not None and self.tdpa:
            raw = self.registration + kp * (m.x[: self.k] + np.array(self.drift))
            v_raw, a_raw = kp * np.array(self._flow), kp * m.a[: self.k]
        elif self.state == S.ENGAGED and m is not None:
            raw = self.registration + kp * m.x[: self.k]
            v_raw, a_raw = kp * m.v[: self.k], kp * m.a[: self.k]
        else:
            (raw, v_raw), a_raw = self._held_reference(t), self._zero
        h = sc.workspace_half
        if any(abs(r - c) > h for r, c in zip(raw.tolist(), self.home.tolist(), strict=True)):
            raw = np.clip(raw, self.home - h, self.home + h)
        new = rate_limit(self._target, raw, sc.v_ref_max, dt)
        if new.tolist() != raw.tolist():  # limited: its own rate, no feed-forward acceleration
            v_raw, a_raw = (new - self._target) / dt, self._zero
        self._target = new
        return new, v_raw, a_raw

    def _held_reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The raw reference and its rate while not following: held, and while PAUSED by a lost
        link, retracting along the approach axis after retract_after_s at bounded speed."""
        sc = self.safety
        raw, v_raw = self._held.copy(), self._zero
        if self.state == S.PAUSED and self._link_lost:
            t_r = t - self._t_paused - sc.retract_after_s  # _t_paused: when the loss was seen
            d = min(sc.retract_distance, sc.retract_speed * max(0.0, t_r))
            raw = self._held + d * self._retract_dir
            if 0.0 < d < sc.retract_distance:
                v_raw = sc.retract_speed * self._retract_dir
        return raw, v_raw

    def _passivity(self, f_env: np.ndarray) -> None:
        """The slave port of the TDPA two-port (common.passivity): effort k_f f_env (on the
        tissue), flow the master's velocity plus the drift compensation while ENGAGED (else 0:
        the slave holds); the controller lowers the velocity by beta k_f f_env when the observer
        would go negative, and the drift keeps what it took away. While there is drift the port
        keeps the energy entering it for the correction instead of sending it."""
        m, kf = self._master, self.cfg.scaling.k_f
        engaged = self.state == S.ENGAGED and m is not None
        sent = m.v.tolist()[: self.k] if engaged and m is not None else [0.0] * self.k
        flow = drift_flow(sent, self.drift) if engaged else sent
        effort = [kf * f for f in f_env.tolist()]
        keep = engaged and keeps(self.drift)  # recycle own-port energy into the correction
        self.port, out = port_step(self.port, effort, flow, self._e_peer, self.dt, "flow", keep)
        self._e_peer, self.beta, self._flow = None, out.gain, out.flow
        if engaged:
            self.drift = drift_step(self.drift, sent, out.flow, self.dt)

    def _update_alarm(self, f_env: np.ndarray) -> None:
        on = math.sqrt(ordered.total(x * x for x in f_env.tolist())) > self.safety.f_env_alarm_n
        self.alarm_events += int(on and not self.alarm)
        self.alarm = on

    def _fault(self, t: float, reading: Reading) -> tuple[np.ndarray, SlaveSample, np.ndarray]:
        self.state = S.FAULT
        tau = np.zeros(self.dyn.n)
        nan = np.full(self.k, np.nan)
        sample = self._publish(t, self._zero, self._target, self._zero)
        return (
            tau,
            sample,
            self._telemetry(t, nan, nan, self._target, self._zero, self._zero, tau, False),
        )

    def _publish(self, t, f_env, x, xd) -> SlaveSample:
        self.seq += 1
        f3, x3, v3 = np.zeros(3), np.zeros(3), np.zeros(3)
        f3[: self.k], x3[: self.k], v3[: self.k] = f_env, x, xd
        return SlaveSample(self.seq, t, self.state, f3, x3, v3, self.port.e_in)

    def _telemetry(self, t, x, xd, ref_x, f_env, eps, tau, fresh) -> np.ndarray:
        """Fill the row in LAYOUT's field order with one assignment (cheaper than per-field slices).

        tests/slave_station/test_station.py checks that each field holds what it names.
        """
        age = t - self._t_rx if math.isfinite(self._t_rx) else np.nan
        row = self.row
        tail = self._tail()
        if self._fast_row:
            hr, band = self.hr_state, self.band_state
            _row_kernel(row, t, x, xd, ref_x, self._target, f_env, eps, self.ctrl_state.mu_hat,
                        tau, self._latency, age, float(int(self.state)), float(fresh),
                        float(self.alarm), hr.bpm, float(hr.valid), float(band.warning))  # fmt: skip
            row[_TAIL:] = tail  # the fields after those _row_kernel writes
            return row
        row[:] = [
            t,
            *x.tolist(),
            *xd.tolist(),
            *ref_x.tolist(),
            *self._target.tolist(),
            *f_env.tolist(),
            *eps.tolist(),
            self.ctrl_state.mu_hat,
            *tau.tolist(),
            self._latency,
            age,
            int(self.state),
            float(fresh),
            float(self.alarm),
            self.hr_state.bpm,
            float(self.hr_state.valid),
            float(self.band_state.warning),
            *tail,
        ]
        return row

    def _tail(self) -> list[float]:
        """The row's fields after those _row_kernel writes (from f_fric on)."""
        port = self.port
        return [*self._f_fric.tolist(), port.e_in, port.e_out, port.observed, port.e_diss,
                self.beta, *self.drift]  # fmt: skip


# ---- the fused step's kernels (common.jit); the reference is the rest of SlaveStation.step ------

_OK, _ESTIMATE, _TORQUE = 0, 1, 2  # _back_kernel's codes


def _warm_fused(s: SlaveStation) -> None:
    """Call the fused step's kernels once on the station's own operand types."""
    ops, n, k, z, z3 = s._ops, s.dyn.n, s.k, s._zero, np.zeros(3)
    assert ops is not None
    st, ctrl = s.imp_state, s.ctrl_state
    w, mck = s.impedance.kernel_operands
    rows, Ji = np.zeros((5, k)), np.zeros((n, k))
    for follow in (True, False):
        _front_kernel(follow, s.registration, 1.0, z3, z3, z3, z, z, s.home, s._target,
                      s._fused_p, np.zeros((3, k)), z, st.e, st.e_dot, st.u_prev, st.u_curr, w,
                      mck, np.zeros((4, k)), np.zeros((3, k)), np.zeros(n), z3, np.zeros((6, n)),
                      np.zeros((6, n)), ops.rows, ctrl.x_int, ops.front_p, rows, ops.JJ.copy(),
                      Ji, ops.S.copy())  # fmt: skip
    Ya = np.zeros((n, s.dyn.n_inertial))
    _back_kernel(Ya, Ya, z, ops.Y.copy(), np.zeros(n), ctrl.beta_hat, ops.JJ.copy(), Ji, z, z,
                 np.zeros(n), ctrl.beta_hat.copy(), ops.back_c, ops.back_p, 0.0, 1.0, 0.0,
                 s._fused_p, np.zeros(n), z, 1.0, np.zeros((3, 3)), np.zeros(LAYOUT.width), 0.0,
                 z, z, z, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # fmt: skip


@jit.kernel
def _front_kernel(follow, reg, kp, mx, mv, ma, raw_in, v_in, home, prev, P, pre, f_env, e, ed, up, uc, w, mck, imp, ref, v, t3, J6, dJ6, rows, x_int, bP, R, JJ, Ji, S):  # type: ignore[no-untyped-def]  # fmt: skip
    """``SlaveStation.step`` from ``_reference`` to BRAIC's front_kernel; returns its answer
    (False: the fast inverse refused J; everything before it is written).

    The raw reference: following (``follow``), registration + k_p x_m with rate k_p x_m' and
    acceleration k_p x_m''; else raw_in and v_in (held), acceleration 0. It is boxed about home
    and rate-limited from prev as ``_reference`` does, into pre (3, k): the reference, its rate
    and acceleration. P: workspace_half, v_ref_max, dt, tau_max, f_max. imp (4, k) receives x~ of
    Eq. (8), its rate and acceleration and the input -f_env; ref (3, k) x_imp_s = the reference
    + x~, and its rate and acceleration; the rest is BRAIC's (front_kernel), v the joint rates.
    """
    k = reg.shape[0]
    raw, vr, ar = pre[0], pre[1], pre[2]
    for j in range(k):
        if follow:
            raw[j] = reg[j] + kp * mx[j]
            vr[j], ar[j] = kp * mv[j], kp * ma[j]
        else:
            raw[j], vr[j], ar[j] = raw_in[j], v_in[j], 0.0
    h, out = P[0], False
    for j in range(k):
        if abs(raw[j] - home[j]) > h:
            out = True
    if out:  # np.clip(raw, home - h, home + h)
        for j in range(k):
            raw[j] = min(max(raw[j], home[j] - h), home[j] + h)
    ss = 0.0  # common.safety.rate_limit(prev, raw, v_ref_max, dt)
    for j in range(k):
        d = raw[j] - prev[j]
        ss += d * d
    n, lim = math.sqrt(ss), P[1] * P[2]
    if not n <= lim:
        limited = False
        for j in range(k):
            new = prev[j] + (raw[j] - prev[j]) * (lim / n)
            limited = limited or new != raw[j]
            raw[j] = new
        if limited:  # its own rate, no feed-forward acceleration
            for j in range(k):
                vr[j], ar[j] = (raw[j] - prev[j]) / P[2], 0.0
    u = imp[3]
    for j in range(k):
        u[j] = -f_env[j]
    advance_kernel(w, mck, e, ed, up, uc, u, imp[0], imp[1], imp[2])  # Eq. (8)
    for j in range(k):
        ref[0, j] = raw[j] + imp[0, j]
        ref[1, j] = vr[j] + imp[1, j]
        ref[2, j] = ar[j] + imp[2, j]
    return front_kernel(t3, J6, dJ6, rows, v, ref[0], ref[1], ref[2], x_int, bP, R, JJ, Ji, S)


@jit.kernel
def _back_kernel(Ya, Yb, v, Y, tau, beta_hat, JJ, Ji, eps, f_sensed, w, beta, C, bP, mu, slope, leak, P, tau_s, f_env, f_alarm, smp, row, t, x, xd, ref_x, target, latency, age, state, fresh, hr_bpm, hr_valid, band_warning):  # type: ignore[no-untyped-def]  # fmt: skip
    """``SlaveStation.step`` from BRAIC's back_kernel to the row; returns (code, mu_hat new,
    adapted, the alarm). Codes: _ESTIMATE (a non-finite torque or estimate: the estimate is to
    be kept), _TORQUE (a non-finite limited torque), _OK: tau_s the limited torque, the alarm
    |f_env| > f_alarm, smp (3, 3) the sample's f_env, x, x' (0 beyond k), the row but for its
    tail (``_row_kernel``, with this alarm).
    """
    mu_new, adapted = back_kernel(Ya, Yb, v, Y, tau, beta_hat, JJ, Ji, eps, f_sensed, w, beta, C,
                                  bP, mu, slope, leak)  # fmt: skip
    if not adapted:
        mu_new = mu - leak
    if not finite_kernel(tau, beta if adapted else beta_hat, mu_new):
        return _ESTIMATE, mu_new, adapted, False
    scale = saturation_kernel(tau, Ji, P[3], P[4])  # common.safety.saturate_torque
    for i in range(tau.shape[0]):
        tau_s[i] = tau[i] * scale if scale < 1.0 else tau[i]
    if not finite_kernel(tau_s, tau_s, 0.0):
        return _TORQUE, mu_new, adapted, False
    ss = 0.0  # SlaveStation._update_alarm
    for j in range(f_env.shape[0]):
        ss += f_env[j] * f_env[j]
    on = math.sqrt(ss) > f_alarm
    for j in range(f_env.shape[0]):
        smp[0, j], smp[1, j], smp[2, j] = f_env[j], x[j], xd[j]
    _row_kernel(row, t, x, xd, ref_x, target, f_env, eps, mu_new, tau_s, latency, age, state,
                fresh, 1.0 if on else 0.0, hr_bpm, hr_valid, band_warning)  # fmt: skip
    return _OK, mu_new, adapted, on


@jit.kernel
def _row_kernel(row, t, x, xd, ref_x, target, f_env, eps, mu, tau, latency, age, state, fresh,
                alarm, hr_bpm, hr_valid, band_warning):  # type: ignore[no-untyped-def]  # fmt: skip
    """``SlaveStation._telemetry``'s row (k = 2) in LAYOUT's field order, compiled."""
    row[0] = t
    for j in range(2):
        row[1 + j], row[3 + j], row[5 + j], row[7 + j] = x[j], xd[j], ref_x[j], target[j]
        row[9 + j], row[11 + j], row[14 + j] = f_env[j], eps[j], tau[j]
    row[13] = mu
    row[16], row[17], row[18], row[19], row[20] = latency, age, state, fresh, alarm
    row[21], row[22], row[23] = hr_bpm, hr_valid, band_warning
