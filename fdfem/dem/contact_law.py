"""The soft-sphere contact law, eqs. (8)-(9), and its parameters.

Force law (per contact, normal n pointing from body B to body A, overlap delta > 0):

- normal, eq. (8): F_n = k_n delta + c_n d(delta)/dt (linear spring-dashpot), or the
  Hertz law F_n = 4/3 E* sqrt(R*) delta^(3/2) + c_n(delta) d(delta)/dt with the
  Tsuji/LIGGGHTS damping c_n = 2 sqrt(5/6) beta sqrt(S_n m*), S_n = 2 E* sqrt(R* delta).
  c_n comes from a constant (``contact.damping``) or from the restitution e:
  zeta = -ln e / sqrt(pi^2 + ln^2 e), c_n = 2 zeta sqrt(k_n m_eff) (m_eff = m1 m2/(m1+m2),
  m for a wall).  **The normal force is not clamped at >= 0**: the dashpot may pull
  at the end of a contact, which is the condition under which e(zeta) and
  t_c = pi / sqrt(k/m_eff - (c/2 m_eff)^2) are exact; the Coulomb limit uses
  max(F_n, 0).  d(delta)/dt is the second-order backward difference
  (3 delta_k - 4 delta_k-1 + delta_k-2) / (2 dt) of the overlap clipped at 0, kept for
  two steps after separation: the dashpot impulse then telescopes to zero over a
  contact as in the continuous law, which removes the first-order error that the
  jump of c v at touch-down and take-off would otherwise cause (restitution error
  2.5 % at e = 0.1 with t_c/20, 0.6 % with t_c/40, phase independent).
- tangential, eq. (9): a spring on the accumulated tangential displacement xi
  (history per contact, rotated into the current tangent plane keeping its length)
  plus a dashpot, truncated at the Coulomb limit: F_t = -k_t xi - c_t u_t, |F_t| <=
  mu max(F_n, 0); on sliding, xi is reset to the value that gives the limit force.
  k_t = ratio * k_n (linear) or 8 G* sqrt(R* delta) (Hertz-Mindlin).

Every contact (pair, body-wall, point contact) keeps a history row of ``HIST`` floats:
[delta_{k-1}, delta_{k-2}, xi0, xi1, xi2].  Which contacts exist is the broad phase's
business (:mod:`fdfem.dem.pairs`), where they touch the narrow phases'
(:mod:`fdfem.dem.narrow_phase`, :mod:`fdfem.dem.walls`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional

import numba
import numpy as np

from fdfem.scene.config import ConfigError

__all__ = ["HIST", "ContactModel", "damping_ratio", "restitution_from_damping_ratio",
           "contact_duration", "contact_force", "apply_force"]

HIST = 5  # per-contact history: delta_{k-1}, delta_{k-2}, xi (3)


# --- parameters ------------------------------------------------------------------
def damping_ratio(restitution: float) -> float:
    """zeta = -ln e / sqrt(pi^2 + ln^2 e) (benchmarks.json, linear_spring_dashpot)."""
    if restitution >= 1.0:
        return 0.0
    ln = math.log(restitution)
    return -ln / math.sqrt(math.pi ** 2 + ln * ln)


def restitution_from_damping_ratio(zeta: float) -> float:
    """e = exp(-pi zeta / sqrt(1 - zeta^2)) (underdamped)."""
    return math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))


def contact_duration(stiffness: float, damping: float, m_eff: float) -> float:
    """t_c = pi / sqrt(k/m_eff - (c/2 m_eff)^2) of the linear spring-dashpot."""
    disc = stiffness / m_eff - (damping / (2.0 * m_eff)) ** 2
    if disc <= 0:
        raise ConfigError(f"contact is overdamped: c = {damping:.4g} N s/m >= "
                          f"2 sqrt(k m_eff) = {2 * math.sqrt(stiffness * m_eff):.4g}")
    return math.pi / math.sqrt(disc)


@dataclass
class ContactModel:
    """The contact law's parameters (from ``[contact]``, see :meth:`from_config`)."""
    model: str = "linear"
    stiffness: float = 1e3                 # k_n [N/m] (linear)
    damping: Optional[float] = None        # constant c_n [N s/m], or None
    restitution: Optional[float] = None    # e -> zeta (if damping is None)
    tangential_stiffness_ratio: float = 2.0 / 7.0
    tangential_damping: float = 0.0        # c_t [N s/m]
    friction: float = 0.3
    young_modulus: Optional[float] = None  # Hertz
    poisson_ratio: float = 0.3
    reference_velocity: float = 1.0        # Hertz: impact speed for t_c
    substeps_per_contact: int = 20
    enabled: bool = True

    @classmethod
    def from_config(cls, cfg: Any) -> "ContactModel":
        """From a :class:`fdfem.scene.ContactConfig`; contradictions are ConfigErrors."""
        if cfg.damping is not None and cfg.restitution is not None:
            raise ConfigError("contact.damping and contact.restitution both set; give one")
        if cfg.model == "hertz" and cfg.young_modulus is None:
            raise ConfigError("contact.model = 'hertz' needs contact.young_modulus")
        return cls(model=cfg.model, stiffness=cfg.stiffness, damping=cfg.damping,
                   restitution=cfg.restitution,
                   tangential_stiffness_ratio=cfg.tangential_stiffness_ratio,
                   tangential_damping=cfg.tangential_damping, friction=cfg.friction,
                   young_modulus=cfg.young_modulus, poisson_ratio=cfg.poisson_ratio,
                   reference_velocity=getattr(cfg, "reference_velocity", 1.0),
                   substeps_per_contact=cfg.substeps_per_contact, enabled=cfg.enabled)

    @property
    def zeta(self) -> float:
        return damping_ratio(self.restitution) if self.restitution is not None else 0.0

    @property
    def e_star(self) -> float:
        """E* = E / (2 (1 - nu^2)) for two bodies (and walls) of one material."""
        return (self.young_modulus or 0.0) / (2.0 * (1.0 - self.poisson_ratio ** 2))

    @property
    def g_star(self) -> float:
        """G* = G / (2 (2 - nu)), G = E / (2 (1 + nu))."""
        g = (self.young_modulus or 0.0) / (2.0 * (1.0 + self.poisson_ratio))
        return g / (2.0 * (2.0 - self.poisson_ratio))

    def normal_damping(self, m_eff: float) -> float:
        """c_n of the linear law for a contact of effective mass m_eff."""
        if self.damping is not None:
            return self.damping
        return 2.0 * self.zeta * math.sqrt(self.stiffness * m_eff)

    def contact_duration(self, m_eff: float, r_eff: float = 1.0) -> float:
        """Duration of a normal contact of effective mass m_eff (Hertz: radius r_eff,
        impact speed ``reference_velocity``; undamped value 2.868 (m*^2/(R* E*^2 v))^0.2)."""
        if self.model == "hertz":
            es = self.e_star
            return 2.868 * (m_eff ** 2 / (r_eff * es * es * self.reference_velocity)) ** 0.2
        return contact_duration(self.stiffness, self.normal_damping(m_eff), m_eff)

    def parameters(self) -> np.ndarray:
        """The float array the kernels read (see :func:`contact_force`): [law (0 linear,
        1 Hertz), k_n, c_n (-1: from zeta), zeta, k_t/k_n, c_t, mu, E*, G*, beta]."""
        beta = damping_ratio(self.restitution) if self.restitution is not None else 0.0
        return np.array([0.0 if self.model == "linear" else 1.0, self.stiffness,
                         -1.0 if self.damping is None else self.damping, self.zeta,
                         self.tangential_stiffness_ratio, self.tangential_damping,
                         self.friction, self.e_star, self.g_star, beta])


