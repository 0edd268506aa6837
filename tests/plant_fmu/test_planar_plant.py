"""The plant of a planar robot (issue 20): the shipped KNTU planar robot (n = 3: x, y, rotation
theta about z; 4 cables; gravity normal to the plane), embedded as spatial with z, a, b locked.

Checked here: the rest at home with the IK command (the plane carries the weight, the cables see
none of it); the locked coordinates stay exactly 0 through a motion with a payload off the plane
and an external wrench with locked components; the plant's accelerations against a 2-D rigid
body computed here from planar formulas alone; the integrator against Radau on the reduced
(free) system; force mode; bad poses refused by name.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cdpr import inverse_kinematics, ipanema_mini, shipped_robot
from plant_fmu.errors import PlantInputError, PlantParameterError
from plant_fmu.model import CdprPlant
from plant_fmu.params import DriveParams
from plant_fmu.statics import static_equilibrium

ROBOT = shipped_robot("kntu_planar")
DT = 1e-3
EPS = np.finfo(float).eps
POSE_LOCKED = [2, 3, 4]  # z, a, b in y (and in the pose [x, y, z, a, b, c])
LOCKED = [2, 3, 4, 8, 9, 10]  # ... and v_z, omega_x, omega_y


def locked_exactly_zero(p: CdprPlant) -> bool:
    """The locked state components and outputs are exactly 0 (-0.0 counts as 0)."""
    y = p.y
    return bool(
        np.all(y[LOCKED] == 0.0)
        and p.r[2] == 0.0
        and np.all(p.phi[:2] == 0.0)
        and p.v[2] == 0.0
        and np.all(p.omega[:2] == 0.0)
    )


def ramp(t: float, T: float) -> float:
    """Smooth 0 -> 1 over [0, T] (cosine), then 1."""
    return 0.5 * (1.0 - math.cos(math.pi * min(max(t, 0.0), T) / T))


def test_rests_at_home_with_the_ik_pretension():
    """At home with l_cmd = IK(home) the plant rests at home with every cable at f_ref: the
    calibration's f_cal = f_ref 1 - A^+ (A^T f_ref 1 + g) needs no correction because the only
    load, the 49 N weight along -z, is normal to the plane and taken by it."""
    p = CdprPlant(ROBOT, errors="none")
    np.testing.assert_array_equal(p.l_cmd, inverse_kinematics(ROBOT, np.zeros(6)).l)
    assert ROBOT.mass * abs(ROBOT.gravity[2]) > 40.0  # there is a weight, normal to the plane
    # The rest pose solves Eq. 3 to the statics' round-off acceptance (1e-8 N); the symmetric
    # geometry gives A^T 1 = 0 to a few eps, so f_cal = f_ref to ~1e-13 N. 1e-9 N bounds both
    # with margin (a 1e-8 N residual on the ~5e4 N/m cable stiffness is ~1e-13 m of motion).
    np.testing.assert_allclose(p.calib.f_cal, ROBOT.f_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(p.f_true, ROBOT.f_ref, rtol=0, atol=1e-9)
    assert locked_exactly_zero(p)
    # no cable pulls out of the plane: g_xyz's z component (Eq. 22) is exactly 0
    assert p.g_xyz[2] == 0.0
    for _ in range(300):
        p.step(DT)
        assert locked_exactly_zero(p)
    # still at rest: the residual force of the rest (<= 1e-8 N) moves the 5 kg platform by less
    # than 1e-8 N / (k_c / l ~ 5e4 N/m) ~ 1e-13 m; 1e-10 m / 1e-9 N are bounds with margin
    np.testing.assert_allclose(p.r, 0.0, rtol=0, atol=1e-10)
    np.testing.assert_allclose(p.phi, 0.0, rtol=0, atol=1e-10)
    np.testing.assert_allclose(p.f_true, ROBOT.f_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(p.f, ROBOT.f_ref, rtol=0, atol=1e-9)


def test_locked_coordinates_stay_exactly_zero_through_a_motion_with_payload():
    """A 0.3 s move to (x, y, theta) = (50 mm, -30 mm, 0.1 rad) with the IK command, a 1 kg
    payload 0.1 m above the plane placed mid-motion, and an external wrench with components in
    every direction (the locked ones taken by the plane): z, a, b and v_z, omega_x, omega_y stay
    exactly 0 at every step, while the free coordinates follow the command."""
    p = CdprPlant(ROBOT)
    goal = np.array([0.05, -0.03, 0.1])
    f_seen = []
    for k in range(600):
        t = (k + 1) * DT
        x = ROBOT.spatial_pose(ramp(t, 0.3) * goal)
        p.l_cmd = inverse_kinematics(ROBOT, x).l
        if k == 150:
            p.payload_mass = 1.0
            p.payload_offset = np.array([0.05, -0.03, 0.1])
        if k == 200:
            p.w_ext = np.array([1.5, -2.0, 7.0, 0.3, -0.2, 0.25])
        p.step(DT)
        assert locked_exactly_zero(p), (k, p.y[LOCKED])
        f_seen.append(p.f_true)
    f_seen = np.array(f_seen)
    assert np.ptp(f_seen) > 5.0  # the motion really loads the cables
    # At rest at the goal: the pose error is the in-plane wrench 1.5 .. 2 N (and the payload
    # shifting the centre of mass) on the cables' stiffness, ~2 N / 5e4 N/m ~ 4e-5 m, plus the
    # calibration's small pretension error off home: well inside 1 mm / 10 mrad.
    free = p.y[[0, 1, 5]]
    np.testing.assert_allclose(free, goal, rtol=0, atol=1e-3)
    assert np.max(np.abs(p.v)) < 1e-4  # settled
    # the state round trip keeps the locked coordinates at 0 too
    s = p.get_state()
    p.step(DT)
    a = p.get_state()
    p.set_state(s)
    p.step(DT)
    np.testing.assert_array_equal(p.get_state(), a)


def planar_accelerations(p: CdprPlant, y: np.ndarray) -> tuple[np.ndarray, ...]:
    """(forces f, [a_x, a_y, theta''], the 3 x 3 mass matrix A, lengths l, L0) of the platform
    at state y from 2-D formulas only:
    point anchors in the plane, Eq. 7 for the forces, and the planar rigid body about the
    platform origin O with its centre of mass at rho = R c_t (c_t: platform and payload, its
    in-plane part; a payload above the plane changes only the locked rows):

        m_t (a + alpha perp(rho) - w^2 rho) = F,     I_O alpha + m_t rho x a = M_O,
        F = sum f_i u_i + m_t g_xy + w_ext[x, y],  M_O = sum (R b_i) x f_i u_i + rho x m_t g_xy
            + w_ext[c]

    with perp(rho) = (-rho_y, rho_x) and I_O = I_zz + m_p |c_p|^2 + m_q |o_xy|^2.
    """
    t = p.true_robot
    m = t.m
    rw, k_c, eta = t.winch_radius, t.k_c, t.eta
    x, yy, th = y[0], y[1], y[5]
    vx, vy, w = y[6], y[7], y[11]
    c, s = math.cos(th), math.sin(th)
    R = np.array([[c, -s], [s, c]])
    Rb = t.b[:, :2] @ R.T
    d = t.a[:, :2] - np.array([x, yy]) - Rb
    length = np.linalg.norm(d, axis=1)
    u = d / length[:, None]
    # velocity of the distal anchor: v + w x R b = v + w (-Rb_y, Rb_x)
    vb = np.array([vx, vy]) + w * np.stack([-Rb[:, 1], Rb[:, 0]], axis=1)
    dl = -np.sum(u * vb, axis=1)
    L0 = rw * y[12 : 12 + m]
    f = np.maximum(0.0, (k_c * (length - L0) + eta * (dl - rw * y[12 + m : 12 + 2 * m])) / L0)
    mp, mq = t.mass, p.payload_mass
    cp, o = t.center_of_mass[:2], p.payload_offset[:2]
    m_t = mp + mq
    c_t = (mp * cp + mq * o) / m_t
    I_O = t.inertia[2, 2] + mp * cp @ cp + mq * o @ o
    rho = R @ c_t
    g = t.gravity[:2]
    we = p.w_ext
    fu = f[:, None] * u
    F = fu.sum(axis=0) + m_t * g + we[:2]
    M = np.sum(Rb[:, 0] * fu[:, 1] - Rb[:, 1] * fu[:, 0])
    M += m_t * (rho[0] * g[1] - rho[1] * g[0]) + we[5]
    A = np.array(
        [
            [m_t, 0.0, -m_t * rho[1]],
            [0.0, m_t, m_t * rho[0]],
            [-m_t * rho[1], m_t * rho[0], I_O],
        ]
    )
    rhs = np.array([F[0] + m_t * w * w * rho[0], F[1] + m_t * w * w * rho[1], M])
    return f, np.linalg.solve(A, rhs), A, length, L0


CASES = {
    "horizontal": (ROBOT, 0.0, np.zeros(3), np.zeros(6)),
    # a payload 0.12 m above the plane off the centre: the body-frame mass matrix couples the
    # free v_x, v_y with the locked tilts (m c_z terms), so M_ff^-1 differs from (M^-1)_ff
    "payload above the plane": (
        ROBOT,
        1.0,
        np.array([0.05, -0.03, 0.12]),
        np.array([1.5, -2.0, 7.0, 0.3, -0.2, 0.25]),
    ),
    # the same robot standing vertically (gravity in the plane, along -y): the cables carry
    # the weight
    "vertical": (
        ROBOT.with_(gravity=np.array([0.0, -9.81, 0.0])),
        0.5,
        np.array([0.08, 0.02, 0.0]),
        np.array([0.0, 1.0, 0.0, 0.0, 0.0, -0.1]),
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_accelerations_match_a_planar_rigid_body(case):
    """dv/dt and domega_z/dt of the plant (its rhs, 6-DoF kernels with the planar constraint)
    against the 2-D computation above, at states off equilibrium with velocity and spin."""
    robot, mq, offset, w_ext = CASES[case]
    p = CdprPlant(robot, x0=np.array([0.2, 0.1, 0.2]))
    p.payload_mass = mq
    p.payload_offset = offset
    p.w_ext = w_ext
    p.reset()
    L = p.state_layout()
    rng = np.random.default_rng(3)
    for _ in range(3):
        st = p.get_state()
        y = st[1 : 1 + p.n_y]
        # stretch the cables unevenly (true k_c / l ~ 6.5e4 N/m: up to ~10 N each)
        y[[0, 1]] += rng.uniform(-1e-4, 1e-4, 2)
        y[5] += rng.uniform(-5e-4, 5e-4)
        # moving, spinning, winches turning (damping eta dl / l ~ 340 N s/m: up to ~10 N)
        y[[6, 7]] = rng.uniform(-0.02, 0.02, 2)
        y[11] = rng.uniform(-0.1, 0.1)
        y[12 + p.m : 12 + 2 * p.m] = rng.uniform(-0.5, 0.5, p.m)
        assert L["r"].start == 1
        p.set_state(st)
        dy = p.rhs(p.time, y)
        f, acc, A, length, L0 = planar_accelerations(p, y)
        assert np.all(f > 1.0)  # all taut: the clip of Eq. 7 is not what is compared
        # Forces: l and L0 carry a few rounding errors each (relative eps); k_c (l - L0) / L0
        # amplifies an absolute length error by k_c / L0. 8 eps l k_c / L0 bounds it.
        tol_f = 8.0 * EPS * np.max(length * p.true_robot.k_c / L0)
        np.testing.assert_allclose(p.f_true, f, rtol=0, atol=tol_f)
        # Accelerations: the force error through the unit directions (sum over m cables, arm
        # <= |b| <= 1 m) plus a few roundings of F, through A^-1: |A^-1| (m tol_f + 16 eps
        # |F|-scale), and the solve's own cond(A) eps |acc|.
        F_scale = np.sum(np.abs(f)) + A[0, 0] * 10.0 + np.max(np.abs(w_ext))
        Ainv = np.linalg.norm(np.linalg.inv(A), 2)
        tol_a = Ainv * (p.m * tol_f + 16.0 * EPS * F_scale) + np.linalg.cond(A) * EPS * np.max(
            np.abs(acc)
        )
        got = dy[[6, 7, 11]]
        assert np.max(np.abs(acc)) > 1.0  # a real acceleration is compared
        np.testing.assert_allclose(got, acc, rtol=0, atol=10.0 * tol_a)
        # the locked rates are exactly 0, the pose rates are the velocities
        assert np.all(dy[LOCKED] == 0.0)
        np.testing.assert_array_equal(dy[[0, 1, 5]], y[[6, 7, 11]])


def test_energy_conserved_without_dissipation_the_plane_does_no_work():
    """As test_model.py's energy test for the Mini, on the vertical variant (gravity in the
    plane, so the potential changes) with a payload above the plane: eta = 0, nu = 0, winches
    on lossless torsion springs (k_theta 100 N m/rad: the Mini's 2 N m/rad scaled so that the
    cables stay taut under the 54 N weight). The plane's reaction acts only along the locked
    velocities, which are exactly 0, so it does no work: E stays within the Mini test's 0.1 %
    of the oscillation energy over 1 s (ROS2 at 25 us substeps)."""
    rob = ROBOT.with_(eta=0.0, winch_friction=0.0, gravity=np.array([0.0, -9.81, 0.0]))
    drive = DriveParams(kp=0.0, kv=0.0, ki=0.0, k_theta=100.0)
    p = CdprPlant(rob, errors="none", drive=drive, internal_step=2.5e-5)
    p.payload_mass = 0.5
    p.payload_offset = np.array([0.08, 0.02, 0.1])
    p.reset()
    e_eq = sum(p.energy().values())
    s = p.get_state()
    lay = p.state_layout()
    s[lay["r"]] += [1e-4, -5e-5, 0.0]
    s[lay["omega"]] += [0.0, 0.0, 0.05]
    s[lay["dtheta"]] += 0.05
    p.set_state(s)
    e0 = sum(p.energy().values())
    e_osc = e0 - e_eq
    assert e_osc > 1e-4
    dev = wk = 0.0
    for _ in range(1000):
        p.step(DT)
        en = p.energy()
        dev = max(dev, abs(sum(en.values()) - e0))
        wk = max(wk, en["winch_kinetic"])
        assert locked_exactly_zero(p)
    print(f"energy: E_osc = {e_osc:.3e} J, max |E - E0| = {dev:.3e} J ({100 * dev / e_osc:.4f} %)")
    assert wk > 1e-5  # the winches really take part
    assert dev < 1e-3 * e_osc


@pytest.mark.slow
def test_steps_match_radau_on_the_free_system():
    """The ROS2 W-method steps (W with identity rows for the locked DoFs) against Radau (rtol
    1e-9) of the reduced system, the free states only, on a 0.3 s move with a payload above
    the plane. Bound: the 0.05 N of the Mini's reference test (test_model.py), which the model
    docstring's accuracy claim (0.03 N at the default internal step) rests on."""
    p, ref = CdprPlant(ROBOT), CdprPlant(ROBOT)
    for q in (p, ref):
        q.payload_mass = 1.0
        q.payload_offset = np.array([0.05, -0.03, 0.1])
        q.reset()
    free = np.array([j for j in range(ref.n_y) if j not in LOCKED])

    def reduced(t: float, yr: np.ndarray) -> np.ndarray:
        y = np.zeros(ref.n_y)
        y[free] = yr
        return ref.rhs(t, y)[free]

    goal = np.array([0.05, -0.03, 0.1])
    yr = ref.y[free]
    err, fmin, fmax = 0.0, np.inf, -np.inf
    for k in range(120):
        t = (k + 1) * DT
        lc = inverse_kinematics(ROBOT, ROBOT.spatial_pose(ramp(t, 0.3) * goal)).l
        p.l_cmd = lc
        p.step(DT)
        ref.l_cmd = lc
        ref.begin_interval(DT)
        sol = solve_ivp(reduced, (k * DT, t), yr, method="Radau", rtol=1e-9, atol=1e-12)
        assert sol.success
        yr = sol.y[:, -1]
        ref._time = t
        ref._l_prev[:] = lc
        y = np.zeros(ref.n_y)
        y[free] = yr
        f_ref = ref._cable_forces(y, ref._geometry(y))[0]
        err = max(err, float(np.max(np.abs(p.f_true - f_ref))))
        fmin, fmax = min(fmin, f_ref.min()), max(fmax, f_ref.max())
        assert locked_exactly_zero(p)
    print(f"max force error vs Radau: {err:.4f} N (forces {fmin:.1f} .. {fmax:.1f} N)")
    assert fmax - fmin > 5.0  # the motion really changes the forces
    assert err < 0.05


