"""The compiled kernels of common/ (common.jit) against their references, on random inputs.

Each pair is built twice, once with BHT_KERNELS=reference (the plain float / NumPy code, the
specification) and once with BHT_KERNELS=compiled (the Numba kernels), and stepped on the same
hypothesis-drawn inputs; every output and every piece of the new state must agree to 1e-12.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import jit, safety
from common.braic import Braic
from common.config import PRESETS, Adaptation, Impedance
from common.dynamics import RobotDynamics
from common.errors import ConfigError
from common.impedance import ImpedanceModel, ImpedanceOutput, MasterImpedance, SlaveImpedance
from sim.robots import ARM7
from tests.station_checks import MD, SD, SETTINGS, any_vec, floats, sane, vec

pytestmark = pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not importable")
TOL = dict(rtol=1e-12, atol=1e-12)
DT = 1e-3
D7 = RobotDynamics.from_mjcf(ARM7.mjcf, ARM7.ee_site, ARM7.task_axes, damping=0.05)
ARMS = {"master": (MD, "master"), "slave": (SD, "slave"), "7dof": (D7, "slave")}
small = st.floats(min_value=-1.0, max_value=1.0)
FEW = settings(SETTINGS, max_examples=25)


def both(factory):
    """(reference, compiled) objects from factory()."""
    with jit.using("reference"):
        ref = factory()
    with jit.using("compiled"):
        fast = factory()
    assert not getattr(ref, "compiled", False) and getattr(fast, "compiled", True)
    return ref, fast


def _close(a, b, scaled=False):
    """b equals a to 1e-12, elementwise, or (scaled) relative to the largest entry of a: the
    7-DOF reference multiplies by NumPy's BLAS, whose summation order the loops do not copy."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if scaled:
        assert np.max(np.abs(b - a), initial=0.0) <= 1e-12 * max(1.0, np.max(np.abs(a)))
    else:
        np.testing.assert_allclose(b, a, **TOL)


def _period(data, dyn, q0, x0, spread=0.2):
    """One period's drawn BRAIC inputs: q about q0 (by up to spread), q', the reference about
    x0, the measured force."""
    q = q0 + spread * data.draw(vec(dyn.n, small))
    v = 3.0 * data.draw(vec(dyn.n, small))
    ref = ImpedanceOutput(
        x0 + 0.01 * data.draw(vec(dyn.k, small)),
        data.draw(vec(dyn.k, small)),
        10.0 * data.draw(vec(dyn.k, small)),
    )
    return q, v, ref, 5.0 * data.draw(vec(dyn.k, small))


@pytest.mark.parametrize("arm", sorted(ARMS))
@pytest.mark.parametrize("law", ["robust", "pure"])
@FEW
@given(data=st.data())
def test_braic_step_compiled_equals_reference(arm, law, data):
    dyn, role = ARMS[arm]
    gains = PRESETS["table1"].slave.gains
    gains = gains.model_copy(update={"adaptation": Adaptation(**{
        **gains.adaptation.model_dump(), "law": law, "leakage": data.draw(st.sampled_from([0.0, 0.1])),
    })})  # fmt: skip
    ref, fast = both(lambda: Braic(dyn, gains, DT, role))
    beta0 = dyn.parameters() * data.draw(st.floats(0.5, 1.5))
    s_ref, s_fast = ref.initial_state(beta0), fast.initial_state(beta0)
    q0 = np.array(dict(master=[0.0, 0.3, 0.3], slave=[0.5, 1.2]).get(arm, ARM7.home_qpos))
    x0 = dyn.task_position(q0)
    for _ in range(3):  # a few periods, so the adaptation memory is compared too
        q, v, out_ref, f = _period(data, dyn, q0, x0)
        s_ref, o_ref = ref.step(s_ref, q, v, out_ref, f)
        s_fast, o_fast = fast.step(s_fast, q, v, out_ref, f)
        big = dyn.k * dyn.n > 9
        for a, b in zip(o_ref, o_fast, strict=True):
            _close(a, b, big)
        _close(s_ref.x_int, s_fast.x_int, big)
        _close(s_ref.beta_hat, s_fast.beta_hat, big)
        _close(s_ref.mu_hat, s_fast.mu_hat, big)


