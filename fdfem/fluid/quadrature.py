"""Quadrature degree of the forms assembled every step (``numerics.quadrature``).

UFL estimates an integrand's polynomial degree after mapping it to the reference cell,
and on a mesh of order-2 (curved) cells that mapping adds the geometry's degree: the P2
convection u*.grad(u) v gets degree 7 instead of 5, i.e. 15 quadrature points a triangle
instead of 7 -- on every cell, although only the cells along a curved boundary are
curved (the DFG cylinder: 69 of 3 521 triangles at level 1).  ``"polynomial"`` (the
default) integrates the per-step forms at the degree of their integrand as on a straight
cell; ``"geometry"`` keeps UFL's estimate.

Measured on DFG 2D-2 (level 1, projection, dt 0.0025, 1759 steps, 1 rank; docs/method.md,
"The per-step forms' quadrature, a kept ILU, u* and a shared CSR matrix"): Cd_max, Cl_max
and St change by 1.8e-7, 3.2e-7 and 2.6e-8 relative (the discretisation error is 7e-4 to
1e-2), and the run's assembly time by 20-35 %.  On a mesh of straight cells both choices give the same degree.
"""
from __future__ import annotations

import ufl
from ufl.algorithms import estimate_total_polynomial_degree

__all__ = ["per_step_form"]


def per_step_form(form: ufl.Form | None, quadrature: str) -> ufl.Form | None:
    """``form`` with each integral at the polynomial degree of its integrand (UFL's
    estimate before the map to the reference cell: that of a straight cell), unless
    ``quadrature`` is ``"geometry"`` or the integral already names its degree."""
    if form is None or quadrature == "geometry":
        return form
    integrals = []
    for itg in form.integrals():
        metadata = dict(itg.metadata())
        if "quadrature_degree" not in metadata:
            metadata["quadrature_degree"] = estimate_total_polynomial_degree(itg.integrand())
        integrals.append(itg.reconstruct(metadata=metadata))
    return ufl.Form(integrals)