def test_force_mode_produces_the_commanded_forces():
    """actuation = 1: the drives make the torque of f_cmd. A balanced command (40 N in every
    cable: A^T 1 = 0 at home by symmetry) leaves the platform at home and the cables settle at
    f_cmd; an unbalanced one accelerates the platform in the plane along A_f^T f_cmd, with the
    locked coordinates still exactly 0."""
    p = CdprPlant(ROBOT)
    p.actuation = 1
    p.f_cmd = np.full(ROBOT.m, 40.0)
    for _ in range(400):
        p.step(DT)
    # the force loop settles with the cable's stiffness over its damping, eta / k_c ~ 7 ms per
    # e-fold: after 0.4 s the transient is e^-50 of the 7.5 N step; what is left is the
    # round-off of the winch equilibrium r_w f = r_w f_cmd (~1e-12 N)
    np.testing.assert_allclose(p.f_true, 40.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(p.r, 0.0, rtol=0, atol=1e-10)
    assert locked_exactly_zero(p)
    f_cmd = np.array([40.0, 30.0, 50.0, 40.0])
    W = ROBOT.dof_rows(p.AT) @ f_cmd  # in-plane wrench the command makes at home
    p.f_cmd = f_cmd
    for _ in range(60):
        p.step(DT)
        assert locked_exactly_zero(p)
    v = p.y[[6, 7, 11]]
    # moving along the commanded net force (direction; its size is reached only as the
    # cables follow the command)
    assert float(v[:2] @ W[:2]) > 0.9 * np.linalg.norm(v[:2]) * np.linalg.norm(W[:2])


@pytest.mark.parametrize(
    ("x0", "name"),
    [
        ([0.0, 0.0, 0.01, 0.0, 0.0, 0.0], "z"),
        ([0.0, 0.0, 0.0, 0.1, 0.0, 0.0], "a (rotation about x)"),
        ([0.1, 0.0, 0.0, 0.0, -0.1, 0.2], "b (rotation about y)"),
    ],
)
def test_poses_with_locked_coordinates_are_refused(x0, name):
    with pytest.raises(PlantParameterError, match=r"parameter 'x0': " + re.escape(name)):
        CdprPlant(ROBOT, x0=np.array(x0))
    L0 = inverse_kinematics(ROBOT, np.zeros(6)).l
    with pytest.raises(PlantParameterError, match=re.escape(name)):
        static_equilibrium(ROBOT, L0, np.array(x0))


def test_set_state_with_locked_motion_is_refused_and_planar_x0_accepted():
    p = CdprPlant(ROBOT, x0=np.array([0.1, -0.05, 0.2]))  # the planar pose [x, y, theta]
    np.testing.assert_array_equal(p.x0, [0.1, -0.05, 0.0, 0.0, 0.0, 0.2])
    np.testing.assert_allclose(p.y[[0, 1, 5]], [0.1, -0.05, 0.2], atol=1e-3)
    s = p.get_state()
    for j, name in ((3, "z"), (9, "v_z"), (10, "omega_x")):  # state = [t; y; ...]
        bad = s.copy()
        bad[j] = 1e-3
        with pytest.raises(PlantInputError, match=name):
            p.set_state(bad)
    np.testing.assert_array_equal(p.get_state(), s)  # unchanged by the refused ones


def test_spatial_robot_keeps_its_tilts():
    """The planar rule applies to planar robots only: the Mini accepts a tilted x0."""
    p = CdprPlant(ipanema_mini(), x0=np.array([0.0, 0.0, 0.01, 0.02, 0.0, 0.0]))
    assert abs(p.phi[0] - 0.02) < 1e-3


@pytest.fixture(scope="module")
def planar_plant_fmu(tmp_path_factory: pytest.TempPathFactory):
    """CdprPlant.fmu built for the KNTU planar robot (the plant alone)."""
    from sims.cosim.build import FMUS, build_fmu

    spec = next(s for s in FMUS if s.script.startswith("plant_fmu/"))
    return build_fmu(spec, tmp_path_factory.mktemp("planar_plant"), robot_file=ROBOT.source)


def test_planar_plant_fmu_runs_alone_on_its_start_values(planar_plant_fmu):
    """The FMU built for the planar robot: m = 4 ports, start values of that robot, 0.2 s alone
    (fmpy) at rest at home with f_ref in every cable and the locked outputs exactly 0; an x0
    with a locked coordinate fails initialization with a message naming it."""
    from fmpy import read_model_description, simulate_fmu

    md = read_model_description(str(planar_plant_fmu))
    names = [v.name for v in md.modelVariables]
    assert [n for n in names if n.startswith("f[")] == [f"f[{i}]" for i in range(1, ROBOT.m + 1)]
    res = simulate_fmu(str(planar_plant_fmu), stop_time=0.2)
    assert res["time"][-1] == pytest.approx(0.2)
    for i in range(1, ROBOT.m + 1):
        # as test_rests_at_home_with_the_ik_pretension, through the FMU
        np.testing.assert_allclose(res[f"f[{i}]"], ROBOT.f_ref, rtol=0, atol=1e-9)
    for name in ("r[3]", "phi[1]", "phi[2]", "v[3]", "omega[1]", "omega[2]", "g_xyz[3]"):
        assert np.all(res[name] == 0.0), name
    logged = []
    with pytest.raises(Exception, match="fmi2ExitInitializationMode"):
        simulate_fmu(
            str(planar_plant_fmu),
            stop_time=0.01,
            start_values={"x0[4]": 0.05},
            logger=lambda *args: logged.append(bytes(args[-1]).decode()),
        )
    assert any("parameter 'x0': a (rotation about x)" in m for m in logged), logged