def _bits(a, b):
    """a and b hold the same floats, bit for bit (NaN where the other has NaN)."""
    np.testing.assert_array_equal(np.asarray(b, dtype=float), np.asarray(a, dtype=float))


D7_LINEAR = RobotDynamics.from_mjcf(ARM7.mjcf, ARM7.ee_site, (0, 1, 2), damping=0.05)
FUSED_ARMS = {**ARMS, "7dof-xyz": (D7_LINEAR, "slave")}


@pytest.mark.parametrize("arm", sorted(FUSED_ARMS))
@pytest.mark.parametrize("law", ["robust", "pure"])
@FEW
@given(data=st.data())
def test_braic_fused_step_is_the_unfused_compiled_step_bit_for_bit(arm, law, data):
    """Braic.step's two fused kernels (_step_fused) against the six kernels of _step_compiled,
    on the same object and states: the 2x2 and 3x3 closed forms, the 3x7 Cholesky
    pseudo-inverse on linear axes and the 6x7 one with log3(R) on angular axes; an elbow near
    stretched (the fast inverse refuses J, the fused step hands over to the SVD) is drawn as
    often as a regular pose."""
    dyn, role = FUSED_ARMS[arm]
    gains = PRESETS["table1"].slave.gains
    gains = gains.model_copy(update={"adaptation": Adaptation(**{
        **gains.adaptation.model_dump(), "law": law, "dead_zone": data.draw(st.sampled_from([0.0, 0.05])),
        "beta_leakage": data.draw(st.sampled_from([0.0, 0.01])),
    })})  # fmt: skip
    with jit.using("compiled"):
        b = Braic(dyn, gains, DT, role)
    s = b.initial_state(dyn.parameters() * data.draw(st.floats(0.5, 1.5)))
    assert b.fused_operands() is not None  # the fused step runs
    q0 = np.array(dict(master=[0.0, 0.3, 0.3], slave=[0.5, 1.2]).get(arm, ARM7.home_qpos))
    if arm == "slave" and data.draw(st.booleans()):
        q0 = np.array([0.5, 1e-4])  # the elbow almost straight: J is nearly singular
    x0 = dyn.task_position(q0)
    for _ in range(3):
        q, v, ref, f = _period(data, dyn, q0, x0, 0.2 if q0[-1] > 1e-3 else 1e-5)
        s_a, o_a = b._step_compiled(s, q, v, ref, f)
        s_b, o_b = b.step(s, q, v, ref, f)
        for a, c in zip((*s_a, *o_a), (*s_b, *o_b), strict=True):
            _bits(a, c)
        s = s_b


@pytest.mark.parametrize("dyn", [MD, SD], ids=["3dof", "2dof"])
@FEW
@given(data=st.data())
def test_task_inverse_and_regressor_compiled_equal_reference(dyn, data):
    """The closed-form J^-1 (with its singularity bound) and the regressor assembly."""
    J = data.draw(vec(dyn.k * dyn.n, st.floats(-0.3, 0.3))).reshape(dyn.k, dyn.n)
    _close(dyn.task_inverse(J), dyn.task_inverse_compiled(J))
    q, v = data.draw(vec(dyn.n, small)), 3.0 * data.draw(vec(dyn.n, small))
    p1, p2 = data.draw(vec(dyn.n, small)), data.draw(vec(dyn.n, small))
    _close(dyn.regressor(q, v, p1, p2), dyn.regressor_scratch_compiled(q, v, p1, p2).copy())


def test_singular_jacobian_takes_the_svd_path_in_both():
    """A J below the threshold gives the damped inverse on either path (no closed form)."""
    J = np.array([[1.0, 1.0], [1.0, 1.0 + 1e-6]]) * 0.1
    _close(SD.task_inverse(J), SD.task_inverse_compiled(J))


