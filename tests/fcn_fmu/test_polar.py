"""The polar factor of Algorithm 1 for m - n >= 3 (fcn_fmu.algorithm.polar_newton_schulz_kernel
and its Jacobi fallback in nearest_orthogonal) against numpy's SVD, U V^T, for k = 3..6."""

import numpy as np
import pytest

from fcn_fmu.algorithm import (
    POLAR_MAX_UPDATES,
    nearest_orthogonal,
    polar_newton_schulz_kernel,
)

U_ROUND = np.finfo(float).eps / 2  # unit roundoff u
KS = (3, 4, 5, 6)


def _orthogonal(rng: np.random.Generator, k: int) -> np.ndarray:
    Q, R = np.linalg.qr(rng.standard_normal((k, k)))
    return Q * np.sign(np.diag(R))


def _principal_angle_matrix(rng: np.random.Generator, k: int, theta_max: float) -> np.ndarray:
    """M = U diag(cos theta_i) V^T, as N~^T N_old of two orthonormal bases whose principal
    angles theta_i lie in [0, theta_max] (rad)."""
    theta = rng.uniform(0.0, theta_max, k)
    return _orthogonal(rng, k) @ np.diag(np.cos(theta)) @ _orthogonal(rng, k).T


def _ns(M: np.ndarray, max_updates: int = POLAR_MAX_UPDATES) -> tuple[np.ndarray, int]:
    Q = np.empty_like(M)
    return Q, polar_newton_schulz_kernel(np.ascontiguousarray(M), Q, max_updates)


