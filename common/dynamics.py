"""Rigid-body dynamics of the master and slave arms, Eqs. (1)-(7) of Sharifi et al. (2018).

Joint space, Eqs. (1)-(2) (left-hand side)::

    M(q) qdd + C(q, qd) qd + G(q) + F(qd)

Cartesian (end-effector) space, Eqs. (3)-(4), related to joint space by Eq. (6)::

    M_x = J^-T M J^-1                     G_x = J^-T G
    C_x = J^-T (C - M J^-1 J_dot) J^-1    F_x = J^-T F

Property 1, Eq. (7): ``M psi1 + C(q, qd) psi2 + G + F(qd) = Y(q, qd, psi1, psi2) beta``.
Property 2: ``M_dot - 2 C`` and ``M_x_dot - 2 C_x`` are skew-symmetric (Christoffel C).

Everything is computed by Pinocchio 4.1 on a model built from an MJCF file; this module is the only
place in ``common/`` that imports Pinocchio.  SI units throughout: q in rad, qd in rad/s, torques
in N m, task positions in m (linear axes) or rad (angular axes), task forces in N or N m.

Conventions
-----------
* Task axes index the 6-D spatial velocity ``[vx, vy, vz, wx, wy, wz]`` of the end-effector frame
  expressed in the world frame at the frame origin (Pinocchio ``LOCAL_WORLD_ALIGNED``).  A MuJoCo
  site becomes a Pinocchio frame with the same name and placement, so the same site is meant.
* For linear axes the task position is the world position of the frame.  For angular axes it is
  the rotation vector ``log3(R)`` of the frame orientation; its derivative equals the world angular
  velocity only to first order around R = I (fine for the 6/7-DOF cost benchmarks, not for large
  rotations).
* Friction, per joint: ``F(qd) = fv * qd + fc * tanh(qd / V_EPS_RAD_S)`` (viscous plus smoothed
  Coulomb), identical in ``friction`` and in the friction columns of the regressor.
* Parameter vector ``beta`` (length ``n_params = 10 * n_bodies + 2 * n``): for each moving body
  (one per joint; jointless MJCF bodies are merged into their parent by Pinocchio) the 10 values
  ``[m, m c_x, m c_y, m c_z, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` about the joint frame, in joint order,
  then ``fv`` (n), then ``fc`` (n).  Only a linear combination of ``beta`` is identifiable (e.g.
  the parameters of the slave's first body that act only through the z axis); adaptation needs
  no identifiability, only the linear parameterisation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from operator import mul
from pathlib import Path
from typing import Final, NamedTuple

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from common import jit, ordered
from common.errors import ConfigError, DynamicsError, SingularJacobianError

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike

V_EPS_RAD_S: Final[float] = 1e-3
"""Velocity scale of the smoothed Coulomb friction ``fc * tanh(qd / V_EPS_RAD_S)``, rad/s."""

SIGMA_MIN: Final[float] = 1e-2
"""Default singularity threshold on the smallest singular value of the task Jacobian (m/rad for
linear rows, rad/rad for angular rows).  For the slave arm it is reached at an elbow angle of
about 0.08 rad (4.6 degrees) from the stretched configuration."""

_N_INERTIAL: Final[int] = 10  # dynamic parameters per body

_FRO_MARGIN: Final[float] = 1.0 - 1e-9
"""Slack on the fast path's test ``||J^-1||_F^2 sigma_min^2 <= 1`` of ``task_inverse``, so that
round-off in ``||J^-1||_F`` cannot accept a J the SVD would reject (that would need the bound to
be tight to 1e-9, i.e. cond(J) above about 3e4 at the threshold)."""


@dataclass(frozen=True, eq=False)
class CartesianDynamics:
    """End-effector dynamics matrices of Eqs. (3)-(4), computed from joint space by Eq. (6).

    Attributes:
        M_x: task-space inertia ``J^-T M J^-1``, (k, k), kg (linear) / kg m^2 (angular).
        C_x: task-space Coriolis/centrifugal matrix ``J^-T (C - M J^-1 J_dot) J^-1``, (k, k).
        G_x: task-space gravity force ``J^-T G``, (k,), N.
        F_x: task-space friction force ``J^-T F(qd)``, (k,), N.
        J: task Jacobian, (k, n).
        J_dot: its time derivative, (k, n).
    """

    M_x: FloatArray  # (k,k)
    C_x: FloatArray  # (k,k)
    G_x: FloatArray  # (k,)
    F_x: FloatArray  # (k,)
    J: FloatArray  # (k,n)
    J_dot: FloatArray  # (k,n)


class TaskKinematics(NamedTuple):
    """Task-space kinematics from one forward pass (a tuple ``(x, x_dot, J, J_dot)``).

    Attributes:
        x: task position, (k,), m (linear axes) or rad (rotation vector, angular axes).
        x_dot: task velocity ``J qd``, (k,), m/s or rad/s (world angular velocity).
        J: task Jacobian, (k, n).
        J_dot: its time derivative, (k, n).
    """

    x: FloatArray  # (k,)
    x_dot: FloatArray  # (k,)
    J: FloatArray  # (k,n)
    J_dot: FloatArray  # (k,n)


def _vec(a: ArrayLike) -> FloatArray:
    return np.asarray(a, dtype=np.float64)


def _floats(a: ArrayLike | Sequence[float]) -> list[float]:
    """A vector as a list of Python floats (the cheap form for n <= 7 element-wise algebra);
    a list is taken as it is."""
    if type(a) is list:
        return a
    return np.asarray(a, dtype=np.float64).reshape(-1).tolist()  # type: ignore[no-any-return]


class RobotDynamics:
    """Joint- and task-space dynamics of one serial arm (Eqs. (1)-(7)) on a cached Pinocchio model.

    Attributes:
        model: the Pinocchio model (pure rigid body: no armature, damping or friction).
        n: number of joints.
        k: number of task dimensions, ``len(task_axes)``.
        n_bodies: number of moving bodies (one per joint).
        n_params: length of ``beta``, ``10 * n_bodies + 2 * n``.
        task_axes: rows of the 6-D world-aligned spatial velocity used as task space.
        damping: maximum damping of the damped least-squares inverse near a singularity
            (0: raise ``SingularJacobianError`` instead).
        sigma_min: singularity threshold on the smallest singular value of J.
    """

    def __init__(
        self,
        model: pin.Model,
        ee_frame: str,
        task_axes: Sequence[int],
        damping: float = 0.0,
        sigma_min: float = SIGMA_MIN,
    ) -> None:
        """Wrap a Pinocchio model whose joints are all 1-DOF (hinges), gravity already set.

        Raises:
            ConfigError: unknown frame, bad task axes, negative damping or non-1-DOF joints.
        """
        if not (model.nq == model.nv == model.njoints - 1):
            raise ConfigError(
                f"model {model.name!r}: every joint must be 1-DOF (hinge); got nq={model.nq}, "
                f"nv={model.nv}, joints={model.njoints - 1}"
            )
        if not model.existFrame(ee_frame):
            names = [f.name for f in model.frames]
            raise ConfigError(f"ee_frame {ee_frame!r} not in model; frames are {names}")
        axes = tuple(int(a) for a in task_axes)
        if not axes or len(set(axes)) != len(axes) or not all(0 <= a < 6 for a in axes):
            raise ConfigError(f"task_axes {task_axes!r}: need distinct values in 0..5")
        if damping < 0.0 or sigma_min <= 0.0:
            raise ConfigError(
                f"damping={damping} must be >= 0 and sigma_min={sigma_min} must be > 0"
            )
        self.model: pin.Model = model
        self._data: pin.Data = model.createData()
        self._fid: int = model.getFrameId(ee_frame)
        self.ee_frame: str = ee_frame
        self.task_axes: tuple[int, ...] = axes
        self._rows = np.array(axes, dtype=np.intp)
        # Task rows as a slice when they are contiguous (a view, cheaper than fancy indexing).
        contiguous = axes == tuple(range(axes[0], axes[0] + len(axes)))
        self._sel: slice | npt.NDArray[np.intp] = (
            slice(axes[0], axes[0] + len(axes)) if contiguous else self._rows
        )
        self._linear_only: bool = all(a < 3 for a in axes)
        self.n: int = model.nv
        self.k: int = len(axes)
        self.n_bodies: int = model.njoints - 1
        self.n_params: int = _N_INERTIAL * self.n_bodies + 2 * self.n
        self.damping: float = float(damping)
        self.sigma_min: float = float(sigma_min)
        self._sigma_min2: float = self.sigma_min**2
        self._sigma_min4: float = self._sigma_min2**2
        self._zeros: FloatArray = np.zeros(self.n)
        nb = _N_INERTIAL * self.n_bodies
        diag = np.arange(self.n)
        fv_flat = diag * self.n_params + nb + diag  # flat index of Y[i, nb + i]
        # Flat indices of the friction diagonals Y[i, nb + i] (fv) then Y[i, nb + n + i] (fc).
        self._fric_flat: npt.NDArray[np.intp] = np.concatenate((fv_flat, fv_flat + self.n))
        self._Y: FloatArray = np.zeros((self.n, self.n_params))  # regressor_scratch's buffer
        self._Y_inertial: FloatArray = self._Y[:, :nb]
        self._Y_flat: FloatArray = self._Y.reshape(-1)
        self._w1, self._w2 = np.zeros(self.n), np.zeros(self.n)  # the compiled path's scratch
        self._compiled = jit.enabled()  # BHT_KERNELS (common.jit), for the products of kinematics
        # The same arm without gravity, for the velocity half of the regressor's polarisation.
        self._model0: pin.Model = pin.Model(model)
        self._model0.gravity.linear = np.zeros(3)
        self._data0: pin.Data = self._model0.createData()

    @classmethod
    def from_mjcf(
        cls,
        path: str | Path,
        ee_frame: str,
        task_axes: Sequence[int],
        gravity: Sequence[float] = (0.0, 0.0, -9.81),
        damping: float = 0.0,
        sigma_min: float = SIGMA_MIN,
    ) -> RobotDynamics:
        """Build from an MJCF file (Pinocchio ignores the MJCF gravity option, so pass it here).

        Args:
            path: MJCF file.
            ee_frame: end-effector frame, i.e. a site name of the MJCF.
            task_axes: indices into ``[vx, vy, vz, wx, wy, wz]`` (world-aligned).
            gravity: gravity acceleration in the world frame, m/s^2.
            damping: maximum damped-least-squares damping near singularities (see
                ``task_inverse``); 0 raises ``SingularJacobianError`` there instead.
            sigma_min: singularity threshold on the smallest singular value of J.
        """
        model = pin.buildModelFromMJCF(str(path))
        model.gravity.linear = _vec(gravity)
        return cls(model, ee_frame, task_axes, damping=damping, sigma_min=sigma_min)

    # ---- joint space, Eqs. (1)-(2) -------------------------------------------------------

    def mass(self, q: ArrayLike) -> FloatArray:
        """Joint-space inertia matrix M(q), (n, n), symmetric positive definite (CRBA)."""
        return pin.crba(self.model, self._data, _vec(q))  # (n,n)

    def coriolis(self, q: ArrayLike, v: ArrayLike) -> FloatArray:
        """Coriolis/centrifugal matrix C(q, qd), (n, n), from Christoffel symbols.

        Christoffel-consistent: ``M_dot = C + C^T``, so ``M_dot - 2C`` is skew (Property 2).
        """
        return pin.computeCoriolisMatrix(self.model, self._data, _vec(q), _vec(v))  # (n,n)

    def gravity(self, q: ArrayLike) -> FloatArray:
        """Gravity torque G(q), (n,), N m."""
        return pin.computeGeneralizedGravity(self.model, self._data, _vec(q))  # (n,)

    def friction(self, v: ArrayLike, fv: ArrayLike, fc: ArrayLike) -> FloatArray:
        """Friction torque ``F(qd) = fv qd + fc tanh(qd / V_EPS_RAD_S)``, (n,), N m.

        Args:
            v: joint velocity qd, (n,), rad/s.
            fv: viscous coefficients, scalar or (n,), N m s/rad.
            fc: Coulomb levels, scalar or (n,), N m.
        """
        qd = _vec(v)
        return _vec(fv) * qd + _vec(fc) * np.tanh(qd / V_EPS_RAD_S)  # (n,)

    def inverse_dynamics(
        self,
        q: ArrayLike,
        v: ArrayLike,
        a: ArrayLike,
        fv: ArrayLike | None = None,
        fc: ArrayLike | None = None,
    ) -> FloatArray:
        """Left side of Eqs. (1)-(2): ``M a + C qd + G + F(qd)`` (RNEA plus friction), (n,), N m."""
        tau = pin.rnea(self.model, self._data, _vec(q), _vec(v), _vec(a))
        if fv is not None or fc is not None:
            tau = tau + self.friction(v, 0.0 if fv is None else fv, 0.0 if fc is None else fc)
        return tau  # (n,)

    # ---- task-space kinematics ------------------------------------------------------------

    def _task_x(self, oMf: pin.SE3) -> FloatArray:
        # oMf.translation is a view into Pinocchio's memory: index with the row array (a copy).
        if self._linear_only:
            return oMf.translation[self._rows]
        x6 = np.concatenate((oMf.translation, pin.log3(oMf.rotation)))
        return x6[self._rows]  # (k,)

    def task_position(self, q: ArrayLike) -> FloatArray:
        """Task position x(q), (k,): frame position (m) on linear axes, ``log3(R)`` (rad) on
        angular axes (first-order valid, see module docstring)."""
        pin.framesForwardKinematics(self.model, self._data, _vec(q))
        return self._task_x(self._data.oMf[self._fid])

    def jacobian(self, q: ArrayLike) -> FloatArray:
        """Task Jacobian J(q), (k, n): the task rows of the LOCAL_WORLD_ALIGNED frame Jacobian."""
        J6 = pin.computeFrameJacobian(
            self.model, self._data, _vec(q), self._fid, pin.LOCAL_WORLD_ALIGNED
        )
        return J6[self._sel]  # (k,n)

    def jacobian_dot(self, q: ArrayLike, v: ArrayLike) -> FloatArray:
        """Time derivative J_dot(q, qd) of the task Jacobian, (k, n), 1/s times J's units."""
        pin.computeJointJacobiansTimeVariation(self.model, self._data, _vec(q), _vec(v))
        pin.updateFramePlacement(self.model, self._data, self._fid)
        dJ6 = pin.getFrameJacobianTimeVariation(
            self.model, self._data, self._fid, pin.LOCAL_WORLD_ALIGNED
        )
        return dJ6[self._sel]  # (k,n)

    def kinematics(self, q: ArrayLike, v: ArrayLike) -> TaskKinematics:
        """x, x_dot = J qd, J and J_dot from a single forward-kinematics pass."""
        vv = _vec(v)
        xf, J6, dJ6 = self.frame_jacobians(_vec(q), vv)
        J, dJ = J6[self._sel], dJ6[self._sel]  # (k,n)
        if self._compiled:  # x_dot = J qd in common.ordered's order (not the BLAS's)
            xd = np.empty(self.k)
            ordered.matvec_k(J, vv, xd)
        else:
            xd = np.array(ordered.matvec(J, vv))
        return TaskKinematics(xf[self._rows], xd, J, dJ)  # xf: a view, indexed into a copy

    @property
    def linear_only(self) -> bool:
        """True when every task axis is a linear one (x is the frame's translation alone)."""
        return self._linear_only

    @property
    def task_rows(self) -> npt.NDArray[np.intp]:
        """The task axes as row indices into the 6-D frame quantities, (k,)."""
        return self._rows

    def frame_jacobians(
        self, q: FloatArray, v: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The arrays ``kinematics`` takes its task rows from, from the same single pass: the
        frame's position, (3,) world translation with linear task axes only (a view into
        Pinocchio's data, valid until the next call), else (6,) with ``log3(R)`` after it, and
        its LOCAL_WORLD_ALIGNED Jacobian and Jacobian time variation (6, n); ``task_rows`` index
        all three. For compiled callers that select the rows themselves (``common.braic``); q
        and v float64 arrays."""
        m, d, fid = self.model, self._data, self._fid
        pin.computeJointJacobiansTimeVariation(m, d, q, v)
        oMf = pin.updateFramePlacement(m, d, fid)
        J6 = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        dJ6 = pin.getFrameJacobianTimeVariation(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        if self._linear_only:
            return oMf.translation, J6, dJ6
        return np.concatenate((oMf.translation, pin.log3(oMf.rotation))), J6, dJ6

    def torque_regressors(
        self, q: FloatArray, w1: FloatArray, psi1: FloatArray, w2: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Pinocchio's two torque regressors of ``regressor``'s polarisation, ``Y(q, w1, psi1)``
        and ``Y(q, w2, 0)`` without gravity (each (n, n_inertial), valid until the next call);
        for compiled callers that assemble Y themselves (``common.braic``, with
        ``assemble_regressor_kernel``)."""
        Ya = pin.computeJointTorqueRegressor(self.model, self._data, q, w1, psi1)
        return Ya, pin.computeJointTorqueRegressor(self._model0, self._data0, q, w2, self._zeros)

    @property
    def n_inertial(self) -> int:
        """The number of inertial parameters (10 per body), the first columns of Y."""
        return _N_INERTIAL * self.n_bodies

    @property
    def inverse_bounds(self) -> tuple[float, float]:
        """(sigma_min^2, sigma_min^4): the bounds ``task_inverse_kernel`` takes."""
        return self._sigma_min2, self._sigma_min4

    def task_inverse(self, J: ArrayLike) -> FloatArray:
        """Inverse of the task Jacobian used for ``J^-1`` in Eq. (6), (n, k).

        With the SVD ``J = U diag(s) V^T``:

        * ``s_min >= sigma_min``: ``V diag(1/s) U^T`` -- the exact inverse when J is square, the
          right pseudo-inverse ``J^T (J J^T)^-1`` when ``k < n`` (redundant arm).
        * ``s_min < sigma_min`` and ``damping == 0``: raise ``SingularJacobianError``.
        * ``s_min < sigma_min`` and ``damping > 0``: damped least squares
          ``V diag(s / (s^2 + lam^2)) U^T`` with the variable damping
          ``lam^2 = damping^2 (1 - (s_min / sigma_min)^2)`` (Chiaverini 1994), which is continuous
          at the threshold and equals ``damping`` at the singularity.  Always finite.

        Fast paths (same result up to round-off, no SVD): a square J whose inverse satisfies
        ``||J^-1||_F <= 1 / sigma_min`` has ``s_min = 1 / ||J^-1||_2 >= 1 / ||J^-1||_F >=
        sigma_min``, so its exact inverse is the answer; it is computed in closed form (adjugate
        over determinant) for n <= 3.  Any other J with k <= n whose ``A = J J^T`` satisfies
        ``||A^-1||_F <= 1 / sigma_min^2`` has ``s_min^2 = 1 / ||A^-1||_2 >= sigma_min^2``, and
        its right pseudo-inverse ``J^T A^-1`` (the inverse when J is square) is computed with A's
        Cholesky factor (``_regular_pinv``, every sum in common.ordered's order: LAPACK's LU and
        SVD sum in the order of the machine's BLAS kernel).
        Anything else -- a J near the threshold, NaN or inf -- takes the SVD path above.

        Raises:
            SingularJacobianError: near-singular J with ``damping == 0``.
            DynamicsError: J holds NaN or inf.
        """
        Jm = _vec(J)
        if Jm.ndim == 2 and Jm.shape[0] == Jm.shape[1] <= 3:
            rows = self._regular_inverse_small(Jm.tolist())
            if rows is not None:
                return np.array(rows)  # (n,k)
        elif Jm.ndim == 2 and Jm.shape[0] <= Jm.shape[1]:
            pinv = _regular_pinv(Jm.tolist(), self._sigma_min4)
            if pinv is not None:
                return np.array(pinv)  # (n,k)
        return self._svd_inverse(Jm)

    def task_inverse_rows(self, J: ArrayLike | list[list[float]]) -> list[list[float]]:
        """``task_inverse(J)`` as a list of n rows of k Python floats.

        For callers that do their small-vector algebra on floats (``common.braic``); J may be
        given as a list of rows of floats too.  On the closed-form fast path of
        ``task_inverse`` (square J, n <= 3) no array is built at all.
        """
        rows = J if type(J) is list else _vec(J).tolist()
        if len(rows) <= 3 and all(len(r) == len(rows) for r in rows):
            inv = self._regular_inverse_small(rows)
            if inv is not None:
                return inv
        out: list[list[float]] = self.task_inverse(np.array(rows, dtype=np.float64)).tolist()
        return out

    def task_inverse_compiled(self, J: FloatArray) -> FloatArray:
        """``task_inverse(J)`` with its fast paths compiled (common.jit, ``task_inverse_kernel``):
        the same adjugate over determinant and bound as ``_regular_inverse_small`` (square,
        n <= 3), the same Cholesky pseudo-inverse as ``_regular_pinv`` (any other k <= n); the
        SVD where they refuse J, as ``task_inverse``."""
        if J.shape[0] <= J.shape[1]:
            Ji = np.empty((self.n, self.k))  # a new array: the caller may keep it
            if task_inverse_kernel(J, self._sigma_min2, self._sigma_min4, Ji):
                return Ji  # (n,k)
        return self._svd_inverse(J)

    def _regular_inverse_small(self, J: list[list[float]]) -> list[list[float]] | None:
        """Closed-form inverse of a 1x1, 2x2 or 3x3 J when ``||J^-1||_F <= 1 / sigma_min``.

        Adjugate over determinant.  None when that bound fails or the determinant is 0, NaN or
        inf (NaN or inf entries always give a non-finite determinant or adjugate), so the caller
        falls back to the SVD.
        """
        if len(J) == 3:
            (a, b, c), (d, e, f), (g, h, i) = J
            A, B, C = e * i - f * h, f * g - d * i, d * h - e * g  # cofactors of row 0
            adj = [A, c * h - b * i, b * f - c * e, B, a * i - c * g, c * d - a * f]
            adj += [C, b * g - a * h, a * e - b * d]
            det = a * A + b * B + c * C
        elif len(J) == 2:
            (a, b), (c, d) = J
            adj = [d, -b, -c, a]
            det = a * d - b * c
        else:
            adj = [1.0]
            det = J[0][0]
        det2 = det * det
        if det2 == 0.0 or not math.isfinite(det2):  # det 0, NaN, inf, or so small det^2 underflows
            return None
        fro2 = ordered.total(map(mul, adj, adj)) / det2  # ||J^-1||_F^2
        if not fro2 * self._sigma_min2 <= _FRO_MARGIN:  # NaN-safe: NaN fails
            return None
        k = len(J)
        inv = [x / det for x in adj]
        return [inv[r : r + k] for r in range(0, k * k, k)]

    def _svd_inverse(self, Jm: FloatArray) -> FloatArray:
        """The SVD-based inverse (or damped inverse) that defines ``task_inverse``."""
        if not np.isfinite(Jm).all():
            raise DynamicsError("task Jacobian holds NaN or inf (check q and qd)")
        U, s, Vt = np.linalg.svd(Jm, full_matrices=False)  # (k,r) (r,) (r,n)
        s_min = float(s[-1])
        if s_min >= self.sigma_min:
            return (Vt.T / s) @ U.T  # (n,k)
        if self.damping == 0.0:
            raise SingularJacobianError(
                f"task Jacobian of {self.ee_frame!r} near singular: smallest singular value "
                f"{s_min:.3g} < sigma_min={self.sigma_min:.3g}; use damping > 0 for a damped "
                "least-squares inverse"
            )
        lam2 = self.damping**2 * (1.0 - (s_min / self.sigma_min) ** 2)
        return (Vt.T * (s / (s * s + lam2))) @ U.T  # (n,k)

    # ---- task space, Eq. (6) ---------------------------------------------------------------

    def cartesian(
        self,
        q: ArrayLike,
        v: ArrayLike,
        fv: ArrayLike | None = None,
        fc: ArrayLike | None = None,
    ) -> CartesianDynamics:
        """End-effector dynamics of Eqs. (3)-(4) via Eq. (6).

        ``M_x = J^-T M J^-1``, ``C_x = J^-T (C - M J^-1 J_dot) J^-1``, ``G_x = J^-T G``,
        ``F_x = J^-T F(qd)``, with ``J^-1`` from ``task_inverse`` (for a redundant arm this is
        the pseudo-inverse, and M_x is then not the dynamically consistent ``(J M^-1 J^T)^-1``).
        Friction is zero when fv and fc are both None.
        """
        qv, vv = _vec(q), _vec(v)
        kin = self.kinematics(qv, vv)
        M = self.mass(qv)
        C = self.coriolis(qv, vv)
        G = self.gravity(qv)
        Ji = self.task_inverse(kin.J)  # (n,k)
        JiT = Ji.T  # (k,n)
        M_x = JiT @ M @ Ji
        C_x = JiT @ (C - M @ Ji @ kin.J_dot) @ Ji
        G_x = JiT @ G
        if fv is None and fc is None:
            F_x = np.zeros(self.k)
        else:
            F = self.friction(vv, 0.0 if fv is None else fv, 0.0 if fc is None else fc)
            F_x = JiT @ F
        return CartesianDynamics(M_x=M_x, C_x=C_x, G_x=G_x, F_x=F_x, J=kin.J, J_dot=kin.J_dot)

    # ---- linear parameterisation, Property 1 / Eq. (7) -------------------------------------

    def regressor(self, q: ArrayLike, v: ArrayLike, psi1: ArrayLike, psi2: ArrayLike) -> FloatArray:
        """Regressor Y(q, qd, psi1, psi2) of Eq. (7), (n, n_params).

        ``Y beta = M(q) psi1 + C(q, qd) psi2 + G(q) + F(qd)``.  Pinocchio's joint-torque regressor
        ``Y_p(q, v, a)`` gives ``M a + C(q, v) v + G``; since ``C(q, v) w`` is a symmetric bilinear
        form in (v, w) for the Christoffel C, polarisation gives the exact identity

            ``Y = Y_p(q, (qd + psi2) / 2, psi1) - Y_p0(q, (qd - psi2) / 2, 0)``

        with ``Y_p0`` the same regressor without gravity (a copy of the model with zero gravity),
        so that gravity appears once and the velocity parts give
        ``1/4 [C(qd + psi2) (qd + psi2) - C(qd - psi2) (qd - psi2)] = C(qd) psi2``; followed by the
        friction columns ``diag(qd)`` and ``diag(tanh(qd / V_EPS_RAD_S))``.
        """
        Y = np.zeros((self.n, self.n_params))
        self._fill_regressor(Y[:, : _N_INERTIAL * self.n_bodies], Y.reshape(-1), q, v, psi1, psi2)
        return Y

    def regressor_scratch(
        self, q: ArrayLike, v: ArrayLike, psi1: Sequence[float], psi2: Sequence[float]
    ) -> FloatArray:
        """``regressor(q, v, psi1, psi2)`` in a buffer owned by this object, (n, n_params).

        For the control loop (``common.braic``): no allocation, psi1 and psi2 may be lists of
        floats.  The buffer is overwritten by the next call, like Pinocchio's data: use it
        before then, and do not keep or modify it.
        """
        self._fill_regressor(self._Y_inertial, self._Y_flat, q, v, psi1, psi2)
        return self._Y

    def warm_kernels(self) -> None:
        """Call the compiled kernels of this module once (their first call loads or compiles)."""
        J = np.eye(self.n)
        task_inverse_kernel(
            J[: self.k], self._sigma_min2, self._sigma_min4, np.zeros((self.n, self.k))
        )
        ordered.matvec_k(J[: self.k], self._zeros, np.zeros(self.k))
        polarisation_kernel(self._zeros, self._zeros, self._w1, self._w2)
        assemble_regressor_kernel(self._Y, self._Y, self._zeros, 0, np.zeros_like(self._Y))

    def regressor_scratch_compiled(
        self, q: FloatArray, v: FloatArray, psi1: FloatArray, psi2: FloatArray
    ) -> FloatArray:
        """``regressor_scratch`` with the arithmetic around the two Pinocchio calls compiled
        (common.jit): the polarisation velocities, ``Ya - Yb`` and the friction columns."""
        w1, w2 = self._w1, self._w2  # scratch: Pinocchio reads them before it returns
        polarisation_kernel(v, psi2, w1, w2)
        Ya, Yb = self.torque_regressors(q, w1, psi1, w2)
        assemble_regressor_kernel(Ya, Yb, v, self.n_inertial, self._Y)
        return self._Y

    def _fill_regressor(
        self,
        Y_inertial: FloatArray,
        Y_flat: FloatArray,
        q: ArrayLike,
        v: ArrayLike,
        psi1: ArrayLike | Sequence[float],
        psi2: ArrayLike | Sequence[float],
    ) -> None:
        """Write Y (see ``regressor``) through two views of one C-contiguous (n, n_params) array
        whose friction block is zero off its diagonal: its inertial columns and its flat form."""
        vl = _floats(v)
        w1, w2, fric = [], [], list(vl)  # (qd + psi2) / 2, (qd - psi2) / 2, [qd, tanh(qd / eps)]
        for a, b in zip(vl, _floats(psi2), strict=True):
            w1.append((a + b) * 0.5)
            w2.append((a - b) * 0.5)
            fric.append(math.tanh(a / V_EPS_RAD_S))
        qv = _vec(q)
        Ya = pin.computeJointTorqueRegressor(self.model, self._data, qv, np.array(w1), _vec(psi1))
        Yb = pin.computeJointTorqueRegressor(
            self._model0, self._data0, qv, np.array(w2), self._zeros
        )
        np.subtract(Ya, Yb, out=Y_inertial)
        Y_flat[self._fric_flat] = fric

    def parameters(self, fv: ArrayLike | None = None, fc: ArrayLike | None = None) -> FloatArray:
        """Parameter vector beta of the loaded model, (n_params,), in the regressor's order.

        Per body (joint order) Pinocchio's ``Inertia.toDynamicParameters()``:
        ``[m, m c (3), Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` about the joint frame (kg, kg m, kg m^2);
        then the viscous ``fv`` (n, N m s/rad) and Coulomb ``fc`` (n, N m) coefficients,
        default 0.
        """
        inertial = [self.model.inertias[j].toDynamicParameters() for j in range(1, self.n + 1)]
        fric = np.zeros(2 * self.n)
        if fv is not None:
            fric[: self.n] = _vec(fv)
        if fc is not None:
            fric[self.n :] = _vec(fc)
        return np.concatenate([*inertial, fric])  # (n_params,)

    def with_parameter_error(
        self,
        rng: np.random.Generator,
        rel: float,
        fv: ArrayLike | None = None,
        fc: ArrayLike | None = None,
    ) -> FloatArray:
        """beta with a physically consistent per-body error, for simulated model mismatch.

        Each body's 10 inertial parameters (mass, first moment, inertia) are scaled by the same
        factor ``1 + u``, ``u ~ U(-rel, rel)``: the body keeps its COM and stays physically
        valid (positive mass, positive-definite inertia).  Friction entries are fv, fc as given.

        Raises:
            ConfigError: rel outside [0, 1).
        """
        if not 0.0 <= rel < 1.0:
            raise ConfigError(f"rel={rel}: the relative parameter error must be in [0, 1)")
        beta = self.parameters(fv, fc)
        factors = 1.0 + rng.uniform(-rel, rel, self.n_bodies)
        beta[: _N_INERTIAL * self.n_bodies] *= np.repeat(factors, _N_INERTIAL)
        return beta


def _regular_pinv(J: list[list[float]], sigma_min4: float) -> list[list[float]] | None:
    """``J^T (J J^T)^-1`` of a (k, n) J, k < n, as n rows of k floats, when ``||(J J^T)^-1||_F^2
    sigma_min^4 <= 1`` (``task_inverse``'s redundant fast path); None when that bound fails or
    ``J J^T`` is not numerically positive definite (NaN and inf included), so the caller takes
    the SVD. A = J J^T, its Cholesky factor L, L^-1, A^-1 = L^-T L^-1, then J^T A^-1, each sum in
    common.ordered's order; ``_pinv_kernel`` is the same, compiled."""
    k, n = len(J), len(J[0])
    A = [[0.0] * k for _ in range(k)]
    for i in range(k):
        for j in range(i + 1):
            A[i][j] = ordered.dot(J[i], J[j])
    L = [[0.0] * k for _ in range(k)]
    for j in range(k):
        s = A[j][j]
        for p in range(j):
            s -= L[j][p] * L[j][p]
        if not s > 0.0:  # NaN fails too
            return None
        d = math.sqrt(s)
        L[j][j] = d
        for i in range(j + 1, k):
            s = A[i][j]
            for p in range(j):
                s -= L[i][p] * L[j][p]
            L[i][j] = s / d
    Li = [[0.0] * k for _ in range(k)]  # L^-1, lower triangular
    for j in range(k):
        Li[j][j] = 1.0 / L[j][j]
        for i in range(j + 1, k):
            s = -(L[i][j] * Li[j][j])
            for p in range(j + 1, i):
                s -= L[i][p] * Li[p][j]
            Li[i][j] = s / L[i][i]
    Ai = [[0.0] * k for _ in range(k)]
    fro2 = 0.0
    for i in range(k):
        for j in range(k):
            m = max(i, j)
            s = Li[m][i] * Li[m][j]
            for p in range(m + 1, k):
                s += Li[p][i] * Li[p][j]
            Ai[i][j] = s
            fro2 += s * s
    if not fro2 * sigma_min4 <= _FRO_MARGIN:  # NaN-safe: NaN fails
        return None
    out = [[0.0] * k for _ in range(n)]
    for c in range(n):
        for j in range(k):
            s = J[0][c] * Ai[0][j]
            for i in range(1, k):
                s += J[i][c] * Ai[i][j]
            out[c][j] = s
    return out


# ---- compiled kernels (common.jit); their references are the methods above ---------------------


@jit.kernel
def _pinv_kernel(J, sigma_min4, out):  # type: ignore[no-untyped-def]
    """``_regular_pinv`` on a (k, n) array with the same operations in the same order: True
    with J^T (J J^T)^-1 written to out (n, k), or False."""
    k, n = J.shape
    A = np.zeros((k, k))
    for i in range(k):
        for j in range(i + 1):
            s = J[i, 0] * J[j, 0]
            for c in range(1, n):
                s += J[i, c] * J[j, c]
            A[i, j] = s
    L = np.zeros((k, k))
    for j in range(k):
        s = A[j, j]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, k):
            s = A[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            L[i, j] = s / d
    Li = np.zeros((k, k))
    for j in range(k):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, k):
            s = -(L[i, j] * Li[j, j])
            for p in range(j + 1, i):
                s -= L[i, p] * Li[p, j]
            Li[i, j] = s / L[i, i]
    Ai = np.empty((k, k))
    fro2 = 0.0
    for i in range(k):
        for j in range(k):
            m = max(i, j)
            s = Li[m, i] * Li[m, j]
            for p in range(m + 1, k):
                s += Li[p, i] * Li[p, j]
            Ai[i, j] = s
            fro2 += s * s
    if not fro2 * sigma_min4 <= _FRO_MARGIN:
        return False
    for c in range(n):
        for j in range(k):
            s = J[0, c] * Ai[0, j]
            for i in range(1, k):
                s += J[i, c] * Ai[i, j]
            out[c, j] = s
    return True