@pytest.mark.parametrize("axes", [2, 3])
@FEW
@given(data=st.data())
def test_impedance_models_compiled_equal_reference(axes, data):
    imp = Impedance(
        m=(0.4, 1.0, 0.5)[:axes], c=(4.0, 10.0, 6.0)[:axes], k=(40.0, 4.0, 200.0)[:axes]
    )
    models = [
        both(lambda: ImpedanceModel(imp, axes, DT)),
        both(lambda: MasterImpedance(imp, 0.5, axes, DT)),
        both(lambda: SlaveImpedance(imp, 2.0, axes, DT)),
    ]
    for ref, fast in models:
        s_ref, s_fast = ref.initial_state(), fast.initial_state()
        for _ in range(4):
            u = 5.0 * data.draw(vec(axes, small))
            if isinstance(ref, ImpedanceModel):
                args: tuple = (u,)
            elif isinstance(ref, MasterImpedance):
                args = (u, 2.0 * data.draw(vec(axes, small)))
            else:
                args = tuple(data.draw(vec(axes, small)) for _ in range(3))
                args = (u, *args)
            s_ref, o_ref = ref.step(s_ref, *args)
            s_fast, o_fast = fast.step(s_fast, *args)
            for a, b in zip((*s_ref, *o_ref), (*s_fast, *o_fast), strict=True):
                _close(a, b)


def test_the_switch_refuses_an_unknown_mode():
    with pytest.raises(ConfigError, match="kernel path 'fast': expected one of"):
        jit.using("fast").__enter__()
    with jit.using("reference"):
        assert not jit.enabled()
        os.environ[jit.ENV] = "fast"
        with pytest.raises(ConfigError, match="BHT_KERNELS='fast': expected one of"):
            jit.enabled()


def test_without_numba_the_reference_runs_with_one_warning():
    """numba made unimportable in a fresh interpreter: one warning line, reference path."""
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "from common import jit; from common.braic import Braic; from common.config import PRESETS\n"
        "from sim.scenario import slave_dynamics\n"
        "d = slave_dynamics(); g = PRESETS['table1'].slave.gains\n"
        "a, b = Braic(d, g, 1e-3, 'slave'), Braic(d, g, 1e-3, 'slave')\n"
        "print(jit.AVAILABLE, a.compiled, b.compiled)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != jit.ENV}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       check=True)  # fmt: skip
    assert r.stdout.split() == ["False", "False", "False"]
    warnings = [line for line in r.stderr.splitlines() if "numba is not importable" in line]
    assert len(warnings) == 1, r.stderr


@SETTINGS
@given(
    tau=vec(3, st.floats(-10.0, 10.0)),
    J_inv=vec(9, st.floats(-20.0, 20.0)),
    tau_max=st.floats(0.1, 5.0),
    f_max=st.floats(0.1, 20.0),
)
def test_torque_saturation_compiled_equals_reference(tau, J_inv, tau_max, f_max):
    """The reference takes J^-1 as rows of floats (the reference BRAIC's), the kernel as an array."""
    J_inv = J_inv.reshape(3, 3)
    ref = safety.saturate_torque(tau, J_inv.tolist(), tau_max, f_max)
    _close(ref, safety.saturate_torque_compiled(tau, J_inv, tau_max, f_max))


@SETTINGS
@given(q=any_vec(3), v=any_vec(3), f=any_vec(2), mu=st.one_of(sane, floats))
def test_plausible_and_finite_compiled_equal_reference(q, v, f, mu):
    cfg = safety.SafetyConfig(force_range=1.5, joint_speed_max=1.0)
    assert safety.plausible_compiled(q, v, f, cfg) == safety.plausible(q, v, f, cfg)
    assert safety.finite_compiled(q, v, mu) == safety.finite(q, v, mu)
