"""Direct force reflection (DFR), the baseline of Sec. 6.3 (reference [11] of the paper).

Position forward, force back, no impedance shaping:
- the slave tracks the scaled master position k_p x_m rigidly: the slave's BRAIC (Eq. 15) runs with
  its reference set to k_p x_m instead of the compliant response of Eq. (8);
- the master renders the scaled contact force k_f f_env to the surgeon, on top of compensation of its
  own gravity and friction:  tau_m = G_hat(q) + F_hat(q') - J_m^T k_f f_env.
So the surgeon has to follow the heartbeat by hand, which Sec. 6.3 shows a human cannot do.
"""

from __future__ import annotations

import numpy as np

from common import ordered
from common.dynamics import RobotDynamics
from common.impedance import ImpedanceOutput


def slave_reference(
    x_m: np.ndarray, v_m: np.ndarray, a_m: np.ndarray, k_p: float
) -> ImpedanceOutput:
    """The rigid DFR slave reference k_p x_m and its derivatives (k,)."""
    return ImpedanceOutput(
        x=k_p * np.asarray(x_m), v=k_p * np.asarray(v_m), a=k_p * np.asarray(a_m)
    )


def master_torque(
    dyn: RobotDynamics,
    q: np.ndarray,
    v: np.ndarray,
    beta_hat: np.ndarray,
    f_env: np.ndarray,
    k_f: float,
) -> np.ndarray:
    """tau_m = Y(q, q', 0, 0) beta_hat - J^T k_f f_env, i.e. G_hat + F_hat minus the reflected force (n,)."""
    zero = np.zeros(dyn.n)
    J = dyn.jacobian(q)
    f = k_f * np.asarray(f_env, dtype=float)
    # the products in common.ordered's order (the BLAS's depends on the machine)
    return np.array(ordered.matvec(dyn.regressor(q, v, zero, zero), beta_hat)) - np.array(
        ordered.vecmat(f, J)
    )
