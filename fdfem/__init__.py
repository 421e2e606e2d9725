"""fdfem: finite-element flows laden with large, freely moving rigid bodies.

Incompressible Navier--Stokes (Taylor--Hood) on FEniCSx, bodies immersed by a hybrid
fictitious-domain / immersed-boundary forcing (HFDIB), and rigid-body dynamics with
soft-sphere DEM contact.  See ``docs/method.md`` for the formulation.

The DEM and rigid-body modules (``bodies``, ``contact``, ``dem``, ``shapes``,
``config``) import no dolfinx, so a DEM-only scene runs without a fluid.
"""
__version__ = "0.1.0"
