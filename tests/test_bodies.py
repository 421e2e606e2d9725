"""Rigid-body integration, eq. (6): conservation, constraints, exactness where expected."""
import math

import numpy as np
import pytest

from fdfem.dem.quaternion import axis_angle_quat, quat_multiply, quat_to_matrix
from fdfem.dem.rigid import BodySpec, RigidBodies
from fdfem.dem.massprops import box_mass_properties

pytestmark = pytest.mark.serial


def _no_force(bodies):
    bodies.force[:] = 0.0
    bodies.torque[:] = 0.0


def _top(dt, steps, inertia=(1.0, 2.0, 3.0), omega=(1.0, 0.2, 0.5), q0=None):
    q0 = axis_angle_quat([1, -2, 0.5], 0.9) if q0 is None else q0
    spec = BodySpec("top", 1.0, np.diag(inertia), (0, 0, 0), 1.0, orientation=q0)
    b = RigidBodies(3, [spec])
    r = quat_to_matrix(b.quat[0])
    b.set_velocity(0, (0, 0, 0), r @ np.asarray(omega))  # omega given in the body frame
    e0, l0 = b.kinetic_energy(), b.angular_momentum()
    de, dl = 0.0, 0.0
    for k in range(steps):
        b.step(dt, _no_force)
        if k % 10 == 9 or k == steps - 1:  # sampled: the error oscillates slowly
            de = max(de, abs(b.kinetic_energy() / e0 - 1))
            dl = max(dl, np.linalg.norm(b.angular_momentum() - l0) / np.linalg.norm(l0))
    return b, de, dl


def test_torque_free_asymmetric_top_conserves_energy_and_momentum():
    b, de, dl = _top(7e-4, 10_000)
    assert de < 1e-8 and dl < 1e-8
    assert abs(np.linalg.norm(b.quat[0]) - 1) < 1e-14
    # second order: halving dt divides the (bounded) energy error by 4
    _, de1, _ = _top(4e-3, 1000)
    _, de2, _ = _top(2e-3, 2000)
    assert 3.5 < de1 / de2 < 4.5


def test_top_tumbles_like_euler_equations():
    """Against a fine RK4 solution of the body-frame Euler equations (gyroscopic term)."""
    inertia = np.array([1.0, 2.0, 3.0])
    w = np.array([1.0, 0.2, 0.5])
    def rhs(w):
        return np.array([(inertia[1] - inertia[2]) * w[1] * w[2] / inertia[0],
                         (inertia[2] - inertia[0]) * w[2] * w[0] / inertia[1],
                         (inertia[0] - inertia[1]) * w[0] * w[1] / inertia[2]])
    h, t_end = 1e-3, 5.0
    for _ in range(int(round(t_end / h))):
        k1 = rhs(w); k2 = rhs(w + h / 2 * k1); k3 = rhs(w + h / 2 * k2); k4 = rhs(w + h * k3)
        w = w + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    b, _, _ = _top(1e-3, 5000, q0=np.array([1.0, 0, 0, 0]))
    w_body = quat_to_matrix(b.quat[0]).T @ b.omega[0]
    np.testing.assert_allclose(w_body, w, atol=2e-5)


def test_constant_force_is_integrated_exactly_and_2d_stays_planar():
    specs = [BodySpec("a", 2.0, np.eye(3) * 0.1, (1, 2, 0), 0.1, velocity=(0.5, -1, 0))]
    b = RigidBodies(2, specs)
    g = np.array([0.3, -9.81, 7.0])  # the z part must be ignored in 2D
    def gravity(bodies):
        bodies.force[:] = bodies.mass[:, None] * g
        bodies.torque[:] = (0, 0, 0.05)
    gravity(b)
    dt, n = 0.01, 100
    for k in range(n):
        b.step(dt, gravity, t=k * dt)
    t = dt * n
    np.testing.assert_allclose(b.position[0, :2], [1 + 0.5 * t + 0.15 * t * t, 2 - t - 9.81 / 2 * t * t],
                               rtol=1e-12)
    assert b.position[0, 2] == 0 and b.velocity[0, 2] == 0
    assert b.omega[0, 2] == pytest.approx(0.05 / 0.1 * t, rel=1e-12)
    assert b.angle()[0] == pytest.approx(0.5 * 0.5 * t * t, rel=1e-9)


