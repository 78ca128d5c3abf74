"""LAPACK's Cholesky routines (and BLAS's ``dsyrk``) called without holding the GIL, so
GPs can fit in threads.

``scipy.linalg.lapack``'s wrappers (f2py) keep the GIL while LAPACK runs: a thread
sleeping 10 ms while another factorises or inverts a 2000 x 2000 matrix in place
(``overwrite`` set, so no copy) wakes only when the call returns, 4 times out of 4
(2026-12-20), so the four GPs' factorisations could not overlap in threads. scipy
exports the same LAPACK to Cython as ``nogil`` functions
(``scipy.linalg.cython_lapack``, a public API); its ``__pyx_capi__`` capsules hold
their C addresses, and a ctypes call through a C function pointer releases the GIL
for the duration of the call (the route numba takes to LAPACK); the sleeping thread
then wakes during the call (tests/test_lapack_nogil.py).
Same library, same routine: the results equal ``scipy.linalg.lapack``'s bit for bit
(tests/test_lapack_nogil.py).

Matrices are (n, n) float64, Fortran-ordered (``A.flags.f_contiguous``) and modified
in place; only their lower triangle is read or written (``uplo = "L"``).
"""

from __future__ import annotations

import ctypes
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cython_blas, cython_lapack

Array = NDArray[np.float64]

_INT_P = ctypes.POINTER(ctypes.c_int)
_CHAR_P = ctypes.c_char_p
_DOUBLE_P = ctypes.c_void_p
_SIGNATURES: dict[str, tuple[Any, ...]] = {
    # uplo, n, a, lda, info
    "dpotrf": (_CHAR_P, _INT_P, _DOUBLE_P, _INT_P, _INT_P),
    "dpotri": (_CHAR_P, _INT_P, _DOUBLE_P, _INT_P, _INT_P),
    # uplo, n, nrhs, a, lda, b, ldb, info
    "dpotrs": (_CHAR_P, _INT_P, _INT_P, _DOUBLE_P, _INT_P, _DOUBLE_P, _INT_P, _INT_P),
    # uplo, trans, n, k, alpha, a, lda, beta, c, ldc (BLAS)
    "dsyrk": (
        _CHAR_P,
        _CHAR_P,
        _INT_P,
        _INT_P,
        _DOUBLE_P,
        _DOUBLE_P,
        _INT_P,
        _DOUBLE_P,
        _DOUBLE_P,
        _INT_P,
    ),
}
_BLAS = {"dsyrk"}


@cache
def _routine(name: str) -> Any:
    """The ctypes function (GIL released while it runs) of cython_lapack's ``name``."""
    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype = ctypes.c_char_p
    api.PyCapsule_GetName.argtypes = [ctypes.py_object]
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    capsule = (cython_blas if name in _BLAS else cython_lapack).__pyx_capi__[name]
    address = api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))
    return ctypes.CFUNCTYPE(None, *_SIGNATURES[name])(address)


def _square_fortran(a: Array) -> int:
    if a.dtype != np.float64 or a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"need a square float64 matrix, got {a.dtype} {a.shape}")
    if not a.flags.f_contiguous or not a.flags.writeable:
        raise ValueError("need a writeable Fortran-ordered matrix")
    return a.shape[0]


def _call(name: str, a: Array) -> int:
    n = ctypes.c_int(_square_fortran(a))
    info = ctypes.c_int(0)
    _routine(name)(b"L", ctypes.byref(n), a.ctypes.data, ctypes.byref(n), ctypes.byref(info))
    return info.value


def potrf(a: Array) -> int:
    """Lower Cholesky factor of the symmetric positive definite ``a``, in place: L L^T = a
    in the lower triangle (the strict upper one untouched). LAPACK's info: 0 on success,
    i > 0 when the leading minor of order i is not positive definite."""
    return _call("dpotrf", a)


def potri(a: Array) -> int:
    """Inverse of L L^T from the lower factor L in ``a``, in place: the lower triangle of
    (L L^T)^-1 (the strict upper one untouched). Info as :func:`potrf`."""
    return _call("dpotri", a)


def potrs(chol: Array, b: Array) -> Array:
    """(L L^T)^-1 b for the lower factor L in ``chol`` (n, n) and b (n,) or (n, k): a new
    array, b unchanged."""
    n = _square_fortran(chol)
    x = np.array(b, dtype=np.float64, order="F", copy=True)
    if x.shape[0] != n:
        raise ValueError(f"right-hand side has {x.shape[0]} rows, the factor {n}")
    nrhs = ctypes.c_int(1 if x.ndim == 1 else x.shape[1])
    size, info = ctypes.c_int(n), ctypes.c_int(0)
    _routine("dpotrs")(
        b"L",
        ctypes.byref(size),
        ctypes.byref(nrhs),
        chol.ctypes.data,
        ctypes.byref(size),
        x.ctypes.data,
        ctypes.byref(size),
        ctypes.byref(info),
    )
    if info.value != 0:
        raise ValueError(f"dpotrs: illegal argument {-info.value}")
    return x


def syrk_lower(c: Array, a: Array) -> None:
    """c += a a^T in the lower triangle of c (m, m), in place (BLAS ``dsyrk``, the strict
    upper triangle untouched); a (m, k) Fortran-ordered."""
    m = _square_fortran(c)
    if a.dtype != np.float64 or a.ndim != 2 or a.shape[0] != m or not a.flags.f_contiguous:
        raise ValueError(f"need a Fortran-ordered float64 ({m}, k) matrix, got {a.shape}")
    size, k = ctypes.c_int(m), ctypes.c_int(a.shape[1])
    one = ctypes.c_double(1.0)
    _routine("dsyrk")(
        b"L",
        b"N",
        ctypes.byref(size),
        ctypes.byref(k),
        ctypes.addressof(one),
        a.ctypes.data,
        ctypes.byref(size),
        ctypes.addressof(one),
        c.ctypes.data,
        ctypes.byref(size),
    )
