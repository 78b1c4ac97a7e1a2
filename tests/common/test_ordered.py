"""common.ordered: its two forms give the same bits, the sums are the sums, expm is SciPy's."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from common import jit, ordered
from common.impedance import _coefficients

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
needs_numba = pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not importable")


def _matrix(draw, m: int, n: int) -> np.ndarray:
    return np.array(draw(st.lists(finite, min_size=m * n, max_size=m * n))).reshape(m, n)


@st.composite
def products(draw):
    m, n = draw(st.integers(1, 7)), draw(st.integers(1, 40))
    return _matrix(draw, m, n), _matrix(draw, 1, n)[0], _matrix(draw, 1, m)[0]


@needs_numba
@settings(max_examples=200, deadline=None)
@given(products())
def test_the_kernels_give_the_floats_bits(case):
    A, x, y = case
    out_m, out_v = np.empty(A.shape[0]), np.empty(A.shape[1])
    ordered.matvec_k(A, x, out_m)
    ordered.vecmat_k(y, A, out_v)
    assert out_m.tolist() == ordered.matvec(A, x)
    assert out_v.tolist() == ordered.vecmat(y, A)
    assert ordered.dot_k(x, x) == ordered.dot(x, x)
    # a strided view (a row of a Jacobian, as the plants pass it) sums the same
    assert ordered.dot_k(A[0, ::2], x[::2]) == ordered.dot(A[0, ::2].tolist(), x[::2].tolist())


@settings(max_examples=200, deadline=None)
@given(products())
def test_the_order_is_left_to_right(case):
    """Each entry is the first product plus the others in turn, as written (an independent
    fold), and within the rounding bound of the exact sum (Fractions)."""
    A, x, y = case
    for row, got in zip(A.tolist(), ordered.matvec(A, x), strict=True):
        s = row[0] * x[0]
        for a, b in zip(row[1:], x[1:].tolist(), strict=True):
            s += a * b
        assert got == s
        exact = sum(Fraction(a) * Fraction(b) for a, b in zip(row, x.tolist(), strict=True))
        bound = len(row) * 2**-52 * sum(abs(a * b) for a, b in zip(row, x.tolist(), strict=True))
        assert abs(Fraction(got) - exact) <= Fraction(bound) + Fraction(1, 10**300)
    # the columns: the BLAS's sum to within both rounding bounds
    scale = np.abs(y) @ np.abs(A)
    assert np.all(
        np.abs(np.array(ordered.vecmat(y, A)) - y @ A) <= 4 * len(y) * 2**-52 * scale + 1e-300
    )


def test_total_adds_left_to_right_on_every_python():
    """1e16 + 1 rounds back to 1e16, so the plain fold gives 0; Python 3.12's sum() compensates
    and gives 1 (the kernels' loops give 0, as total must)."""
    assert ordered.total([1e16, 1.0, -1e16]) == 0.0
    assert ordered.total(iter([0.1, 0.2, 0.3])) == (0.1 + 0.2) + 0.3
    assert ordered.total([]) == 0.0


def test_a_dot_of_mismatched_or_empty_vectors_is_refused():
    with pytest.raises(ValueError, match="empty"):
        ordered.dot([], [])
    with pytest.raises(ValueError):
        ordered.dot([1.0, 2.0], [1.0])


def test_matmul_is_the_product():
    rng = np.random.default_rng(3)
    A, B = rng.normal(size=(4, 6)), rng.normal(size=(6, 5))
    np.testing.assert_allclose(ordered.matmul(A, B), A @ B, rtol=1e-13, atol=1e-14)
    with pytest.raises(ValueError):
        ordered.matmul(A, A)  # (4, 6) by (4, 6): the inner sizes differ


def test_expm_agrees_with_scipy_on_the_impedance_models():
    """The augmented 5x5 of every (m, c, k) a model can have at 1 kHz (masses 0.05-5 kg,
    dampings to 200 N s/m, stiffnesses to 2e4 N/m), elementwise to 1e-12, and random matrices."""
    rng = np.random.default_rng(1)
    dt = 1e-3
    for _ in range(300):
        m, c, k = rng.uniform(0.05, 5.0), rng.uniform(0.0, 200.0), rng.uniform(0.0, 2e4)
        aug = np.zeros((5, 5))
        aug[0, 1], aug[1, 0], aug[1, 1], aug[1, 2] = dt, -k / m * dt, -c / m * dt, dt / m
        aug[2, 3] = aug[3, 4] = 1.0
        want = scipy.linalg.expm(aug)[:2]
        np.testing.assert_allclose(_coefficients(m, c, k, dt), want, rtol=1e-12, atol=1e-15)
    for scale in (1e-3, 0.3, 1.0, 8.0):
        A = rng.normal(size=(4, 4)) * scale
        np.testing.assert_allclose(ordered.expm(A), scipy.linalg.expm(A), rtol=1e-11, atol=1e-14)
    assert ordered.expm(np.zeros((3, 3))).tolist() == np.eye(3).tolist()


@pytest.mark.parametrize(
    "bad, match", [(np.ones((2, 3)), "square"), (np.full((2, 2), math.nan), "NaN or inf")]
)
def test_expm_refuses_what_it_cannot_exponentiate(bad, match):
    with pytest.raises(ValueError, match=match):
        ordered.expm(bad)
