"""Reference impedance models of the slave (Eq. 8) and the master (Eq. 9) as discrete-time systems.

Each Cartesian axis j is the second-order system

    m_j e'' + c_j e' + k_j e = u_j                                          (8), (9)

with e = x_imp_s - k_p x_m and u = -f_env for the slave (Eq. 8), e = x_imp_m and
u = f_sur - k_f f_env for the master (Eq. 9).

Discretisation is exact for the assumed input between samples (no forward Euler): over each period
[t_k, t_k+1] the input is the quadratic through the samples u_{k-1}, u_k, u_{k+1} (a causal choice at
tick k+1, when u_{k+1} has just been measured). The state transition and the three input columns come
from one matrix exponential of an augmented system, so piecewise-constant and piecewise-linear
inputs (steps, ramps) are reproduced exactly at the samples (a kink inside the three-sample window
costs one interval of quadratic approximation), and a sinusoid of frequency w has a
relative error of order (w T)^3 (1e-8 at 70 bpm and 1 kHz; a zero-order hold would give w T / 2,
3.7e-3). The acceleration returned is the model's own, (u - c e' - k e) / m, at the sample instant.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from common import jit, ordered
from common.config import Impedance


class ImpedanceState(NamedTuple):
    """State of a discrete impedance model: response e, e' and the last two input samples.

    A NamedTuple (immutable, and cheaper to build every period than a frozen dataclass).
    """

    e: np.ndarray  # (k,) response [m]
    e_dot: np.ndarray  # (k,) [m/s]
    u_prev: np.ndarray  # (k,) u_{k-1} [N]
    u_curr: np.ndarray  # (k,) u_k [N]


class ImpedanceOutput(NamedTuple):
    """Response position, velocity and acceleration at the current sample."""

    x: np.ndarray  # (k,) [m]
    v: np.ndarray  # (k,) [m/s]
    a: np.ndarray  # (k,) [m/s^2]


def _coefficients(m: float, c: float, k: float, dt: float) -> np.ndarray:
    """(2, 5) matrix [Ad | G0 G1 G2] of x_{k+1} = Ad x_k + G0 a + G1 b + G2 2c for u(s)=a+bs+cs^2."""
    aug = np.zeros((5, 5))
    aug[0, 1] = dt
    aug[1, 0] = -k / m * dt
    aug[1, 1] = -c / m * dt
    aug[1, 2] = dt / m
    aug[2, 3] = 1.0
    aug[3, 4] = 1.0
    return ordered.expm(aug)[:2, :]  # not scipy's: its products run on the BLAS (common.ordered)


def _floats(a: np.ndarray, k: int) -> list[float]:
    """A (k,) vector (or a scalar for every axis) as Python floats."""
    a = np.asarray(a, dtype=float)
    if a.shape != (k,):
        a = np.broadcast_to(a, (k,))
    return a.tolist()  # type: ignore[no-any-return]


class ImpedanceModel:
    """m e'' + c e' + k e = u on k_axes Cartesian axes, stepped at period dt (Eqs. 8-9)."""

    def __init__(self, params: Impedance, n_axes: int, dt: float) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0 s, got {dt}")
        self.params = params
        self.dt = dt
        self.n = n_axes
        self.m, self.c, self.k = params.arrays(n_axes)
        coef = np.stack(
            [
                _coefficients(mj, cj, kj, dt)
                for mj, cj, kj in zip(self.m, self.c, self.k, strict=True)
            ]
        )  # (k, 2, 5)
        # Quadratic through s = -1, 0, 1: u(s) = u_k + (u_{k+1}-u_{k-1})/2 s + (u_{k+1}-2u_k+u_{k-1})/2 s^2.
        # Fold that into weights on (e, e', u_{k-1}, u_k, u_{k+1}) for position and velocity.
        g0, g1, g2 = coef[:, :, 2], coef[:, :, 3], coef[:, :, 4]  # (k, 2) each; g2 multiplies 2c
        w_prev = -0.5 * g1 + g2
        w_curr = g0 - 2.0 * g2
        w_next = 0.5 * g1 + g2
        self._w = np.concatenate(
            [coef[:, :, :2], w_prev[:, :, None], w_curr[:, :, None], w_next[:, :, None]], axis=2
        )  # (k, 2, 5): row 0 -> e, row 1 -> e'
        # The same weights as Python floats, per axis (the step runs on floats: k <= 3).
        self._w_axes: list[tuple[tuple[float, ...], tuple[float, ...]]] = [
            (tuple(w[0].tolist()), tuple(w[1].tolist())) for w in self._w
        ]
        self._mck: list[tuple[float, float, float]] = list(
            zip(self.m.tolist(), self.c.tolist(), self.k.tolist(), strict=True)
        )
        self._mck_rows = np.ascontiguousarray([self.m, self.c, self.k])  # (3, k): the kernel's
        # advance_kernel's weights and m, c, k, for station kernels that call it themselves
        self.kernel_operands: tuple[np.ndarray, np.ndarray] = (self._w, self._mck_rows)
        self.compiled = jit.enabled()  # BHT_KERNELS (common.jit): advance_kernel or _advance
        if self.compiled:  # load (or compile) it now, not on the first control period
            self.advance_compiled(self.initial_state(), np.zeros(self.n))

    def initial_state(
        self, u0: np.ndarray | None = None, e0: np.ndarray | None = None
    ) -> ImpedanceState:
        """At rest at e0 (default 0) with input history u0 (default 0) on every past sample."""
        z = np.zeros(self.n)
        u = z if u0 is None else np.asarray(u0, dtype=float).reshape(self.n)
        e = z if e0 is None else np.asarray(e0, dtype=float).reshape(self.n)
        return ImpedanceState(e=e.copy(), e_dot=z.copy(), u_prev=u.copy(), u_curr=u.copy())

    def output(self, state: ImpedanceState) -> ImpedanceOutput:
        """Response at the state's sample, with the model's acceleration (u - c e' - k e) / m."""
        a = (state.u_curr - self.c * state.e_dot - self.k * state.e) / self.m
        return ImpedanceOutput(x=state.e, v=state.e_dot, a=a)

    def step(
        self, state: ImpedanceState, u_next: np.ndarray
    ) -> tuple[ImpedanceState, ImpedanceOutput]:
        """Advance one period to the sample where the input u_next (k,) was measured."""
        u_next = self._input(u_next)
        if self.compiled:
            ea, eda, aa = self.advance_compiled(state, u_next)
        else:
            e, ed, a = self._advance(state, u_next.tolist())
            ea, eda, aa = np.array(e), np.array(ed), np.array(a)
        new = ImpedanceState(e=ea, e_dot=eda, u_prev=state.u_curr, u_curr=u_next)
        return new, ImpedanceOutput(x=ea, v=eda, a=aa)

    def advance_compiled(
        self, state: ImpedanceState, u_next: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``_advance`` compiled (common.jit): e, e' and the acceleration as new (k,) arrays."""
        e, ed, a = np.empty(self.n), np.empty(self.n), np.empty(self.n)
        advance_kernel(self._w, self._mck_rows, state.e, state.e_dot, state.u_prev,
                        state.u_curr, u_next, e, ed, a)  # fmt: skip
        return e, ed, a

    def _input(self, u: np.ndarray) -> np.ndarray:
        """An input sample as a float (k,) array (a scalar is applied to every axis)."""
        u = np.asarray(u, dtype=float)
        return u if u.shape == (self.n,) else np.broadcast_to(u, (self.n,)).copy()

    def _advance(
        self, state: ImpedanceState, u_next: list[float]
    ) -> tuple[list[float], list[float], list[float]]:
        """e, e' and the acceleration (u - c e' - k e) / m at the next sample, as Python floats.

        Per axis ``e+ = w0 . (e, e', u_prev, u_curr, u_next)`` and ``e'+ = w1 . (...)``, summed
        left to right (the same operations, in the same order, as the array form).
        """
        e_new, ed_new, a_new = [], [], []
        for (w0, w1), (m, c, k), e, ed, up, uc, un in zip(
            self._w_axes,
            self._mck,
            state.e.tolist(),
            state.e_dot.tolist(),
            state.u_prev.tolist(),
            state.u_curr.tolist(),
            u_next,
            strict=True,
        ):
            x = w0[0] * e + w0[1] * ed + w0[2] * up + w0[3] * uc + w0[4] * un
            v = w1[0] * e + w1[1] * ed + w1[2] * up + w1[3] * uc + w1[4] * un
            e_new.append(x)
            ed_new.append(v)
            a_new.append((un - c * v - k * x) / m)
        return e_new, ed_new, a_new

    def frequency_response(self, omega: np.ndarray | float) -> np.ndarray:
        """Continuous-time E/U(j omega) = 1 / (k - m w^2 + j c w), shape (len(omega), k) [m/N]."""
        w = np.atleast_1d(np.asarray(omega, dtype=float))[:, None]
        return 1.0 / (self.k - self.m * w**2 + 1j * self.c * w)

    def discrete_frequency_response(self, omega: np.ndarray | float) -> np.ndarray:
        """E/U of the discretised model at z = exp(j w dt), shape (len(omega), k) [m/N]."""
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        z = np.exp(1j * w * self.dt)[:, None]  # (w, 1)
        W = self._w
        # e_{k+1} = a e_k + b e'_k + (p z^-1 + q + r z) u_k ; same for e' -> solve 2x2 per axis.
        out = np.empty((w.size, self.n), dtype=complex)
        for j in range(self.n):
            A = W[j, :, :2]
            B = W[j, :, 2][None, :] / z + W[j, :, 3][None, :] + W[j, :, 4][None, :] * z  # (w, 2)
            for i, zi in enumerate(z[:, 0]):
                out[i, j] = np.linalg.solve(zi * np.eye(2) - A, B[i])[0]
        return out


class SlaveImpedance:
    """Slave reference model (Eq. 8): m_s x~'' + c_s x~' + k_s x~ = -f_env, x~ = x_imp_s - k_p x_m.

    The response is x_imp_s = k_p x_m + x~ with velocity and acceleration k_p x_m' + x~',
    k_p x_m'' + x~''. x_m is the master position already mapped into the slave's workspace
    (the registration offset is applied by the caller).
    """

    def __init__(self, params: Impedance, k_p: float, n_axes: int, dt: float) -> None:
        self.model = ImpedanceModel(params, n_axes, dt)
        self.k_p = k_p

    def initial_state(self, f_env0: np.ndarray | None = None) -> ImpedanceState:
        return self.model.initial_state(
            None if f_env0 is None else -np.asarray(f_env0, dtype=float)
        )

    def step(
        self,
        state: ImpedanceState,
        f_env: np.ndarray,
        x_m: np.ndarray,
        v_m: np.ndarray,
        a_m: np.ndarray,
    ) -> tuple[ImpedanceState, ImpedanceOutput]:
        """One period of Eq. (8) driven by f_env (k,) [N]; returns x_imp_s, its rate and acceleration."""
        u = self.model._input(-np.asarray(f_env, dtype=float))
        if self.model.compiled:
            ea, eda, aa = self.model.advance_compiled(state, u)
            e, ed, a = ea.tolist(), eda.tolist(), aa.tolist()
        else:
            e, ed, a = self.model._advance(state, u.tolist())
            ea, eda = np.array(e), np.array(ed)
        new = ImpedanceState(e=ea, e_dot=eda, u_prev=state.u_curr, u_curr=u)
        kp = self.k_p
        x = [kp * xm + o for xm, o in zip(_floats(x_m, self.model.n), e, strict=True)]
        v = [kp * vm + o for vm, o in zip(_floats(v_m, self.model.n), ed, strict=True)]
        acc = [kp * am + o for am, o in zip(_floats(a_m, self.model.n), a, strict=True)]
        return new, ImpedanceOutput(x=np.array(x), v=np.array(v), a=np.array(acc))


class MasterImpedance:
    """Master reference model (Eq. 9): m_m x_imp_m'' + c_m x_imp_m' + k_m x_imp_m = f_sur - k_f f_env.

    x_imp_m is measured from the master's home (origin of the impedance spring).
    """

    def __init__(self, params: Impedance, k_f: float, n_axes: int, dt: float) -> None:
        self.model = ImpedanceModel(params, n_axes, dt)
        self.k_f = k_f

    def initial_state(self, x0: np.ndarray | None = None) -> ImpedanceState:
        return self.model.initial_state(e0=x0)

    def step(
        self, state: ImpedanceState, f_sur: np.ndarray, f_env: np.ndarray
    ) -> tuple[ImpedanceState, ImpedanceOutput]:
        """One period of Eq. (9) driven by f_sur and the reflected k_f f_env (k,) [N]."""
        u = np.asarray(f_sur, dtype=float) - self.k_f * np.asarray(f_env, dtype=float)
        return self.model.step(state, u)


# ---- compiled kernel (common.jit); the reference is ImpedanceModel._advance ---------------------


@jit.kernel
def advance_kernel(w, mck, e, ed, up, uc, un, x_new, v_new, a_new):  # type: ignore[no-untyped-def]
    """``ImpedanceModel._advance`` on arrays: w (k, 2, 5), mck (3, k) rows m, c, k, the rest
    (k,); e+, e'+ and the acceleration into x_new, v_new, a_new (k,)."""
    m, c, k = mck[0], mck[1], mck[2]
    for j in range(e.shape[0]):
        x = w[j, 0, 0] * e[j] + w[j, 0, 1] * ed[j] + w[j, 0, 2] * up[j] + w[j, 0, 3] * uc[j]
        x += w[j, 0, 4] * un[j]
        v = w[j, 1, 0] * e[j] + w[j, 1, 1] * ed[j] + w[j, 1, 2] * up[j] + w[j, 1, 3] * uc[j]
        v += w[j, 1, 4] * un[j]
        x_new[j], v_new[j] = x, v
        a_new[j] = (un[j] - c[j] * v - k[j] * x) / m[j]
