"""Whether numba's BLAS gives NumPy's products bit for bit (no rclpy).

The compiled engine (:mod:`.compiled_engine`) is bit-identical to the reference engine only
where numba's ``np.dot`` and NumPy's ``@`` call the same ``dgemv`` kernel (and, for a row
vector's product with a vector, the same ``ddot``); :func:`blas_agrees` checks it once per
process and matrix shape.
"""

from numba import njit
import numpy as np

__all__ = ['blas_agrees', 'dots_agree']


@njit(cache=True)
def _compiled_products(matrix, vectors):
    out = np.empty((vectors.shape[0], matrix.shape[0]))
    for i in range(vectors.shape[0]):
        np.dot(matrix, vectors[i], out[i])
    return out


@njit(cache=True)
def _compiled_dots(row, vectors):
    out = np.empty(vectors.shape[0])
    for i in range(vectors.shape[0]):
        out[i] = np.dot(row, vectors[i])
    return out


_BLAS_CHECKED: dict = {}


def blas_agrees(*matrices: np.ndarray, trials: int = 8) -> bool:
    """True when numba's ``np.dot`` gives NumPy's ``@`` bit for bit on these matrices.

    NumPy and SciPy (whose BLAS numba calls) ship their own OpenBLAS builds; on this project's
    machines they pick the same ``dgemv`` kernel, which is what makes the engine
    bit-identical. This check, run once per matrix shape and process on random vectors, warns
    when a machine's two builds differ (results then differ from the reference in the last
    bits of each product).
    """
    rng = np.random.default_rng(20261213)
    for matrix in matrices:
        key = matrix.shape
        if key not in _BLAS_CHECKED:
            vectors = rng.standard_normal((trials, matrix.shape[1]))
            vectors *= 10.0 ** rng.integers(-6, 6, size=vectors.shape)
            expected = np.array([matrix @ v for v in vectors])
            _BLAS_CHECKED[key] = bool(np.array_equal(_compiled_products(matrix, vectors),
                                                     expected))
        if not _BLAS_CHECKED[key]:
            return False
    return True


_DOTS_CHECKED: dict = {}


def dots_agree(*rows: np.ndarray, trials: int = 8) -> bool:
    """True when numba's ``np.dot`` of two vectors gives NumPy's ``@`` bit for bit (``ddot``).

    As :func:`blas_agrees`, for the products of a row vector with a vector (the LQR law's
    ``K_p @ error``), once per length and process.
    """
    rng = np.random.default_rng(20261221)
    for row in rows:
        row = np.ascontiguousarray(row, dtype=float).ravel()
        key = row.size
        if key not in _DOTS_CHECKED:
            vectors = rng.standard_normal((trials, row.size))
            vectors *= 10.0 ** rng.integers(-6, 6, size=vectors.shape)
            expected = np.array([row @ v for v in vectors])
            _DOTS_CHECKED[key] = bool(np.array_equal(_compiled_dots(row, vectors), expected))
        if not _DOTS_CHECKED[key]:
            return False
    return True
