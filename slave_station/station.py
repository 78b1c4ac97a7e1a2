"""The slave station: slave device, slave impedance model (8), slave BRAIC (15).

One `step` per control period: read the slave (q, q', f_env), take the latest master sample (x_m),
advance Eq. (8) around the registered, scaled master position, compute the BRAIC torque, and
return the torque, the sample to publish and a telemetry row. In DFR mode the reference is the
rigid k_p x_m (Sec. 6.3). No I/O, no clock.
"""

from __future__ import annotations

import numpy as np

from common import dfr
from common.braic import Braic, BraicState
from common.config import Bilateral
from common.devices import Reading
from common.dynamics import RobotDynamics
from common.impedance import ImpedanceOutput, SlaveImpedance
from common.messages import MasterSample, OperatingState, SlaveSample
from common.telemetry import Layout

LAYOUT = Layout(
    [
        ("t", 1),
        ("x_s", 2),  # slave tip position, world [m]
        ("v_s", 2),
        ("x_imp_s", 2),  # response of Eq. (8), world [m]
        ("kp_x_m", 2),  # registration + k_p x_m, world [m]
        ("f_env", 2),  # [N]
        ("eps_s", 2),  # sliding surface (10) [m/s]
        ("mu_s", 1),  # robust gain mu_hat_s [N]
        ("tau_s", 2),  # [N m]
        ("latency", 1),  # one-way latency of the latest master sample [s]
        ("master_age", 1),  # age of the latest master sample [s]
    ]
)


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
    ) -> None:
        """registration: world position (k,) the master's home maps to (x = registration + k_p x_m)."""
        if mode not in ("braic", "dfr"):
            raise ValueError(f"mode must be 'braic' or 'dfr', got {mode!r}")
        self.cfg, self.dyn, self.dt, self.mode = cfg, dyn, dt, mode
        self.k = dyn.k
        self.registration = np.asarray(registration, dtype=float).reshape(self.k).copy()
        self.impedance = SlaveImpedance(cfg.slave.impedance, cfg.scaling.k_p, self.k, dt)
        self.braic = Braic(dyn, cfg.slave.gains, dt, "slave")
        self.imp_state = self.impedance.initial_state()
        self.ctrl_state: BraicState = self.braic.initial_state(beta0)
        self.seq = 0
        self.state = OperatingState.ENGAGED
        self.row = LAYOUT.row()
        self._zero = np.zeros(self.k)
        self._master: MasterSample | None = None
        self._latency = float("nan")

    def _master_ref(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Master position, velocity, acceleration on the slave's task axes (zeros before any sample)."""
        m = self._master
        if m is None:
            return self._zero, self._zero, self._zero
        k = self.k
        return m.x[:k], m.v[:k], m.a[:k]

    def step(
        self, t: float, reading: Reading, master: MasterSample | None
    ) -> tuple[np.ndarray, SlaveSample, np.ndarray]:
        """One control period at time t [s]; `master` is the latest sample received (or None)."""
        if master is not None:
            self._master = master
            self._latency = t - master.t_send
        x_m, v_m, a_m = self._master_ref()
        f_env = reading.force
        kp = self.cfg.scaling.k_p
        if self.mode == "braic":
            self.imp_state, o = self.impedance.step(self.imp_state, f_env, x_m, v_m, a_m)
            ref = ImpedanceOutput(x=self.registration + o.x, v=o.v, a=o.a)
        else:
            r = dfr.slave_reference(x_m, v_m, a_m, kp)
            ref = ImpedanceOutput(x=self.registration + r.x, v=r.v, a=r.a)
        self.ctrl_state, out = self.braic.step(self.ctrl_state, reading.q, reading.v, ref, f_env)
        self.seq += 1
        pad = np.zeros(3)
        f3, x3, v3 = pad.copy(), pad.copy(), pad.copy()
        f3[: self.k], x3[: self.k], v3[: self.k] = f_env, out.x, out.x_dot
        sample = SlaveSample(self.seq, t, self.state, f3, x3, v3)
        L, row = LAYOUT, self.row
        row[L.slices["t"]] = t
        row[L.slices["x_s"]] = out.x
        row[L.slices["v_s"]] = out.x_dot
        row[L.slices["x_imp_s"]] = ref.x
        row[L.slices["kp_x_m"]] = self.registration + kp * x_m
        row[L.slices["f_env"]] = f_env
        row[L.slices["eps_s"]] = out.eps
        row[L.slices["mu_s"]] = self.ctrl_state.mu_hat
        row[L.slices["tau_s"]] = out.tau
        row[L.slices["latency"]] = self._latency
        row[L.slices["master_age"]] = np.nan if self._master is None else t - self._master.t_send
        return out.tau, sample, row
