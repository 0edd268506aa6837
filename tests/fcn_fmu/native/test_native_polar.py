"""The C core's polar factor for m - n = 3..6 (fcn_polar_newton_schulz, fcn_nearest_orthogonal
with its Jacobi fallback) gives fcn_fmu.algorithm's numbers bit for bit: the same operations in
the same order, both compiled without FMA contraction."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest
from fcn_core_binding import compile_core

from fcn_fmu.algorithm import POLAR_MAX_UPDATES, nearest_orthogonal, polar_newton_schulz_kernel

D = ctypes.c_double


def _inputs(k: int) -> list[np.ndarray]:
    """Near-orthogonal matrices (the Newton-Schulz path: turns of 1e-4 to 0.4 rad), Gaussian
    and singular ones (the Jacobi fallback)."""
    rng = np.random.default_rng(k)
    out = []
    for theta_max in (1e-4, 1e-2, 0.4):
        for _ in range(10):
            U = np.linalg.qr(rng.standard_normal((k, k)))[0]
            V = np.linalg.qr(rng.standard_normal((k, k)))[0]
            out.append(U @ np.diag(np.cos(rng.uniform(0.0, theta_max, k))) @ V.T)
    out += [rng.standard_normal((k, k)) for _ in range(10)]
    # singular M (a nullspace turned by 90 deg in one or more principal angles): the Jacobi
    # result's completion of the zero columns, and the rotation of nearly parallel columns
    U, s, Vt = np.linalg.svd(rng.standard_normal((k, k)))
    for tail in ([0.0], [1e-14], [1e-300, 0.0]):
        s_sing = s.copy()
        s_sing[k - len(tail) :] = tail
        out.append(U @ np.diag(s_sing) @ Vt)
    out += [np.zeros((k, k)), np.outer(rng.standard_normal(k), rng.standard_normal(k))]
    return out


@pytest.mark.parametrize("k", [3, 4, 5, 6])
def test_native_polar_factor_is_pythons(tmp_path: Path, k: int) -> None:
    lib = compile_core(6 + k, tmp_path)
    lib.fcn_polar_newton_schulz.restype = ctypes.c_int
    Mat = D * (k * k)
    paths = set()
    for M in _inputs(k):
        c_M, c_Q, c_Q2 = Mat(*M.reshape(-1)), Mat(), Mat()
        updates = lib.fcn_polar_newton_schulz(c_M, c_Q, ctypes.c_int(POLAR_MAX_UPDATES))
        Q = np.empty((k, k))
        assert updates == polar_newton_schulz_kernel(M, Q, POLAR_MAX_UPDATES)
        if updates:
            np.testing.assert_array_equal(np.array(c_Q).reshape(k, k), Q)
        lib.fcn_nearest_orthogonal(c_M, c_Q2)
        np.testing.assert_array_equal(np.array(c_Q2).reshape(k, k), nearest_orthogonal(M))
        paths.add(updates > 0)
    assert paths == {True, False}  # both the iteration and the Jacobi fallback were compared