@jit.kernel
def _inverse_small_kernel(J, sigma_min2, inv):  # type: ignore[no-untyped-def]
    """``RobotDynamics._regular_inverse_small`` on a (k, k) array, k <= 3, with the same
    operations in the same order: True with the inverse written to inv (k, k), or False."""
    k = J.shape[0]
    adj = np.empty(k * k)
    if k == 3:
        a, b, c = J[0, 0], J[0, 1], J[0, 2]
        d, e, f = J[1, 0], J[1, 1], J[1, 2]
        g, h, i = J[2, 0], J[2, 1], J[2, 2]
        A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
        adj[0], adj[1], adj[2] = A, c * h - b * i, b * f - c * e
        adj[3], adj[4], adj[5] = B, a * i - c * g, c * d - a * f
        adj[6], adj[7], adj[8] = C, b * g - a * h, a * e - b * d
        det = a * A + b * B + c * C
    elif k == 2:
        a, b, c, d = J[0, 0], J[0, 1], J[1, 0], J[1, 1]
        adj[0], adj[1], adj[2], adj[3] = d, -b, -c, a
        det = a * d - b * c
    else:
        adj[0] = 1.0
        det = J[0, 0]
    det2 = det * det
    if det2 == 0.0 or not math.isfinite(det2):
        return False
    fro2 = 0.0
    for x in adj:
        fro2 += x * x
    fro2 /= det2
    if not fro2 * sigma_min2 <= _FRO_MARGIN:
        return False
    for r in range(k):
        for col in range(k):
            inv[r, col] = adj[r * k + col] / det
    return True


