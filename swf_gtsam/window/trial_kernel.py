"""LM's damped trial solve ``x = (H + lam I)^-1 (-g)`` as one compiled call.

The same LAPACK routines :func:`~swf_gtsam.window.dense.damped_factor` and
``scipy.linalg.lapack.dpotrs`` run (``dpotrf`` then ``dpotrs``, upper triangle, the
Fortran entry points of ``scipy.linalg.cython_lapack``), on the same entries in the same
order, so the step is the same, bit for bit:

    W = (H + lam I) in Fortran order        (W_ij = H_ij, W_ii = H_ii + lam: one addition)
    U^T U = W                               (dpotrf, uplo "U": reads W's upper triangle)
    x = U^-1 U^-T (-g)                      (dpotrs, one right-hand side)

The call reports success only when both routines return ``info == 0`` and the factor's
diagonal and every entry of ``x`` are finite (as
:func:`~swf_gtsam.window.dense.finite_factor_and_step`); otherwise the caller takes the
checked path (:func:`~swf_gtsam.window.solver.solve_step`), which names the fault.

LAPACK is called through its address, handed to the compiled code as an integer argument:
an address compiled in as a constant would differ in the next process, so numba could not
cache the machine code.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy
from llvmlite import ir
from numba.core import types
from numba.extending import get_cython_function_address, intrinsic

from swf_gtsam.compiled import compiled

__all__ = ["LAPACK_INT32", "damped_step", "lapack_takes_int32"]


def lapack_takes_int32() -> bool:
    """Whether scipy's ``cython_lapack`` takes 32-bit integers, as :func:`_damped_step` passes.

    Read from SciPy's build record (``scipy.show_config(mode="dicts")``): True only when
    its LAPACK says ``has ilp64: False`` and no dependency records an ILP64 interface. An
    ILP64 build (``cython_lapack`` taking ``int64``) or a missing record gives False, and
    :func:`damped_step` then leaves every solve to the checked scipy path.
    """
    try:
        deps = scipy.show_config(mode="dicts")["Build Dependencies"]
        lapack = deps["lapack"]
    except Exception:  # noqa: BLE001 - no build record: do not guess the integer size
        return False
    for dep in deps.values():
        if isinstance(dep, dict):
            for name, value in dep.items():
                if "ilp64" in str(name) and str(value).lower() == "true":
                    return False
    return str(lapack.get("has ilp64", "")).lower() == "false"


#: Whether the compiled solve may run here (:func:`lapack_takes_int32`).
LAPACK_INT32 = lapack_takes_int32()
_DPOTRF = get_cython_function_address("scipy.linalg.cython_lapack", "dpotrf")
_DPOTRS = get_cython_function_address("scipy.linalg.cython_lapack", "dpotrs")
_UPPER = 85  # ord("U"): LAPACK's uplo for the upper triangle


@intrinsic
def _call_fortran(typingctx: Any, address: Any, arrays: Any) -> Any:
    """``f(a_1.data, ..., a_k.data)`` for the void Fortran routine ``f`` at ``address``.

    Every Fortran argument is passed by reference: each is the data pointer of one array of
    ``arrays`` (a tuple; scalars as one-element arrays of the routine's type).
    """
    if not isinstance(address, types.Integer):
        return None
    if not isinstance(arrays, (types.Tuple, types.UniTuple)):
        return None
    if not all(isinstance(a, types.Array) for a in arrays.types):
        return None
    sig = types.void(address, arrays)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        addr, tup = args
        byte_ptr = ir.IntType(8).as_pointer()
        array_types = signature.args[1].types
        fnty = ir.FunctionType(ir.VoidType(), [byte_ptr] * len(array_types))
        fn = builder.inttoptr(addr, fnty.as_pointer())
        pointers = []
        for k, aty in enumerate(array_types):
            arr = context.make_array(aty)(context, builder, builder.extract_value(tup, k))
            pointers.append(builder.bitcast(arr.data, byte_ptr))
        builder.call(fn, pointers)
        return context.get_dummy_value()

    return sig, codegen


@compiled
def _damped_step(
    potrf: int, potrs: int, H: np.ndarray, lam: float, neg_g: np.ndarray
) -> tuple[np.ndarray, bool]:
    """``(x, ok)`` of the module docstring; ``potrf`` / ``potrs`` the routines' addresses."""
    n = H.shape[0]
    work = np.empty((n, n))  # C order of H^T: H in Fortran order
    for j in range(n):
        for i in range(n):
            work[j, i] = H[i, j]
    for i in range(n):
        work[i, i] += lam
    size = np.full(1, n, np.int32)
    lead = np.full(1, max(n, 1), np.int32)  # LAPACK's leading dimension, at least 1
    nrhs = np.ones(1, np.int32)
    info = np.zeros(1, np.int32)
    uplo = np.full(1, _UPPER, np.uint8)
    x = neg_g.copy()
    _call_fortran(potrf, (uplo, size, work, lead, info))  # type: ignore[call-arg]
    if info[0] != 0:
        return x, False
    for i in range(n):
        if not np.isfinite(work[i, i]):
            return x, False
    _call_fortran(potrs, (uplo, size, nrhs, work, lead, x, lead, info))  # type: ignore[call-arg]
    if info[0] != 0:
        return x, False
    for i in range(n):
        if not np.isfinite(x[i]):
            return x, False
    return x, True


def damped_step(H: np.ndarray, lam: float, neg_g: np.ndarray) -> tuple[np.ndarray, bool]:
    """``((H + lam I)^-1 neg_g, ok)``; ``ok`` False when the factorization or step failed.

    ``H`` square float64 of order n >= 1, ``neg_g`` float64 of shape ``(n,)``; neither is
    written. Other inputs (another dtype or shape, n = 0), or a SciPy whose LAPACK does not
    take 32-bit integers (:data:`LAPACK_INT32`), are not passed to LAPACK: ``ok`` is False
    and the caller's checked path solves (or names the fault) as before. With ``ok`` False,
    ``x`` is not the step.
    """
    if not (
        LAPACK_INT32
        and H.dtype == np.float64
        and neg_g.dtype == np.float64
        and H.ndim == 2
        and neg_g.ndim == 1
        and 0 < H.shape[0] == H.shape[1] == neg_g.shape[0]
    ):
        return neg_g, False
    return _damped_step(_DPOTRF, _DPOTRS, H, float(lam), neg_g)  # type: ignore[no-any-return]
