"""FCN method (Section 3): Algorithm 1, Algorithm 2, PID, offsets and the controller cycle."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fcn_fmu.algorithm as alg
from cdpr import POSITIONS, inverse_kinematics, ipanema_mini
from fcn_fmu.algorithm import (
    FcnController,
    Pid,
    continuous_nullspace,
    force_correction,
    length_offsets,
    nearest_orthogonal,
    nullspace,
)
from fcn_fmu.supervisor import SupervisorParams

ROBOT = ipanema_mini()
positions = st.tuples(*[st.floats(-0.2, 0.2)] * 2, st.floats(-0.15, 0.15))
angles = st.tuples(*[st.floats(-0.3, 0.3)] * 3)
poses = st.builds(lambda r, a: np.array(r + a), positions, angles)


def _AT(x):
    return inverse_kinematics(ROBOT, x, "pulley").AT


# Compile the kernels while the module is collected: a first call with a cold compile cache
# takes seconds and would exceed hypothesis' 200 ms deadline inside an example.
_N0 = continuous_nullspace(_AT(np.zeros(6)), nullspace(_AT(np.zeros(6))))
force_correction(np.full(8, 30.0), _N0, 17.5, 10.0, 25.0, 2.0)
length_offsets(np.ones(8), _N0, np.zeros(2), 1.0)
nearest_orthogonal(np.eye(2))


def _line(n=2001):
    """Dense trajectory r0 -> r1 -> r3 with a rotation sweep: 2 x n poses."""
    s = np.linspace(0, 1, n)[:, None]
    r1, r3 = np.array(POSITIONS["r1"]), np.array(POSITIONS["r3"])
    pos = np.vstack([s * r1, r1 + s * (r3 - r1)])
    turn = np.array([0.3, -0.2, 0.4])
    ang = np.vstack([s * turn, (1 - s) * turn])
    return np.hstack([pos, ang])


# --- Algorithm 1 --------------------------------------------------------------------------------


@given(poses)
def test_nullspace_is_orthonormal_basis(x):
    AT = _AT(x)
    N = nullspace(AT)
    assert N.shape == (8, 2)
    np.testing.assert_allclose(AT @ N, 0.0, atol=1e-12)
    np.testing.assert_allclose(N.T @ N, np.eye(2), atol=1e-12)


def test_nullspace_is_deterministic():
    AT = _AT(np.array([0.1, 0.0, 0.05, 0.0, 0.0, 0.0]))
    np.testing.assert_array_equal(nullspace(AT), nullspace(AT.copy()))
    np.testing.assert_array_equal(continuous_nullspace(AT), nullspace(AT))


@given(poses, poses)
def test_procrustes_property(x_old, x):
    N_old = nullspace(_AT(x_old))
    AT = _AT(x)
    N = continuous_nullspace(AT, N_old)
    np.testing.assert_allclose(AT @ N, 0.0, atol=1e-12)
    np.testing.assert_allclose(N.T @ N, np.eye(2), atol=1e-12)
    S = N.T @ N_old
    np.testing.assert_allclose(S, S.T, atol=1e-12)
    assert np.linalg.eigvalsh(S).min() >= -1e-12


@given(st.lists(st.floats(-5, 5), min_size=4, max_size=4))
def test_nearest_orthogonal_closed_form_matches_svd(vals):
    M = np.array(vals).reshape(2, 2)
    if np.linalg.svd(M, compute_uv=False).min() < 1e-6:
        return  # polar factor not unique
    U, _, Vt = np.linalg.svd(M)
    np.testing.assert_allclose(nearest_orthogonal(M), U @ Vt, atol=1e-9)


def test_nearest_orthogonal_general_size():
    rng = np.random.default_rng(1)
    for k in (3, 4, 6):
        for _ in range(20):
            M = rng.standard_normal((k, k))
            Q = nearest_orthogonal(M)
            np.testing.assert_allclose(Q.T @ Q, np.eye(k), atol=1e-12)
            S = Q.T @ M
            np.testing.assert_allclose(S, S.T, atol=1e-12)
            U, _, Vt = np.linalg.svd(M)
            np.testing.assert_allclose(Q, U @ Vt, atol=1e-12)


@pytest.mark.parametrize(
    "M",
    [np.zeros((3, 3)), np.diag([2.0, 0.0, 1.0]), np.outer([1.0, 2.0, 3.0], [1.0, 0.0, 1.0])],
)
def test_nearest_orthogonal_of_singular_matrix_is_orthogonal(M):
    """The polar factor of a singular M is not unique; any one returned must be orthogonal
    with Q^T M symmetric positive semi-definite."""
    Q = nearest_orthogonal(M)
    np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-12)
    S = Q.T @ M
    np.testing.assert_allclose(S, S.T, atol=1e-12)
    assert np.linalg.eigvalsh(S).min() >= -1e-12


def _max_jump(bases):
    return max(np.abs(b - a).max() for a, b in zip(bases, bases[1:], strict=False))


def test_basis_never_jumps_along_trajectory(monkeypatch):
    """Algorithm 1 is continuous along a dense trajectory, whatever basis line 1 returns.

    A plain basis is only defined up to an orthogonal 2 x 2 transformation. Here line 1 is made
    adversarial: each cycle it returns the QR basis turned by a random rotation or reflection
    (what an SVD or QR routine may do at any pose). The plain basis then jumps by O(1); the
    output of Algorithm 1 moves only as much as the nullspace itself between poses.
    """
    xs = _line()
    rng = np.random.default_rng(7)
    plain_qr = nullspace

    def scrambled(AT):
        t = rng.uniform(0, 2 * np.pi)
        Q = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        if rng.random() < 0.5:
            Q[:, 1] *= -1.0
        return plain_qr(AT) @ Q

    monkeypatch.setattr(alg, "nullspace", scrambled)
    plain, smooth = [], []
    N = None
    for x in xs:
        AT = _AT(x)
        plain.append(scrambled(AT))
        N = continuous_nullspace(AT, N)
        smooth.append(N)
    assert _max_jump(plain) > 0.5
    # per-step change of the true nullspace: poses 0.1-0.2 mm apart
    assert _max_jump(smooth) < 2e-3
    monkeypatch.undo()
    # the real QR basis along the same path: Algorithm 1 output equally smooth
    N, real = None, []
    for x in xs:
        N = continuous_nullspace(_AT(x), N)
        real.append(N)
    assert _max_jump(real) < 2e-3


# --- Algorithm 2 --------------------------------------------------------------------------------


def _eq9_to_14(f, N, f_ref, f_min, f_max, p_scale):
    """Direct transcription of Eqs. 9 to 14."""
    f_hat = f - f_ref * np.ones_like(f)
    p = 1 + p_scale * max(0.0, np.max(f - f_max), np.max(f_min - f))
    f_hat_p = np.array([np.sign(v) * abs(v) ** p for v in f_hat])
    delta_f = -np.linalg.norm(f_hat) / np.linalg.norm(f_hat_p) * f_hat_p
    return N.T @ delta_f, delta_f, p


forces = st.lists(st.floats(0.0, 45.0), min_size=8, max_size=8).map(np.array)


@settings(max_examples=300)
@given(forces, poses, st.floats(0.0, 5.0))
def test_force_correction_matches_equations(f, x, p_scale):
    N = nullspace(_AT(x))
    f_ref = ROBOT.f_ref
    if np.all(f == f_ref):
        return
    alpha, delta_f, p = force_correction(f, N, f_ref, ROBOT.f_min, ROBOT.f_max, p_scale)
    alpha_r, delta_r, p_r = _eq9_to_14(f, N, f_ref, ROBOT.f_min, ROBOT.f_max, p_scale)
    assert p == pytest.approx(p_r, rel=1e-14)
    np.testing.assert_allclose(delta_f, delta_r, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(alpha, alpha_r, rtol=1e-10, atol=1e-12)
    # the kernel's loop and BLAS's gemv sum the same m products in other orders (and may fuse
    # them): each is within gamma_m |N|^T |delta_f| of the exact sum (the dot-product bound,
    # Higham, Accuracy and Stability, Sec. 3.1), so they differ by at most m eps |N|^T |delta_f|
    # (~1e-14 for forces of tens of N: the former bare 1e-14 sat at the edge, issue 21)
    dot_tol = len(f) * np.finfo(float).eps * (np.abs(N).T @ np.abs(delta_f))
    assert np.all(np.abs(alpha - N.T @ delta_f) <= dot_tol), (alpha, N.T @ delta_f, dot_tol)
    # Eq. 13 keeps the magnitude ||f^||
    assert np.linalg.norm(delta_f) == pytest.approx(np.linalg.norm(f - f_ref), rel=1e-12)


@given(st.lists(st.floats(10.0, 25.0), min_size=8, max_size=8).map(np.array), poses)
def test_within_limits_delta_f_is_minus_f_hat(f, x):
    N = nullspace(_AT(x))
    alpha, delta_f, p = force_correction(f, N, 17.5, 10.0, 25.0, 2.0)
    assert p == 1.0
    np.testing.assert_array_equal(delta_f, -(f - 17.5))


def test_p_is_eq12():
    N = nullspace(_AT(np.zeros(6)))
    f = np.array([17.5, 17.5, 27.0, 17.5, 9.0, 17.5, 17.5, 17.5])
    _, _, p = force_correction(f, N, 17.5, 10.0, 25.0, 2.0)
    assert p == pytest.approx(1 + 2 * 2.0)  # max(27 - 25, 10 - 9) = 2
    f[2] = 25.0
    _, _, p = force_correction(f, N, 17.5, 10.0, 25.0, 2.0)
    assert p == pytest.approx(1 + 2 * 1.0)


def test_f_equals_f_ref_is_defined():
    N = nullspace(_AT(np.zeros(6)))
    with np.errstate(all="raise"):
        alpha, delta_f, p = force_correction(np.full(8, 17.5), N, 17.5, 10.0, 25.0, 2.0)
        # also with p > 1 (f_ref outside the limits is not a valid setting, but must not divide
        # by zero either)
        alpha2, delta2, p2 = force_correction(np.full(8, 30.0), N, 30.0, 10.0, 25.0, 2.0)
    assert p == 1.0 and p2 == 11.0
    np.testing.assert_array_equal(alpha, 0.0)
    np.testing.assert_array_equal(delta2, 0.0)


def test_large_violation_does_not_overflow():
    N = nullspace(_AT(np.zeros(6)))
    f = np.full(8, 17.5)
    f[0] = 400.0  # p = 751: |f^|^p overflows float64 without the scaling
    with np.errstate(all="raise"):
        _, delta_f, p = force_correction(f, N, 17.5, 10.0, 25.0, 2.0)
    assert p == 751.0
    # skewed entirely towards the most-violating cable
    assert delta_f[0] == pytest.approx(-np.linalg.norm(f - 17.5))


# --- PID and offsets ----------------------------------------------------------------------------


def test_pid_known_sequence():
    T = 1e-3
    pid = Pid(2, T, K_p=2.0, K_i=10.0, K_d=0.5)
    alphas = [np.array([1.0, -1.0]) * k for k in (1, 2, 3)]
    betas = [pid.step(a) for a in alphas]
    # k=1: P 2, I 10*T*1, no D on the first sample
    np.testing.assert_allclose(betas[0], np.array([1, -1]) * (2.0 + 10 * T * 1))
    # k=2: P 4, I 10*T*(1+2), D 0.5*(2-1)/T
    np.testing.assert_allclose(betas[1], np.array([1, -1]) * (4.0 + 10 * T * 3 + 0.5 / T))
    np.testing.assert_allclose(betas[2], np.array([1, -1]) * (6.0 + 10 * T * 6 + 0.5 / T))
    pid.reset()
    np.testing.assert_allclose(pid.step(alphas[0]), betas[0])


def test_pid_filtered_derivative():
    T, T_f = 1e-3, 4e-3
    pid = Pid(1, T, K_p=0.0, K_i=0.0, K_d=1.0, T_f=T_f)
    pid.step(np.zeros(1))
    d = [pid.step(np.ones(1))[0] for _ in range(3)]
    # D_k = T_f/(T_f+T) D_{k-1} + (alpha_k - alpha_{k-1})/(T_f+T)
    assert d[0] == pytest.approx(1 / (T_f + T))
    assert d[1] == pytest.approx(T_f / (T_f + T) * d[0])


def test_pid_rejects_bad_sample_time():
    with pytest.raises(ValueError, match="sample time"):
        Pid(2, 0.0)


@given(poses, st.tuples(st.floats(-5, 5), st.floats(-5, 5)).map(np.array))
def test_offsets_change_forces_in_the_nullspace(x, beta):
    kin = inverse_kinematics(ROBOT, x, "pulley")
    N = nullspace(kin.AT)
    dl = length_offsets(kin.l, N, beta, ROBOT.k_c)
    # linear springs of stiffness k_c / l: force change -k_c dl / l = N beta, no net wrench
    df = -ROBOT.k_c * dl / kin.l
    np.testing.assert_allclose(df, N @ beta, atol=1e-12)
    np.testing.assert_allclose(kin.AT @ df, 0.0, atol=1e-11)


# --- the controller cycle -----------------------------------------------------------------------


def test_ik_mode_is_plain_inverse_kinematics():
    ctrl = FcnController(ROBOT, enable_fcn=False)
    x = np.array([0.1, 0.05, 0.0, 0.0, 0.0, 0.0])
    f = np.linspace(12, 23, 8)
    out = ctrl.step(x, f)
    np.testing.assert_array_equal(out.l_cmd, inverse_kinematics(ROBOT, x, "pulley").l)
    np.testing.assert_array_equal(out.beta, 0.0)
    assert out.f_mean == pytest.approx(f.mean())
    assert out.alpha_norm == pytest.approx(np.linalg.norm(out.alpha))


def test_fcn_loop_converges_on_a_spring_model():
    """Closed loop at a fixed pose with cables as linear springs: alpha -> 0, forces -> f_ref.

    f = f0 - (k_c / l) (l_cmd - l), f0 a feasible distribution with mean 20 N (A^T f0 = -g), and
    the forces measured one cycle late. The FCN shifts f inside the nullspace (the wrench stays
    the same) until alpha = N^T Delta f = 0, i.e. f as close to f_ref 1 as the nullspace allows.
    This checks the sign of the loop (Eq. 19). The toy plant has no dynamics, so K_d = 0: its
    one-cycle gain K_d / T = 6.3 would destabilize a plant that answers within one cycle.
    """
    x = np.array([0.05, -0.03, 0.02, 0.0, 0.0, 0.0])
    kin = inverse_kinematics(ROBOT, x, "pulley")
    g = ROBOT.gravity_wrench(np.eye(3))
    AT_pinv = np.linalg.pinv(kin.AT)
    f0 = 20.0 - AT_pinv @ (kin.AT @ np.full(8, 20.0) + g)
    ctrl = FcnController(ROBOT, K_d=0.0)
    f = f0.copy()
    norms = []
    for _ in range(3000):
        out = ctrl.step(x, f)
        f = f0 - ROBOT.k_c / kin.l * (out.l_cmd - kin.l)
        norms.append(out.alpha_norm)
    assert norms[-1] < 1e-3 * norms[0]
    np.testing.assert_allclose(kin.AT @ f, -g, atol=1e-9)
    f_best = 17.5 - AT_pinv @ (kin.AT @ np.full(8, 17.5) + g)
    np.testing.assert_allclose(f, f_best, atol=1e-3)


def test_controller_rejects_bad_model():
    with pytest.raises(ValueError, match="k_c"):
        FcnController(ROBOT, k_c=0.0)
    with pytest.raises(ValueError, match="f_min < f_max"):
        FcnController(ROBOT, f_min=30.0)


# --- the compiled kernels -----------------------------------------------------------------------


@given(poses)
def test_nullspace_is_lapacks_basis(x):
    """The Householder kernel reproduces LAPACK's dgeqrf/dorgqr basis (no change of the
    orientation inside the nullspace, so the first cycle's N is LAPACK's too)."""
    from scipy.linalg import lapack

    AT = _AT(x)
    qr, tau, _, info = lapack.dgeqrf(AT.T)
    assert info == 0
    full = np.zeros((8, 8))
    full[:, :6] = qr
    q, _, info = lapack.dorgqr(full, tau)
    assert info == 0
    np.testing.assert_allclose(nullspace(AT), q[:, 6:], rtol=0, atol=1e-13)


def _composed_cycle(ctrl_args, xs, fs):
    """The cycle from the public functions (the fused kernel must give the same bits)."""
    pid = Pid(2, ROBOT.cycle_time, T_f=ctrl_args.get("T_f", 0.0))
    N, out = None, []
    for x, f in zip(xs, fs, strict=True):
        kin = inverse_kinematics(ROBOT, x, "pulley")
        N = continuous_nullspace(kin.AT, N)
        alpha, _, p = force_correction(f, N, ROBOT.f_ref, ROBOT.f_min, ROBOT.f_max, 2.0)
        beta = pid.step(alpha)
        out.append((kin.l + length_offsets(kin.l, N, beta, ROBOT.k_c), alpha, beta, p))
    return out


@pytest.mark.parametrize("T_f", [0.0, 3e-3])
def test_fused_cycle_is_the_composition_of_the_public_functions(T_f):
    rng = np.random.default_rng(11)
    xs = _line(60)
    fs = ROBOT.f_ref + 6.0 * rng.standard_normal((len(xs), 8))  # some beyond the limits: p > 1
    # the supervisor would (rightly) see these forces jump: it is off for the composition
    ctrl = FcnController(ROBOT, T_f=T_f, supervisor=SupervisorParams.inactive())
    for got, (l_cmd, alpha, beta, p) in zip(
        (ctrl.step(x, f) for x, f in zip(xs, fs, strict=True)),
        _composed_cycle({"T_f": T_f}, xs, fs),
        strict=True,
    ):
        np.testing.assert_array_equal(got.l_cmd, l_cmd)
        np.testing.assert_array_equal(got.alpha, alpha)
        np.testing.assert_array_equal(got.beta, beta)
        assert got.p == p


_STATE = ("N", "beta", "f_ref", "supervisor_state")
_PID_STATE = ("integral", "derivative", "previous")


def _snapshot(ctrl) -> tuple:
    """Everything the controller carries from cycle to cycle (what the FMU state saves)."""
    return tuple(getattr(ctrl, n) for n in _STATE) + tuple(getattr(ctrl.pid, n) for n in _PID_STATE)


def _restore(ctrl, saved: tuple) -> None:
    for n, v in zip(_STATE + _PID_STATE, saved, strict=True):
        setattr(ctrl if n in _STATE else ctrl.pid, n, v)


def test_controller_state_is_a_snapshot_and_restores():
    """N, beta and the PID memory are handed out as copies; assigning them back resumes the
    run exactly (what the FMU's get/set FMU state does)."""
    xs = _line(40)
    f = np.linspace(12.0, 23.0, 8)
    ctrl = FcnController(ROBOT)
    assert ctrl.N is None and ctrl.pid.previous is None
    for x in xs[:20]:
        ctrl.step(x, f)
    saved = _snapshot(ctrl)
    first = [ctrl.step(x, f) for x in xs[20:]]
    assert not np.array_equal(ctrl.N, saved[0])  # the saved copy did not move with the run
    N_now = ctrl.N
    N_now[:] = 0.0  # changing a copy does not touch the controller
    assert np.abs(ctrl.N).max() > 0.1
    _restore(ctrl, saved)
    again = [ctrl.step(x, f) for x in xs[20:]]
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.l_cmd, b.l_cmd)
        np.testing.assert_array_equal(a.beta, b.beta)
    ctrl.reset()
    assert ctrl.N is None and ctrl.pid.previous is None
    np.testing.assert_array_equal(ctrl.beta, 0.0)


def test_step_rejects_bad_shapes():
    ctrl = FcnController(ROBOT)
    with pytest.raises(ValueError, match="shape"):
        ctrl.step(np.zeros(5), np.full(8, 17.5))
    with pytest.raises(ValueError, match="shape"):
        ctrl.step(np.zeros(6), np.full(7, 17.5))
    with pytest.raises(ValueError, match="kinematics model"):
        FcnController(ROBOT, kinematics="rope")