@jit.kernel
def task_inverse_kernel(J, sigma_min2, sigma_min4, out):  # type: ignore[no-untyped-def]
    """The compiled fast paths of ``RobotDynamics.task_inverse``: the closed form for a square J
    with n <= 3, the Cholesky pseudo-inverse for any other k <= n; True with J^-1 in out (n, k),
    or False (the caller takes the SVD, ``task_inverse``). The bounds: ``inverse_bounds``."""
    k, n = J.shape
    if k == n and n <= 3:
        return _inverse_small_kernel(J, sigma_min2, out)
    if k <= n:
        return _pinv_kernel(J, sigma_min4, out)
    return False


@jit.kernel
def polarisation_kernel(v, psi2, w1, w2):  # type: ignore[no-untyped-def]
    """(qd + psi2) / 2 and (qd - psi2) / 2 of ``_fill_regressor`` into w1, w2 (n,)."""
    for i in range(v.shape[0]):
        w1[i] = (v[i] + psi2[i]) * 0.5
        w2[i] = (v[i] - psi2[i]) * 0.5


@jit.kernel
def assemble_regressor_kernel(Ya, Yb, v, nb, Y):  # type: ignore[no-untyped-def]
    """Y[:, :nb] = Ya - Yb and the friction diagonals qd, tanh(qd / V_EPS_RAD_S), in place (the
    friction block of Y is zero off its diagonals, as ``_fill_regressor`` keeps it)."""
    n = v.shape[0]
    for i in range(n):
        for c in range(nb):
            Y[i, c] = Ya[i, c] - Yb[i, c]
        Y[i, nb + i] = v[i]
        Y[i, nb + n + i] = math.tanh(v[i] / V_EPS_RAD_S)