# --- the law (numba) ---------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def contact_force(delta, n0, n1, n2, vr0, vr1, vr2, m_eff, r_eff, hist, row, par, dt):
    """Force (on body A, normal n from B to A) of one contact, eqs. (8)-(9); updates the
    history hist[row] = [delta_{k-1}, delta_{k-2}, xi0, xi1, xi2].  vr = v_A - v_B at the
    contact point.  Returns (f0, f1, f2, F_n)."""
    dc = delta if delta > 0.0 else 0.0
    rate = (3.0 * dc - 4.0 * hist[row, 0] + hist[row, 1]) / (2.0 * dt)  # d(delta)/dt, module doc
    hist[row, 1] = hist[row, 0]
    hist[row, 0] = dc
    if par[0] == 0.0:
        kn = par[1]
        cn = par[2] if par[2] >= 0.0 else 2.0 * par[3] * math.sqrt(kn * m_eff)
        fn = kn * dc + cn * rate                       # eq. (8)
        kt = par[4] * kn
    else:
        a = math.sqrt(r_eff * dc)
        sn = 2.0 * par[7] * a
        cn = par[2] if par[2] >= 0.0 else 2.0 * math.sqrt(5.0 / 6.0) * par[9] * math.sqrt(sn * m_eff)
        fn = 4.0 / 3.0 * par[7] * a * dc + cn * rate   # Hertz form of eq. (8)
        kt = 8.0 * par[8] * a
    ct = par[5]
    if dc <= 0.0:
        hist[row, 2] = hist[row, 3] = hist[row, 4] = 0.0
        return fn * n0, fn * n1, fn * n2, fn
    vn = vr0 * n0 + vr1 * n1 + vr2 * n2
    t0, t1, t2 = vr0 - vn * n0, vr1 - vn * n1, vr2 - vn * n2
    # history into the current tangent plane, length kept
    x0, x1, x2 = hist[row, 2], hist[row, 3], hist[row, 4]
    old = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    xn = x0 * n0 + x1 * n1 + x2 * n2
    x0, x1, x2 = x0 - xn * n0, x1 - xn * n1, x2 - xn * n2
    new = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if new > 0.0:
        s = old / new
        x0, x1, x2 = x0 * s, x1 * s, x2 * s
    x0 += t0 * dt
    x1 += t1 * dt
    x2 += t2 * dt
    f0, f1, f2 = -kt * x0 - ct * t0, -kt * x1 - ct * t1, -kt * x2 - ct * t2  # eq. (9)
    ft = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    limit = par[6] * (fn if fn > 0.0 else 0.0)
    if ft > limit:
        s = limit / ft
        f0, f1, f2 = f0 * s, f1 * s, f2 * s
        if kt > 0.0:
            x0, x1, x2 = -(f0 + ct * t0) / kt, -(f1 + ct * t1) / kt, -(f2 + ct * t2) / kt
    hist[row, 2], hist[row, 3], hist[row, 4] = x0, x1, x2
    return fn * n0 + f0, fn * n1 + f1, fn * n2 + f2, fn


@numba.njit(cache=True, inline="always")
def apply_force(b, f0, f1, f2, r0, r1, r2, force, torque):
    """force[b] += f and torque[b] += r x f (r: lever arm from the centre of mass)."""
    force[b, 0] += f0
    force[b, 1] += f1
    force[b, 2] += f2
    torque[b, 0] += r1 * f2 - r2 * f1
    torque[b, 1] += r2 * f0 - r0 * f2
    torque[b, 2] += r0 * f1 - r1 * f0
