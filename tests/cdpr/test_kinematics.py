"""Kinematics: pose conversions, point and pulley models, structure matrix, FK(IK(x)) = x."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr import (
    angular_velocity_matrix,
    cardan_angles,
    forward_kinematics,
    inverse_kinematics,
    ipanema_mini,
    length_jacobian,
    rotation_matrix,
)
from cdpr.jit import njit
from cdpr.kinematics import (
    IK_OK,
    exit_points,
    ik_pose_kernel,
    kinematics_arrays,
    structure_matrix,
    uses_pulleys,
)

ROBOT = ipanema_mini()

# poses well inside the frame: |r| up to 0.2 m, angles up to 0.3 rad
positions = st.tuples(*[st.floats(-0.2, 0.2)] * 2, st.floats(-0.15, 0.15))
angles = st.tuples(*[st.floats(-0.3, 0.3)] * 3)
poses = st.builds(lambda r, a: np.array(r + a), positions, angles)

# Compile the kernels while the module is collected: a first call with a cold compile cache
# takes seconds and would exceed hypothesis' 200 ms deadline inside an example.
for _model in ("point", "pulley"):
    inverse_kinematics(ROBOT, np.zeros(6), _model)
angular_velocity_matrix(np.zeros(3))
structure_matrix(np.ones((8, 3)), np.ones((8, 3)))


@given(angles)
def test_cardan_roundtrip(phi):
    R = rotation_matrix(np.array(phi))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(cardan_angles(R), phi, atol=1e-12)


def test_rotation_matrix_is_xyz_order():
    a, b, c = 0.3, -0.2, 0.5
    rx = rotation_matrix(np.array([a, 0, 0]))
    ry = rotation_matrix(np.array([0, b, 0]))
    rz = rotation_matrix(np.array([0, 0, c]))
    np.testing.assert_allclose(rotation_matrix(np.array([a, b, c])), rx @ ry @ rz, atol=1e-15)
    assert rx[1, 2] == pytest.approx(-np.sin(a))


@given(angles, st.tuples(*[st.floats(-1, 1)] * 3))
def test_angular_velocity_matrix(phi, dphi):
    phi, dphi = np.array(phi), np.array(dphi)
    h = 1e-6
    dR = (rotation_matrix(phi + h * dphi) - rotation_matrix(phi - h * dphi)) / (2 * h)
    W = dR @ rotation_matrix(phi).T  # skew(omega)
    omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(angular_velocity_matrix(phi) @ dphi, omega, atol=1e-8)


def test_point_model_is_eq1_at_origin():
    kin = inverse_kinematics(ROBOT, np.zeros(6), "point")
    d = ROBOT.a - ROBOT.b
    np.testing.assert_allclose(kin.l, np.linalg.norm(d, axis=1), rtol=1e-15)
    np.testing.assert_allclose(kin.u, d / kin.l[:, None])
    np.testing.assert_allclose(kin.AT[3:], np.cross(ROBOT.b, kin.u).T, atol=1e-15)
    assert np.linalg.matrix_rank(kin.AT) == 6


@given(poses)
def test_structure_matrix_columns(x):
    kin = inverse_kinematics(ROBOT, x, "pulley")
    np.testing.assert_allclose(np.linalg.norm(kin.AT[:3], axis=0), 1.0, rtol=1e-12)
    np.testing.assert_allclose(kin.AT[3:], np.cross(kin.Rb, kin.u).T, atol=1e-14)


@given(poses)
def test_pulley_model_reduces_to_point_model(x):
    tiny = ROBOT.with_(pulley_radius=np.full(ROBOT.m, 1e-10))
    pulley = inverse_kinematics(tiny, x, "pulley")
    point = inverse_kinematics(ROBOT, x, "point")
    np.testing.assert_allclose(pulley.l, point.l, atol=1e-9)
    np.testing.assert_allclose(pulley.AT, point.AT, atol=1e-8)


def test_pulley_radius_convergence_is_first_order():
    x = np.array([0.1, -0.05, 0.02, 0.05, 0.0, -0.1])
    point = inverse_kinematics(ROBOT, x, "point").l
    gaps = [
        np.abs(
            inverse_kinematics(ROBOT.with_(pulley_radius=np.full(8, rp)), x, "pulley").l - point
        ).max()
        for rp in (1e-2, 1e-3, 1e-4)
    ]
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[1] / gaps[2] == pytest.approx(10.0, rel=0.05)


@pytest.mark.parametrize("model", ["point", "pulley"])
@settings(max_examples=40)
@given(x=poses)
def test_length_jacobian_is_minus_structure_matrix(model, x):
    """dl/dx by central differences matches -A diag(I, E(phi)): dl/dt = -A [v; omega]."""
    kin = inverse_kinematics(ROBOT, x, model)
    h = 1e-6
    fd = np.column_stack(
        [
            (
                inverse_kinematics(ROBOT, x + h * e, model).l
                - inverse_kinematics(ROBOT, x - h * e, model).l
            )
            / (2 * h)
            for e in np.eye(6)
        ]
    )
    np.testing.assert_allclose(length_jacobian(kin, x), fd, atol=1e-8)


def test_pulley_geometry_is_tangent():
    x = np.array([0.12, 0.1, -0.05, 0.0, 0.1, 0.0])
    kin = inverse_kinematics(ROBOT, x, "pulley")
    t = exit_points(ROBOT, kin)
    B = x[:3] + kin.Rb
    # the free cable runs from B to the tangent point along u, length l - r_p phi
    free = t - B
    np.testing.assert_allclose(free / np.linalg.norm(free, axis=1)[:, None], kin.u, atol=1e-12)
    np.testing.assert_allclose(
        np.linalg.norm(free, axis=1) + ROBOT.pulley_radius * kin.wrap, kin.l, atol=1e-12
    )
    # the tangent point lies on the pulley circle, and the cable is perpendicular to its radius.
    # t - c cancels coordinates of up to |a| = 0.53 m to a radius r_p = 0.01 m: a relative error
    # of a few eps |a| / r_p ~ 1e-14 (2.2e-15 measured; rel=1e-12 bound), and the dot product
    # with the unit u an absolute one of a few eps |a| ~ 4e-16 m (3.4e-17 measured; 1e-14 bound)
    centre_dir = np.cross(ROBOT.swivel_axis, np.cross(free, ROBOT.swivel_axis))
    del centre_dir  # (plane check below is enough)
    for i in range(ROBOT.m):
        e_w = ROBOT.swivel_axis[i]
        perp = (B[i] - ROBOT.a[i]) - ((B[i] - ROBOT.a[i]) @ e_w) * e_w
        c = ROBOT.a[i] + ROBOT.pulley_radius[i] * perp / np.linalg.norm(perp)
        assert np.linalg.norm(t[i] - c) == pytest.approx(ROBOT.pulley_radius[i], rel=1e-12)
        assert (t[i] - c) @ kin.u[i] == pytest.approx(0.0, abs=1e-14)


@pytest.mark.parametrize("model", ["point", "pulley"])
@settings(max_examples=30, deadline=None)
@given(x=poses)
def test_forward_kinematics_inverts_inverse(model, x):
    l = inverse_kinematics(ROBOT, x, model).l
    np.testing.assert_allclose(forward_kinematics(ROBOT, l, None, model), x, atol=1e-9)


def test_bad_pose_shape_and_model():
    with pytest.raises(ValueError, match="shape"):
        inverse_kinematics(ROBOT, np.zeros(5))
    with pytest.raises(ValueError, match="kinematics model"):
        inverse_kinematics(ROBOT, np.zeros(6), "rope")


# --- the kernels --------------------------------------------------------------------------------


@njit
def _ik_lengths_from_kernel(geo, pulley, xs, out):
    """What a compiled caller (the plant) does: the kernel on plain arrays, in a loop."""
    m = geo.shape[1]
    R = np.empty((3, 3))
    AT, RbT, wrap = np.empty((6, m)), np.empty((3, m)), np.empty(m)
    for k in range(xs.shape[0]):
        status = ik_pose_kernel(geo, pulley, xs[k], R, out[k], AT, RbT, wrap)
        if status != IK_OK:
            return status
    return IK_OK


@pytest.mark.parametrize("model", ["point", "pulley"])
def test_kernel_called_from_compiled_code(model):
    rng = np.random.default_rng(4)
    xs = np.hstack([rng.uniform(-0.2, 0.2, (50, 3)), rng.uniform(-0.3, 0.3, (50, 3))])
    out = np.empty((50, ROBOT.m))
    pulley = uses_pulleys(ROBOT, model)
    assert _ik_lengths_from_kernel(kinematics_arrays(ROBOT), pulley, xs, out) == IK_OK
    for x, l in zip(xs, out, strict=True):
        np.testing.assert_array_equal(l, inverse_kinematics(ROBOT, x, model).l)


def test_pose_and_rotation_forms_agree():
    x = np.array([0.1, -0.05, 0.02, 0.05, 0.1, -0.1])
    a = inverse_kinematics(ROBOT, x)
    b = inverse_kinematics(ROBOT, r=x[:3], R=rotation_matrix(x[3:]))
    for name in ("l", "u", "Rb", "AT", "wrap"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(structure_matrix(a.u, a.Rb), a.AT)


def test_undefined_pulley_model_names_the_cable():
    a3, b3 = ROBOT.a[2], ROBOT.b[2]
    on_axis = np.array([*(a3 - b3 + 0.2 * ROBOT.swivel_axis[2]), 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="distal anchor 3 lies on its swivel axis"):
        inverse_kinematics(ROBOT, on_axis)
    perp = np.cross(ROBOT.swivel_axis[2], [1.0, 0.0, 0.0])
    inside = np.array(
        [*(a3 - b3 + 0.5 * ROBOT.pulley_radius[2] * perp / np.linalg.norm(perp)), 0, 0, 0]
    )
    with pytest.raises(ValueError, match="distal anchor 3 lies inside its pulley"):
        inverse_kinematics(ROBOT, inside)
    inverse_kinematics(ROBOT, inside, "point")  # the point model is defined there
