"""Small products summed left to right: the same bits on every machine.

NumPy's ``@``, ``np.dot`` and ``np.convolve`` (and Numba's ``@`` and ``np.dot``) hand a float64
product to the BLAS. OpenBLAS picks its kernel at run time by the CPU it finds (Haswell, SkylakeX,
Zen, ...), and each kernel sums in its own order, so the last bits of a product differ from one
machine to another. A closed-loop run amplifies them: the same commit gave a table1 metrics.json
that differed in the third digit on an Intel Xeon and on an AMD EPYC (README, "the same bits on
any x86-64 machine").

Every product a control period computes (the controllers in common/, console/, slave_station/,
and the simulated plants in sim/) therefore goes through this module, in one fixed order: the sum
starts from the first product and adds the others left to right, as written. The functions come
twice, with the same order and so the same result, bit for bit:

* ``total``, ``dot``, ``matvec``, ``vecmat``: on Python floats (lists or arrays), for the reference
  path and for callers that keep their small vectors as floats (``total`` replaces ``sum``, which
  compensates its rounding from Python 3.12 on);
* ``dot_k``, ``matvec_k``, ``vecmat_k``: Numba kernels (common.jit) for the compiled kernels to call
  (and for Python callers on the compiled path), writing into a given output.

``matmul`` and ``expm`` serve the models' discretisations, built once (common.impedance): SciPy's
``expm`` runs its products and solve on the BLAS and LAPACK too.

tests/common/test_ordered.py checks both forms against each other and against exact sums, and
tests/sim/test_reproducible.py that a run's tables do not change with the BLAS kernel or NumPy's
SIMD dispatch.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from common import jit

Vector = Sequence[float] | np.ndarray
Rows = Sequence[Sequence[float]] | np.ndarray


def _floats(a: Vector) -> Sequence[float]:
    return a.tolist() if type(a) is np.ndarray else a  # type: ignore[return-value]


def total(xs: Iterable[float]) -> float:
    """The sum of xs from 0.0, left to right. Not ``sum``: from Python 3.12 on, ``sum`` of floats
    compensates its rounding (another result than the kernels' plain loops, and than 3.11's)."""
    s = 0.0
    for x in xs:
        s += x
    return s


def dot(a: Vector, b: Vector) -> float:
    """sum_i a_i b_i, left to right (a and b of the same length, at least 1)."""
    it = zip(_floats(a), _floats(b), strict=True)
    try:
        x, y = next(it)
    except StopIteration:
        raise ValueError("dot: the vectors are empty") from None
    s = x * y
    for x, y in it:
        s += x * y
    return s


def matvec(A: Rows, x: Vector) -> list[float]:
    """A x for A (m, n) as rows (an array or rows of floats), each row summed left to right."""
    xs = _floats(x)
    rows = A.tolist() if type(A) is np.ndarray else A
    return [dot(row, xs) for row in rows]


def vecmat(x: Vector, A: Rows) -> list[float]:
    """x^T A = A^T x for A (m, n) as rows, each column summed over the rows top to bottom."""
    xs = _floats(x)
    rows = A.tolist() if type(A) is np.ndarray else A
    out = [xs[0] * a for a in rows[0]]
    for xi, row in zip(xs[1:], rows[1:], strict=True):
        for j, a in enumerate(row):
            out[j] += xi * a
    return out


def matmul(A: Rows, B: Rows) -> list[list[float]]:
    """A B for A (m, l) and B (l, n) as rows, each entry summed left to right."""
    rows_a = A.tolist() if type(A) is np.ndarray else A
    cols_b = list(zip(*(B.tolist() if type(B) is np.ndarray else B), strict=True))
    return [[dot(row, col) for col in cols_b] for row in rows_a]


_TAYLOR_TERMS = 18  # with ||A / 2^s||_inf <= 1/2 the first omitted term is below 1e-22


def expm(A: Rows) -> np.ndarray:
    """e^A of a small square matrix (a model's discretisation, built once), with ``matmul``'s order.

    Scaling and squaring of the Taylor series: A / 2^s with ||A / 2^s||_inf <= 1/2, the series
    to ``_TAYLOR_TERMS`` terms, then s squarings. scipy.linalg.expm (Pade) computes the same to
    round-off, but its products and solve run on the BLAS and LAPACK (the module doc);
    tests/common/test_ordered.py compares the two.
    """
    rows = np.asarray(A, dtype=np.float64).tolist()
    n = len(rows)
    if any(len(r) != n for r in rows):
        raise ValueError(f"expm needs a square matrix, got {len(rows)} rows of {len(rows[0])}")
    norm = max(math.fsum(abs(x) for x in r) for r in rows)
    if not math.isfinite(norm):
        raise ValueError("expm: the matrix holds NaN or inf")
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    scale = 2.0**-s  # a power of two: exact
    X = [[x * scale for x in r] for r in rows]
    eye = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    E, term = [r[:] for r in eye], eye
    for j in range(1, _TAYLOR_TERMS + 1):
        term = [[x / j for x in r] for r in matmul(term, X)]  # X^j / j!
        E = [[e + t for e, t in zip(re, rt, strict=True)] for re, rt in zip(E, term, strict=True)]
    for _ in range(s):
        E = matmul(E, E)
    return np.array(E)


@jit.kernel
def dot_k(a, b):  # type: ignore[no-untyped-def]
    """``dot``, compiled."""
    s = a[0] * b[0]
    for i in range(1, a.shape[0]):
        s += a[i] * b[i]
    return s


@jit.kernel
def matvec_k(A, x, out):  # type: ignore[no-untyped-def]
    """``matvec`` into out (m,), compiled."""
    m, n = A.shape
    for r in range(m):
        s = A[r, 0] * x[0]
        for c in range(1, n):
            s += A[r, c] * x[c]
        out[r] = s


@jit.kernel
def vecmat_k(x, A, out):  # type: ignore[no-untyped-def]
    """``vecmat`` into out (n,), compiled."""
    m, n = A.shape
    for c in range(n):
        s = x[0] * A[0, c]
        for r in range(1, m):
            s += x[r] * A[r, c]
        out[c] = s
