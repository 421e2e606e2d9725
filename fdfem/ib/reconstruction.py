"""The body velocity u_ib on the velocity nodes the forcing covers (section 2.1).

Inside a body u_ib is the rigid velocity v + omega x r.  On the nodes of the interface
cells it is reconstructed along the body normal through the surface velocity u_S and
the fluid velocity at r_S + delta n and r_S + 2 delta n: the parabola of eq. (3), the
line of eq. (4) when the second probe is not in the fluid, the lambda-blend of eq. (5)
when neither is (walls, other bodies).  These are the point-wise formulas; where the
probes are and how they are evaluated on a distributed mesh is
:meth:`fdfem.ib.forcing.ImmersedForcing.update`.  No dolfinx.
"""
from __future__ import annotations

import typing
from dataclasses import dataclass

import numpy as np

__all__ = ["BodyState", "BodyStates", "angular_part", "rigid_velocity", "rigid_velocity_at", "interface_velocity"]


@dataclass
class BodyState:
    """What the forcing needs to know about one body at one time level."""
    shape: typing.Any                    # fdfem.shapes.Shape (body frame)
    pose: typing.Any                     # fdfem.shapes.Pose (position, rotation)
    velocity: np.ndarray                 # (dim,) velocity of the centre of mass
    angular_velocity: typing.Any = 0.0   # 2D: scalar (or 3-vector, z used); 3D: (3,)

    @property
    def centre(self) -> np.ndarray:
        return np.asarray(self.pose.position, dtype=float)


class BodyStates(list):
    """The BodyState of N bodies, with their poses and velocities also as the arrays
    they were made from: position (N, dim), rotation (N, dim, dim), velocity (N, dim),
    omega ((N,) in 2D, (N, 3) in 3D).  The batched colour and forcing read these instead
    of restacking N small arrays (twice a step: 0.2 ms with 50 disks)."""

    def __init__(self, states: typing.Iterable[BodyState], position: np.ndarray,
                 rotation: np.ndarray, velocity: np.ndarray, omega: np.ndarray) -> None:
        super().__init__(states)
        self.position, self.rotation = position, rotation
        self.velocity, self.omega = velocity, omega


def angular_part(angular_velocity: typing.Any, dim: int) -> np.ndarray | float:
    """The angular velocity as the rigid velocity needs it: a scalar in 2D (the z
    component of whatever was given), a 3-vector in 3D."""
    w = np.atleast_1d(np.asarray(angular_velocity, dtype=float))
    if dim == 2:
        return float(w[-1]) if w.size else 0.0
    return np.resize(w, 3) if w.size else np.zeros(3)


def rigid_velocity(x: np.ndarray, centre: np.ndarray, velocity: np.ndarray,
                   angular_velocity: typing.Any) -> np.ndarray:
    """Rigid-body velocity v + omega x (x - c) at points x (n, dim) of one body."""
    x = np.asarray(x, dtype=float)
    dim = x.shape[1]
    return rigid_velocity_at(x, np.asarray(centre, dtype=float)[:dim],
                             np.asarray(velocity, dtype=float)[:dim], angular_part(angular_velocity, dim))


def rigid_velocity_at(x: np.ndarray, centre: np.ndarray, velocity: np.ndarray,
                      omega: np.ndarray | float) -> np.ndarray:
    """v + omega x (x - c) at points x (n, dim), each point with its own body's c and v
    ((n, dim) or (dim,)) and omega ((n,) or a scalar in 2D; (n, 3) or (3,) in 3D)."""
    r = x - centre
    v = np.broadcast_to(velocity, r.shape).copy()
    if x.shape[1] == 2:
        v[:, 0] -= omega * r[:, 1]
        v[:, 1] += omega * r[:, 0]
    else:
        v += np.cross(omega, r)
    return v


def interface_velocity(d: np.ndarray, u_s: np.ndarray, u_p1: np.ndarray, u_p2: np.ndarray,
                       u_c: np.ndarray, lam: np.ndarray, delta: float | np.ndarray,
                       order: np.ndarray) -> np.ndarray:
    """u_ib at distance d (n,) from the surface along the normal, per point order 2/1/0.

    order 2: eq. (3), the parabola through u_S (d=0), u_P1 (d=delta), u_P2 (d=2 delta);
    order 1: eq. (4), the line through u_S and u_P1;
    order 0: eq. (5), the lambda-blend of u_S and the current fluid velocity u_C.
    """
    d = np.asarray(d, dtype=float)[:, None]
    delta = np.broadcast_to(np.asarray(delta, dtype=float), (len(d),))[:, None]
    lam = np.asarray(lam, dtype=float)[:, None]
    quad = ((u_p2 - 2 * u_p1 + u_s) / (2 * delta ** 2) * d ** 2
            + (4 * u_p1 - u_p2 - 3 * u_s) / (2 * delta) * d + u_s)        # eq. (3)
    lin = (u_p1 - u_s) / delta * d + u_s                                  # eq. (4)
    blend = lam * u_s + (1 - lam) * u_c                                   # eq. (5)
    order = np.asarray(order)[:, None]
    return np.where(order == 2, quad, np.where(order == 1, lin, blend))