def test_axis_constraint_one_dof():
    """A box pinned on a tilted axis through its centre: w = (t.a) t / I_a, no other motion."""
    m, i0 = box_mass_properties((0.2, 0.4, 0.6), 100.0)
    axis = np.array([1.0, 1.0, 0.5]) / 1.5
    spec = BodySpec("impeller", m, i0, (0.5, 0.5, 0.5), 0.4, motion="axis", axis=axis,
                    orientation=axis_angle_quat([0, 1, 0], 0.3))
    b = RigidBodies(3, [spec])
    r = quat_to_matrix(b.shape_orientation()[0])
    i_a = axis @ r @ i0 @ r.T @ axis
    torque = np.array([0.3, -0.1, 2.0])
    def forces(bodies):
        bodies.force[:] = (5.0, 5.0, 5.0)
        bodies.torque[:] = torque
    forces(b)
    dt, n = 1e-3, 2000
    for _ in range(n):
        b.step(dt, forces)
    t = dt * n
    w = (torque @ axis) / i_a * t
    np.testing.assert_allclose(b.omega[0], w * axis, rtol=1e-10)
    np.testing.assert_allclose(b.position[0], 0.5)
    # the body turned by w t / 2 about the axis
    q_expect = quat_multiply(axis_angle_quat(axis, 0.5 * w * t), axis_angle_quat([0, 1, 0], 0.3))
    q = b.shape_orientation()[0]
    assert abs(abs(q @ q_expect) - 1) < 1e-10


def test_prescribed_and_fixed_bodies():
    specs = [BodySpec("p", 1.0, np.eye(3), (0, 0, 0), 0.1, motion="prescribed",
                      prescribed_velocity=lambda t: (math.cos(t), 0, 0),
                      prescribed_angular_velocity=lambda t: (0, 0, 2 * t)),
             BodySpec("f", 1.0, np.eye(3), (1, 1, 1), 0.1, motion="fixed", velocity=(1, 1, 1))]
    b = RigidBodies(3, specs)
    def forces(bodies):
        bodies.force[:] = 10.0
        bodies.torque[:] = 10.0
    dt, n = 1e-3, 1000
    for k in range(n):
        b.step(dt, forces, t=k * dt)
    assert b.position[0, 0] == pytest.approx(math.sin(1.0), rel=1e-6)  # midpoint rule
    assert b.angle()[0] == pytest.approx(1.0, rel=1e-9)  # int 2t dt, exact for midpoint
    np.testing.assert_array_equal(b.position[1], [1, 1, 1])
    assert np.all(b.velocity[1] == 0) and np.all(b.omega[1] == 0)


def test_shape_frame_with_off_diagonal_inertia():
    """A box given in a rotated shape frame: stable spin about its largest axis."""
    m, i0 = box_mass_properties((1.0, 2.0, 3.0), 1.0)
    rot = quat_to_matrix(axis_angle_quat([1, 1, 0], 0.4))
    spec = BodySpec("box", m, rot @ i0 @ rot.T, (0, 0, 0), 2.0)
    b = RigidBodies(3, [spec])
    np.testing.assert_allclose(b.world_inertia()[0], rot @ i0 @ rot.T, atol=1e-12)
    np.testing.assert_allclose(b.shape_rotation()[0], np.eye(3), atol=1e-12)
    spin_axis = rot[:, 0] + 1e-3 * rot[:, 1]  # the smallest-inertia (x) axis: stable
    b.set_velocity(0, (0, 0, 0), 3.0 * spin_axis)
    for _ in range(3000):
        b.step(1e-3, _no_force)
    w = b.omega[0] / np.linalg.norm(b.omega[0])
    assert abs(w @ rot[:, 0]) > 0.999


def test_initial_velocities_of_a_mixed_set_follow_each_motion():
    """The set-up gives all bodies their v, w at once (RigidBodies._set_velocities): a
    free spinning top gets L = R I R^T w and keeps w, a pinned one w along its axis and
    no v, a fixed one nothing; a velocity of 2 components is padded with z = 0."""
    q = axis_angle_quat([1, -2, 0.5], 0.9)
    inertia = np.diag([1.0, 2.0, 3.0])
    w = np.array([0.3, -1.0, 2.0])
    specs = [BodySpec("free", 1.0, inertia, (0, 0, 0), 0.1, orientation=q,
                      velocity=(1.0, 2.0), angular_velocity=w),
             BodySpec("pinned", 1.0, inertia, (1, 0, 0), 0.1, motion="axis", axis=(0, 0, 2),
                      velocity=(5, 5, 5), angular_velocity=w),
             BodySpec("fixed", 1.0, inertia, (2, 0, 0), 0.1, motion="fixed", velocity=(1, 1, 1),
                      angular_velocity=w),
             BodySpec("still", 1.0, inertia, (3, 0, 0), 0.1)]
    b = RigidBodies(3, specs)
    np.testing.assert_allclose(b.omega[0], w, rtol=1e-12)
    np.testing.assert_array_equal(b.velocity[0], [1.0, 2.0, 0.0])
    np.testing.assert_allclose(b.omega[1], [0, 0, w[2]], atol=1e-12)
    np.testing.assert_array_equal(b.velocity[1], 0.0)
    for k in (2, 3):
        assert not b.velocity[k].any() and not b.omega[k].any() and not b.angmom[k].any()
    np.testing.assert_array_equal(b.position[:, 0], [0, 1, 2, 3])
