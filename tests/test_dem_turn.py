"""The fused DEM sub-cycle sums a sphere's turns and applies them in bursts
(kernels._body_pass, TURN_FLUSH): the orientation must still be the one of a turn per
sub-step, to well below a degree, and complete after every ``advance``."""
import numpy as np
import pytest

from fdfem.dem.contact_law import ContactModel
from fdfem.dem.massprops import sphere_mass_properties
from fdfem.dem.rigid import BodySpec, RigidBodies
from fdfem.dem.system import DemSystem
from fdfem.dem.quaternion import axis_angle_quat

pytestmark = pytest.mark.serial

R = 0.001


def _sphere(omega) -> RigidBodies:
    m, inertia = sphere_mass_properties(R, 2500.0)
    b = RigidBodies(3, [BodySpec("s", m, inertia, (0, 0, 0), R)])
    b.angmom[0] = inertia[0, 0] * np.asarray(omega, float)
    b.refresh_omega()
    return b


def test_a_free_spin_turns_exactly():
    """Constant L about a fixed axis: q(t) = exp(w t / 2) whatever the bursts."""
    omega = np.array([300.0, -200.0, 100.0])
    b = _sphere(omega)
    dem = DemSystem(b, ContactModel(stiffness=1e3), [], (0, 0, 0), dt=1e-5)
    for _ in range(7):
        dem.advance(1e-3)
    w = np.linalg.norm(omega)
    expect = axis_angle_quat(omega / w, w * 7e-3)
    assert np.abs(b.quat[0] - expect).max() < 1e-12
    assert abs(np.linalg.norm(b.quat[0]) - 1.0) < 1e-12


def test_a_torqued_spin_matches_a_turn_per_substep():
    """A torque across L turns the axis of rotation during the sub-cycle: the summed
    turns agree with the integrator's own step (one turn per sub-step) to 1e-6 rad."""
    omega = np.array([0.0, 0.0, 500.0])
    fused, stepped = _sphere(omega), _sphere(omega)
    torque = np.array([[5e-8, 0.0, 0.0]])       # tilts the axis by ~0.45 rad in 0.02 s
    dem = DemSystem(fused, ContactModel(stiffness=1e3), [], (0, 0, 0), dt=1e-5)
    for _ in range(20):
        dem.advance(1e-3, np.zeros((1, 3)), torque)

    def loads(bodies: RigidBodies) -> None:
        bodies.force[:] = 0.0
        bodies.torque[:] = torque
    stepped.torque[:] = torque
    for _ in range(2000):
        stepped.step(1e-5, loads)
    a, b = stepped.angmom[0], fused.angmom[0]
    assert np.linalg.norm(np.cross(a, b)) / (a @ a) < 1e-12   # the dynamics do not see the orientation
    assert np.linalg.norm(fused.angmom[0, :2]) > 0.3 * np.linalg.norm(fused.angmom[0])
    dq = np.abs(np.abs(fused.quat[0] @ stepped.quat[0]) - 1.0)
    assert 2 * np.sqrt(2 * dq) < 1e-6            # the angle between the orientations
