"""The bodies of a scene: their names, the lattice of a ``[bodies]`` population, and
the :class:`fdfem.dem.rigid.RigidBodies` built from ``[bodies]`` and ``[body.NAME]``.

The order of the bodies (population first, then the named bodies in scene order) is
fixed by :func:`body_names`; the coupling's shapes and the scene's checks of body
names use it too.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from fdfem.dem.massprops import disk_mass_properties, sphere_mass_properties
from fdfem.dem.rigid import BodySpec, RigidBodies
from fdfem.scene.config import ConfigError

__all__ = ["body_names", "scene_dimension", "lattice_sites", "build_bodies", "collision_zone",
           "with_lattice_box"]


def body_names(scene: Any) -> list[str]:
    """The names of a scene's bodies in the order every subsystem keeps them: the
    ``[bodies]`` population p0, p1, ... (zero-padded to the same width), then every
    ``[body.NAME]`` in the order of the scene.  The one place that names bodies."""
    count = scene.bodies.count
    width = len(str(count - 1)) if count else 1
    return [f"p{k:0{width}d}" for k in range(count)] + list(scene.body)


def scene_dimension(scene: Any) -> int:
    """2 for disks/polygons (or a 2D box), 3 for spheres and solids."""
    if scene.mesh is not None:
        raise ConfigError("scene_dimension is for DEM-only scenes")
    shapes = {c.shape for c in scene.body.values()}
    if scene.bodies.count:
        shapes.add(scene.bodies.shape)
    two = shapes & {"disk", "polygon"}
    three = shapes & {"sphere"}
    if two and three:
        raise ConfigError("the scene mixes 2D (disk/polygon) and 3D (sphere) bodies")
    if two:
        return 2
    if three:
        return 3
    box = scene.dem.box
    return 2 if box and len(box[0]) == 2 else 3


def lattice_sites(count: int, spacing: float, lower: np.ndarray, upper: np.ndarray,
                  origin: Optional[Sequence[float]], radius: float, dim: int) -> np.ndarray:
    """``count`` lattice sites (x fastest, then y, then z), first site at ``origin``
    (default: spacing/2 off the lower walls), inside [lower + r, upper - r].  An
    unbounded axis (upper = inf: ``lattice_origin`` without a box) holds every body."""
    lo = np.asarray(lower, float)[:dim]
    hi = np.asarray(upper, float)[:dim]
    start = lo + 0.5 * spacing if not origin else np.asarray(origin, float)[:dim]
    room = np.where(np.isfinite(hi), hi - radius - start, 0.0)
    per = np.where(np.isfinite(hi), np.floor(room / spacing + 1e-9).astype(int) + 1, count)
    if np.any(per[:-1] < 1):
        raise ConfigError(
            f"bodies.lattice_spacing = {spacing:g} with bodies.radius = {radius:g}: no lattice site "
            f"fits the box {np.round(lo, 9).tolist()} .. {np.round(hi, 9).tolist()} from the first "
            f"site {np.round(start, 9).tolist()}; set a smaller spacing or bodies.lattice_origin")
    layer = int(np.prod(per[:-1]))
    layers = -(-count // layer)
    if layers > per[-1]:
        raise ConfigError(f"bodies.count = {count} needs {layers} lattice layers of {layer} but "
                          f"only {max(per[-1], 0)} fit the box at spacing {spacing:g}")
    idx = np.arange(count)
    coords = np.empty((count, dim))
    rest = idx
    for a in range(dim - 1):
        coords[:, a] = rest % per[a]
        rest = rest // per[a]
    coords[:, dim - 1] = rest
    return start + coords * spacing


def with_lattice_box(scene: Any, lower: Sequence[float], upper: Sequence[float]) -> Any:
    """``scene`` with ``dem.box`` = [lower, upper] if it has a ``[bodies]`` population
    and no box (a fluid scene: the caller passes the mesh's bounding box, so that the
    lattice fills the fluid domain); else ``scene`` itself.  A copy: the scene as
    given is not changed, the scene as run (summary.json) shows the box used."""
    import dataclasses
    if not scene.bodies.count or scene.dem.box:
        return scene
    box = [[float(v) for v in lower], [float(v) for v in upper]]
    return dataclasses.replace(scene, dem=dataclasses.replace(scene.dem, box=box))


def _vector_of_time(components: Sequence[Any], where: str):
    if not components:
        return None
    from fdfem.scene.expressions import ScalarExpression
    exprs = [ScalarExpression(c, f"{where}[{i}]") for i, c in enumerate(components)]
    origin = np.zeros((3, 1))
    return lambda t: [float(np.ravel(e(origin, t))[0]) for e in exprs]


def collision_zone(scene: Any) -> float:
    """``contact.collision_zone`` of a scene, checked: the DEM sees a disk or sphere of
    radius r as r + zone / 2, so two bodies touch at a gap of ``zone`` (and, with the mesh
    walls moved in by zone / 2, a body and a wall too).  It exists for the fluid: bodies
    closer than about two cells to a wall or to each other close the fluid between them
    off from the rest of the mesh, and the forcing then throws them about (docs/method.md,
    "A collision zone"); the security zone of Glowinski et al. (2001) does the same."""
    zone = float(getattr(scene.contact, "collision_zone", 0.0) or 0.0)
    if zone <= 0:
        return 0.0
    if scene.mesh is None:
        raise ConfigError("contact.collision_zone keeps the fluid between bodies resolved; "
                          "a scene without a fluid mesh has none (set it to 0)")
    for name, cfg in scene.body.items():
        if cfg.shape not in ("sphere", "disk"):
            raise ConfigError(f"contact.collision_zone applies to disks and spheres; body.{name} "
                              f"is a '{cfg.shape}'")
    return zone


def build_bodies(scene: Any, dim: int, shapes: Optional[Sequence[Any]] = None) -> RigidBodies:
    """Rigid bodies of a scene: the ``[bodies]`` lattice population, then every
    ``[body.NAME]`` in order (spheres/disks exact; other shapes through fdfem.shapes).
    ``shapes``: already built shapes in that same order (population first), so that
    expensive ones (surface meshes) are not built twice; spheres/disks ignore theirs."""
    specs: list[BodySpec] = []
    base = Path(scene.source).parent if getattr(scene, "source", "") else None
    zone = collision_zone(scene)
    pop = scene.bodies
    if pop.count:
        if (pop.shape == "disk") != (dim == 2):
            raise ConfigError(f"bodies.shape = '{pop.shape}' in a {dim}D scene")
        if not scene.dem.box:
            if not pop.lattice_origin:
                raise ConfigError("bodies.count > 0 without a mesh needs dem.box (the walls the "
                                  "lattice fills) or bodies.lattice_origin")
            lower = np.asarray(pop.lattice_origin, float) - 0.5 * pop.lattice_spacing
            upper = np.full(3, np.inf)
        else:
            lower, upper = (np.asarray(c, float) for c in scene.dem.box)
        sites = lattice_sites(pop.count, pop.lattice_spacing, lower, upper, pop.lattice_origin,
                              pop.radius, dim)
        rng = np.random.default_rng(pop.seed)
        jitter = rng.uniform(-pop.velocity_jitter, pop.velocity_jitter, (pop.count, dim))
        if dim == 2:
            m, izz = disk_mass_properties(pop.radius, pop.density)
            inertia = np.diag([izz, izz, izz])
        else:
            m, inertia = sphere_mass_properties(pop.radius, pop.density)
        for k, name in enumerate(body_names(scene)[:pop.count]):
            specs.append(BodySpec(name, m, inertia, sites[k], pop.radius + 0.5 * zone,
                                  velocity=jitter[k], motion=pop.motion))
    for name, cfg in scene.body.items():
        where = f"body.{name}"
        if cfg.shape in ("sphere", "disk"):
            if (cfg.shape == "disk") != (dim == 2):
                raise ConfigError(f"{where}.shape = '{cfg.shape}' in a {dim}D scene")
            if dim == 2:
                m, izz = disk_mass_properties(cfg.radius, cfg.density)
                inertia = np.eye(3) * izz
            else:
                m, inertia = sphere_mass_properties(cfg.radius, cfg.density)
            shape, radius = None, cfg.radius + 0.5 * zone
        elif shapes is not None:
            shape = shapes[len(specs)]
            m, _, inertia = shape.mass_properties(cfg.density)
        else:
            from fdfem.shapes.factory import make_shape
            shape = make_shape(cfg, dim, name, sdf_cells=scene.immersed.signed_distance_cells,
                               base_dir=base)
            m, _, inertia = shape.mass_properties(cfg.density)
        if shape is not None:
            if dim == 2:
                inertia = np.eye(3) * float(inertia)
            radius = float(shape.bounding_radius)
        orientation = cfg.orientation or None
        if dim == 3 and orientation is not None and len(orientation) != 4:
            raise ConfigError(f"{where}.orientation must be a quaternion [w, x, y, z] in 3D")
        specs.append(BodySpec(
            name, m, inertia, cfg.position, radius, velocity=cfg.velocity,
            angular_velocity=cfg.angular_velocity, orientation=orientation, motion=cfg.motion,
            axis=cfg.axis, shape=shape,
            prescribed_velocity=_vector_of_time(cfg.prescribed_velocity, f"{where}.prescribed_velocity"),
            prescribed_angular_velocity=_vector_of_time(cfg.prescribed_angular_velocity,
                                                        f"{where}.prescribed_angular_velocity")))
    if not specs:
        raise ConfigError("the scene has no bodies")
    return RigidBodies(dim, specs)