def _svd_polar(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    U, s, Vt = np.linalg.svd(M)
    return U @ Vt, s


def _tolerance(M: np.ndarray, reference: np.ndarray, s: np.ndarray) -> float:
    """Bound on |Q - U V^T| (max norm <= Frobenius norm) from conditioning.

    The orthogonal polar factor of a real matrix has the absolute condition number
    cond = 2 / (sigma_{k-1} + sigma_k) in the Frobenius norm (Higham, Functions of Matrices,
    2008, Thm. 8.9). The result under test (Newton-Schulz, or the Jacobi SVD) is the exact polar
    factor of a matrix within a backward error of c k u ||M||_2 of M (each Newton-Schulz update
    is a product of k x k matrices with |X| ~ 1, error <= k u per element, and the iteration is
    self-correcting, so only the last update's errors remain; c = 10 for the unspecified
    constant): cond c k u ||M||_2.

    The reference's own error is MEASURED, not assumed: numpy's SVD dominates (up to ~100 u on an
    AMD EPYC, against ~1 u for Newton-Schulz), and with a guessed constant for it the measured
    |Q - U V^T| reached 0.81 of the bound (issue 21; 0.27 now). A computed X is within
    ||X^T X - I||_F / 2 of an orthogonal W, and W is the exact polar factor of
    M - W skew(W^T M), so within cond ||skew(X^T M)||_F of M's (first order; x 2 for the second
    order terms and the rounding of these products). Only the reference is measured so: a wrong
    but orthogonal Q under test would measure its own error and pass.
    """
    k = len(s)
    cond = 2.0 / (s[-2] + s[-1])
    S = reference.T @ M
    measured = cond * np.linalg.norm(S - S.T) / 2.0
    measured += np.linalg.norm(reference.T @ reference - np.eye(k)) / 2.0
    return cond * 10.0 * k * U_ROUND * s[0] + 2.0 * measured


def _assert_polar(Q: np.ndarray, M: np.ndarray) -> None:
    reference, s = _svd_polar(M)
    k = M.shape[0]
    np.testing.assert_allclose(Q, reference, rtol=0.0, atol=_tolerance(M, reference, s))
    # orthogonal to rounding: Q^T Q sums k products of elements of size <= 1 (k u each), c = 10
    np.testing.assert_allclose(Q.T @ Q, np.eye(k), rtol=0.0, atol=10.0 * k * U_ROUND)


@pytest.mark.parametrize("k", KS)
@pytest.mark.parametrize("theta_max", [1e-5, 1e-3, 0.05, 0.4])
def test_newton_schulz_gives_the_svd_polar_factor(k: int, theta_max: float) -> None:
    """Near-orthogonal M (the nullspaces of consecutive cycles, and larger turns) and
    reflections (det M < 0): Newton-Schulz is taken and gives U V^T."""
    rng = np.random.default_rng(100 * k + int(1e5 * theta_max))
    for trial in range(20):
        M = _principal_angle_matrix(rng, k, theta_max)
        if trial % 2:
            M[:, 0] = -M[:, 0]  # the other orientation (det M changes sign, so does U V^T's)
        E0 = np.linalg.norm(np.eye(k) - M.T @ M)
        Q, updates = _ns(M)
        assert E0 <= 0.5, "theta_max <= 0.4 rad must satisfy the start rule"
        # the docstring's bound: at most 6 updates from any start the rule accepts
        assert 1 <= updates <= 6
        _assert_polar(Q, M)
        np.testing.assert_array_equal(nearest_orthogonal(M), Q)  # the path nearest_orthogonal takes
        assert np.sign(np.linalg.det(Q)) == np.sign(np.linalg.det(M))  # U V^T's orientation


@pytest.mark.parametrize("k", KS)
def test_small_rotations_take_at_most_two_updates(k: int) -> None:
    """The docstring: 1 update for ||E_0||_F <= 1e-8, 2 for ||E_0||_F <= 1.1e-4 (then
    ||E_1||_F <= (3 + eps) / 4 ||E_0||_F^2 <= 1e-8). Angles with sqrt(k) sin^2 theta_max at
    those limits give ||E_0||_F = sqrt(sum sin^4 theta_i) below them."""
    rng = np.random.default_rng(k)
    for _ in range(20):
        M = _principal_angle_matrix(rng, k, np.arcsin(np.sqrt(1.1e-4 / np.sqrt(k))))
        assert 1 <= _ns(M)[1] <= 2
        M = _principal_angle_matrix(rng, k, np.arcsin(np.sqrt(1e-8 / np.sqrt(k))))
        assert _ns(M)[1] == 1


@pytest.mark.parametrize("k", KS)
def test_worst_start_allowed_takes_six_updates(k: int) -> None:
    """One eigenvalue of E_0 at the start rule's limit 1/2 (sigma^2 = 1/2): eps_j = 0.22,
    0.039, 1.1e-3, 9.5e-7, 6.8e-13 (the recurrence), so the stop rule holds at E_5: 6 updates;
    just beyond the limit the iteration is refused."""
    rng = np.random.default_rng(7 * k)
    U, V = _orthogonal(rng, k), _orthogonal(rng, k)
    sigma = np.ones(k)
    sigma[-1] = np.sqrt(0.5 + 1e-9)  # ||E_0||_F = 1/2 - 1e-9
    M = U @ np.diag(sigma) @ V.T
    Q, updates = _ns(M)
    assert updates == 6
    _assert_polar(Q, M)
    sigma[-1] = np.sqrt(0.5 - 1e-9)  # ||E_0||_F = 1/2 + 1e-9
    assert _ns(U @ np.diag(sigma) @ V.T)[1] == 0


@pytest.mark.parametrize("k", KS)
def test_general_matrices_fall_back_on_jacobi(k: int) -> None:
    """Gaussian matrices are far from orthogonal: Newton-Schulz refuses them (0) and
    nearest_orthogonal's Jacobi SVD gives U V^T within the conditioning bound."""
    rng = np.random.default_rng(1000 + k)
    refused = 0
    for _ in range(30):
        M = rng.standard_normal((k, k))
        if _ns(M)[1] == 0:
            refused += 1
        _assert_polar(nearest_orthogonal(M), M)
    assert refused >= 25  # ||I - M^T M||_F <= 1/2 is rare for a Gaussian M (k >= 3)
    # a jump of the nullspace by 90 deg in one principal angle (sigma_k = 0): refused, and the
    # Jacobi result is orthogonal with Q^T M symmetric positive semi-definite (not unique)
    M = _principal_angle_matrix(rng, k, 0.01)
    U, s, Vt = np.linalg.svd(M)
    s[-1] = 0.0
    M = U @ np.diag(s) @ Vt
    assert _ns(M)[1] == 0
    Q = nearest_orthogonal(M)
    np.testing.assert_allclose(Q.T @ Q, np.eye(k), rtol=0.0, atol=10.0 * k * U_ROUND)
    S = Q.T @ M
    np.testing.assert_allclose(S, S.T, rtol=0.0, atol=10.0 * k * U_ROUND)
    assert np.linalg.eigvalsh((S + S.T) / 2).min() >= -10.0 * k * U_ROUND


def test_non_finite_and_unconverged_inputs_are_refused() -> None:
    rng = np.random.default_rng(3)
    M = _principal_angle_matrix(rng, 4, 0.3)
    needed = _ns(M)[1]
    assert needed >= 2
    assert _ns(M, max_updates=needed - 1)[1] == 0  # the loop bound: no result, no wrong one
    for bad in (np.nan, np.inf):
        B = M.copy()
        B[1, 2] = bad
        assert _ns(B)[1] == 0
