"""The scene: everything a run needs, as typed dataclasses loaded from TOML.

A scene file has these tables (all optional but ``mesh`` for a fluid run)::

    name, description, gravity
    [mesh]              geometry builder and size, or a .msh file
    [fluid]             density, kinematic viscosity
    [flow]              reference velocity/length, optional Reynolds number
    [boundaries.NAME]   boundary condition on physical group NAME
    [time]              end time, time step, scheme
    [numerics]          element degree, solver settings
    [forces.NAME]       force/coefficients on a boundary or a body
    [probes]            points where pressure/velocity are recorded
    [analysis]          when statistics of unsteady signals start
    [body.NAME]         one rigid body
    [bodies]            a generated population of identical bodies (count, lattice)
    [immersed]          fictitious-domain (HFDIB) settings
    [contact]           DEM contact model
    [dem]               DEM-only domain (walls of a box) when there is no mesh
    [output]            what to write and how often
    [frame]             a domain that translates with one free body
    [petsc.PREFIX]      PETSc options of the fluid solve with that options prefix

``python -m fdfem.run --help-scene`` lists every key with its type, default and
meaning.  Loading never touches dolfinx.
"""
from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Optional

from fdfem.scene.config import ConfigError, apply_overrides, from_dict, param, read_toml, to_dict

__all__ = ["Scene", "load_scene", "scene_from_dict", "ConfigError"]

PetscValue = int | float | bool | str  # a PETSc option's value (TOML scalar)
Expr = str | float  # a number, or an expression of x, y, z, t (see fdfem.scene.expressions)


def _check_expressions(components: list, where: str, time_only: bool = False) -> None:
    """Parse expression components at load time (syntax, allowed names and functions),
    so that a bad one stops the run (or a sweep) before any mesh is built."""
    from fdfem.scene.expressions import ScalarExpression
    for i, text in enumerate(components):
        expr = ScalarExpression(text, f"{where}[{i}]")
        if time_only and expr.names & {"x", "y", "z"}:
            raise ConfigError(f"{where}[{i}] = {text!r} may only depend on t (a rigid motion)")


@dataclass
class MeshConfig:
    builder: Literal["file", "channel_cylinder", "channel", "cavity", "box", "column",
                     "channel_sphere", "rectangle", "channel_dfg3d"] = param(
        "rectangle", "gmsh geometry builder, or 'file' to read mesh.file")
    file: str = param("", "a .msh file with physical groups (builder = 'file')")
    h: float = param(0.05, "characteristic cell size", gt=0)
    params: dict[str, Any] = param({}, "builder-specific parameters (see fdfem.meshing)")


@dataclass
class FluidConfig:
    density: float = param(1.0, "fluid density rho", gt=0)
    viscosity: float = param(1e-3, "kinematic viscosity nu", gt=0)
    dynamic_viscosity: Optional[float] = param(
        None, "dynamic viscosity mu; if set, nu = mu / density (then give no viscosity)", gt=0)
    initial_velocity: list[Expr] = param(
        [], "velocity at t = 0: components, numbers or expressions of x,y,z; default: rest")

    def validate(self, where: str) -> None:
        _check_expressions(self.initial_velocity, f"{where}.initial_velocity")


@dataclass
class FlowConfig:
    velocity: float = param(1.0, "reference velocity U (for Re and coefficients)", gt=0)
    length: float = param(1.0, "reference length L (for Re and coefficients)", gt=0)
    reynolds: Optional[float] = param(None, "if set, viscosity = U L / Re", gt=0)


@dataclass
class BoundaryConfig:
    type: Literal["wall", "moving_wall", "inflow", "outflow", "slip"] = param(
        "wall", "no-slip wall, moving wall, inflow profile, do-nothing outflow, free slip")
    velocity: list[Expr] = param([], "velocity components: numbers or expressions of x,y,z,t")
    backflow: float = param(
        1.0, "outflow: weight beta of the backflow stabilisation beta (u.n)_- u.v (Bazilevs et "
        "al. 2009) that keeps fluid re-entering a do-nothing outflow from adding energy; 0: "
        "plain do-nothing", ge=0)

    def validate(self, where: str) -> None:
        if self.type in ("moving_wall", "inflow") and not self.velocity:
            raise ConfigError(f"{where}.velocity is required for a boundary of type '{self.type}'")
        _check_expressions(self.velocity, f"{where}.velocity")


@dataclass
class TimeConfig:
    scheme: Literal["coupled", "projection", "steady"] = param(
        "coupled", "monolithic BDF2, incremental pressure correction, or steady Newton")
    t_end: float = param(1.0, "end time", gt=0)
    dt: float = param(0.01, "fluid time step", gt=0)
    cfl_limit: float = param(
        5.0, "refuse dt if the Courant number U dt / h_min exceeds this", gt=0)


@dataclass
class NumericsConfig:
    velocity_degree: int = param(2, "velocity degree k of P_k/P_(k-1) Taylor-Hood", ge=2, le=3)
    # no 'superlu_dist': Debian's build lacks the MC64 row permutation (non-free HSL code),
    # and without it the zero pressure block of the saddle-point matrix gives zero pivots
    linear_solver: Literal["mumps", "krylov"] = param(
        "mumps", "coupled/steady: 'mumps' (direct LU), or 'krylov' (coupled only: GMRES with a "
        "fieldsplit Schur preconditioner; its choices under [petsc.fluid_coupled_])")
    rtol: float = param(1e-8, "relative tolerance of Krylov solves", gt=0, lt=1)
    newton_rtol: float = param(1e-10, "steady: Newton tolerance", gt=0, lt=1)
    newton_max_it: int = param(25, "steady: Newton iterations", ge=1)
    supg: bool = param(False, "streamline stabilisation of the convection (projection)")
    projection: Literal["standard", "rotational"] = param(
        "standard", "projection: pressure update p = p^n + phi, or rotational (- nu div u~)")
    quadrature: Literal["polynomial", "geometry"] = param(
        "polynomial", "unsteady schemes: the forms assembled every step at their integrand's "
        "degree on a straight cell, or with the curved (order-2) geometry's degree added "
        "(2x the points; fdfem.fluid.quadrature)")


@dataclass
class ForceConfig:
    boundary: str = param("", "physical group of the surface (body-fitted)")
    body: str = param("", "name of an immersed body (fictitious domain)")
    reference_velocity: float = param(1.0, "U in C = 2F/(rho U^2 A)", gt=0)
    reference_length: float = param(1.0, "length for St = f L / U", gt=0)
    reference_area: Optional[float] = param(None, "A in C = 2F/(rho U^2 A); default L (2D), L^2 (3D)", gt=0)
    drag_direction: list[float] = param([1.0, 0.0, 0.0], "unit vector of drag", length=3)
    lift_direction: list[float] = param([0.0, 1.0, 0.0], "unit vector of lift", length=3)

    def validate(self, where: str) -> None:
        if bool(self.boundary) == bool(self.body):
            raise ConfigError(f"{where} needs exactly one of 'boundary' or 'body'")


@dataclass
class ProbesConfig:
    pressure: list[list[float]] = param([], "points where pressure is recorded")
    velocity: list[list[float]] = param([], "points where velocity is recorded")
    pressure_difference: list[list[float]] = param(
        [], "two points a, b: delta_p = p(a) - p(b) is recorded")

    def validate(self, where: str) -> None:
        if self.pressure_difference and len(self.pressure_difference) != 2:
            raise ConfigError(f"{where}.pressure_difference needs exactly two points")


@dataclass
class AnalysisConfig:
    start: float = param(0.0, "statistics of unsteady signals (max, mean, St) from this time", ge=0)
    reference_profiles: Literal["", "ghia_re100"] = param(
        "", "compare centre-line velocity profiles of a square cavity [0, L]^2 with lid speed U "
        "(flow.length, flow.velocity) with a reference: ghia_max_deviation_u/_v")
    reference_series: Literal["", "ten_cate_2002_e4"] = param(
        "", "a measured settling series of one free sphere (fdfem/data): v_peak, t_floor, "
        "rms_error_v (fdfem.coupling.settling_quantities) and settling_velocity.png")


@dataclass
class BodyConfig:
    shape: Literal["disk", "sphere", "cylinder", "box", "ellipsoid", "impeller", "polygon",
                   "mesh"] = param("disk", "analytic shape, polygon (2D) or surface mesh file")
    file: str = param("", "surface mesh (STL/OBJ/PLY, watertight) for shape = 'mesh'")
    radius: float = param(0.5, "disk/sphere/cylinder radius", gt=0)
    size: list[float] = param([], "box edge lengths / ellipsoid semi-axes / cylinder [r, length]")
    params: dict[str, Any] = param({}, "shape-specific parameters (impeller blades, polygon vertices)")
    density: float = param(1.0, "body density", gt=0)
    position: list[float] = param([0.0, 0.0, 0.0], "initial centre of mass")
    orientation: list[float] = param([], "initial angle (2D) or quaternion [w, x, y, z] (3D)")
    velocity: list[float] = param([0.0, 0.0, 0.0], "initial linear velocity")
    angular_velocity: list[float] = param([0.0, 0.0, 0.0], "initial angular velocity")
    motion: Literal["fixed", "free", "axis", "prescribed"] = param(
        "fixed", "fixed, free (6/3 DOF), rotation about a fixed axis, prescribed")
    axis: list[float] = param([0.0, 0.0, 1.0], "rotation axis for motion = 'axis'", length=3)
    prescribed_velocity: list[Expr] = param([], "motion = 'prescribed': velocity of t")
    prescribed_angular_velocity: list[Expr] = param([], "motion = 'prescribed': angular velocity of t")

    def validate(self, where: str) -> None:
        for key in ("position", "velocity", "angular_velocity"):
            value = getattr(self, key)
            if len(value) not in (2, 3) and not (key == "angular_velocity" and len(value) == 1):
                raise ConfigError(f"{where}.{key} = {value} needs 2 (2D) or 3 (3D) entries")
        _check_expressions(self.prescribed_velocity, f"{where}.prescribed_velocity", time_only=True)
        _check_expressions(self.prescribed_angular_velocity, f"{where}.prescribed_angular_velocity",
                           time_only=True)


@dataclass
class BodiesConfig:
    """A population of identical bodies on a lattice (DEM scenes)."""
    count: int = param(0, "number of generated bodies", ge=0, le=10_000_000)
    shape: Literal["disk", "sphere"] = param("sphere", "shape of every body")
    radius: float = param(5e-4, "radius", gt=0)
    density: float = param(2500.0, "density", gt=0)
    lattice_spacing: float = param(1.2e-3, "distance of lattice sites", gt=0)
    lattice_origin: list[float] = param([], "first site; default: spacing/2 off the walls")
    velocity_jitter: float = param(0.0, "each velocity component uniform in +-this", ge=0)
    seed: int = param(1, "random seed of the jitter")
    motion: Literal["free", "fixed"] = param("free", "motion of every generated body")


@dataclass
class ImmersedConfig:
    colour_function: Literal["vertex", "subcell"] = param(
        "subcell", "lambda per cell: eq. (10) vertex fraction, or sub-cell sampling")
    subcell_points: int = param(4, "subcell: sample points per cell edge", ge=2, le=16)
    reconstruction_order: int = param(2, "order of the interface velocity polynomial (eqs 3-5)", ge=0, le=2)
    penalty: float = param(
        1e4, "gamma of the forcing s = chi gamma/dt (u_ib - u) (eq. 2); |u - u_ib| ~ 1/gamma", gt=0)
    probe_spacing: float = param(
        1.0, "delta of eqs (3)-(4) in units of the interface cell size", gt=0)
    virtual_mass: float = param(
        8.0, "C_v of the virtual-mass stabilisation of free bodies: M_v = C_v rho_f V_e, V_e the ball "
        "through the forced cells (0: plain explicit coupling)", ge=0)
    signed_distance_cells: int = param(64, "cells per axis of each body's signed-distance grid", ge=8)
    pressure_increment: bool = param(
        True, "projection: free and pinned bodies also get the change of their pressure force "
        "-rho_f int chi beta grad(p) over the step, so that it lags one step, not two (a "
        "two-step lag is unstable once the drag's c dt exceeds the body's mass: dense beds)")
    squeeze_damping: bool = param(
        True, "2D: a free disk with gaps below 4 cells on opposite sides (to disks or walls) gets "
        "a dashpot -C (v - v^n) over the step, C the lubrication drag of the flow through those gaps "
        "(it vanishes in steady motion; without it disks resting at the collision zone's gap "
        "burst: fdfem.coupling.squeeze)")


@dataclass
class ContactConfig:
    model: Literal["linear", "hertz"] = param("linear", "spring-dashpot law")
    stiffness: float = param(1e3, "normal spring k_n [N/m] (linear)", gt=0)
    young_modulus: Optional[float] = param(None, "E for the Hertz law", gt=0)
    poisson_ratio: float = param(0.3, "Poisson ratio for Hertz", ge=0, lt=0.5)
    restitution: Optional[float] = param(None, "sets c_n from e (benchmarks.json relation)", gt=0, le=1)
    damping: Optional[float] = param(None, "constant normal damping c_n [N s/m]", ge=0)
    tangential_stiffness_ratio: float = param(2.0 / 7.0, "k_t / k_n", ge=0)
    tangential_damping: float = param(0.0, "c_t [N s/m]", ge=0)
    friction: float = param(0.3, "Coulomb friction coefficient mu", ge=0)
    walls: list[str] = param([], "wall boundaries bodies collide with; default: every wall")
    substeps_per_contact: int = param(20, "DEM step <= contact_duration / this", ge=5)
    reference_velocity: float = param(
        1.0, "Hertz: impact speed [m/s] that sets the contact duration (DEM step)", gt=0)
    enabled: bool = param(True, "search contacts at all")
    collision_zone: float = param(
        0.0, "gap [m] at which contact begins, between two bodies and between a body and a "
        "mesh wall (disks/spheres in a fluid; ~2 h keeps the fluid between them resolved)", ge=0)


@dataclass
class DemConfig:
    box: list[list[float]] = param([], "DEM-only: walls of the box [[x0,y0,z0],[x1,y1,z1]]")
    dt: Optional[float] = param(None, "DEM step; default from the contact duration", gt=0)
    split_min_bodies: int = param(
        1000, "under mpirun, split the DEM sub-cycle across the ranks when each rank gets at "
        "least this many bodies (spheres/disks, plane walls); below it every rank repeats the "
        "whole sub-cycle, which is cheaper than an exchange per DEM step for a small population "
        "(docs/method.md, 'Two ranks')", ge=0)


@dataclass
class FrameConfig:
    """A domain that translates with one free body (fdfem.coupling.frame)."""
    follow: str = param("", "name of the free body the mesh translates with (ALE, no rotation); "
                        "'' : a fixed mesh")
    reference: Literal["", "glass_0.5mm", "steel_0.8mm"] = param(
        "", "Mordant & Pinton (2000) case of benchmarks.json to compare v(t) with (plot, errors)")


@dataclass
class OutputConfig:
    fields_every: int = param(0, "write fields (XDMF) every N steps; 0: only at the end", ge=0)
    series_every: int = param(1, "record time series every N steps", ge=1)
    fields: bool = param(True, "write XDMF fields")
    plots: bool = param(True, "write PNG plots at the end")


@dataclass
class Scene:
    name: str = param("scene", "name used in reports")
    description: str = param("", "what the scene shows")
    gravity: list[float] = param([0.0, 0.0, 0.0], "gravitational acceleration g")
    mesh: Optional[MeshConfig] = param(None, "fluid mesh; none for a DEM-only scene")
    fluid: FluidConfig = param(default_factory=FluidConfig)
    flow: FlowConfig = param(default_factory=FlowConfig)
    boundaries: dict[str, BoundaryConfig] = param({}, "boundary conditions by physical group")
    time: TimeConfig = param(default_factory=TimeConfig)
    numerics: NumericsConfig = param(default_factory=NumericsConfig)
    forces: dict[str, ForceConfig] = param({}, "forces and coefficients to record")
    probes: ProbesConfig = param(default_factory=ProbesConfig)
    analysis: AnalysisConfig = param(default_factory=AnalysisConfig)
    body: dict[str, BodyConfig] = param({}, "individual rigid bodies")
    bodies: BodiesConfig = param(default_factory=BodiesConfig)
    immersed: ImmersedConfig = param(default_factory=ImmersedConfig)
    contact: ContactConfig = param(default_factory=ContactConfig)
    dem: DemConfig = param(default_factory=DemConfig)
    output: OutputConfig = param(default_factory=OutputConfig)
    frame: FrameConfig = param(default_factory=FrameConfig)
    petsc: dict[str, dict[str, PetscValue]] = param(
        {}, "PETSc options by solver prefix: [petsc.PREFIX] key = value, e.g. "
        "[petsc.fluid_momentum_] ksp_type = 'gmres'; prefixes: fluid_coupled_, "
        "fluid_steady_, fluid_momentum_, fluid_pressure_, fluid_correction_, "
        "fluid_pressure_update_")
    source: str = param("", "where the scene came from (set by the loader)")

    def validate(self, where: str) -> None:
        if self.fluid.dynamic_viscosity is not None:
            if self.flow.reynolds is not None:
                raise ConfigError("fluid.dynamic_viscosity and flow.reynolds both set the viscosity:"
                                  " give one")
            self.fluid.viscosity = self.fluid.dynamic_viscosity / self.fluid.density
        if self.flow.reynolds is not None:
            self.fluid.viscosity = self.flow.velocity * self.flow.length / self.flow.reynolds
            if not 0.0 < self.fluid.viscosity < 1e30:
                raise ConfigError(f"flow.reynolds = {self.flow.reynolds:g} with flow.velocity = "
                                  f"{self.flow.velocity:g} and flow.length = {self.flow.length:g} "
                                  f"gives the viscosity {self.fluid.viscosity:g}: not a fluid")
        if self.mesh is None and self.boundaries:
            raise ConfigError("boundaries are given but there is no [mesh]")
        if self.mesh is not None and self.mesh.builder == "file" and not self.mesh.file:
            raise ConfigError("mesh.builder = 'file' needs mesh.file")
        if self.mesh is None and not (self.body or self.bodies.count):
            raise ConfigError("the scene has neither a [mesh] nor bodies: nothing to simulate")
        if self.time.scheme != "steady":
            steps = self.time.t_end / self.time.dt
            if steps > 5e7:
                raise ConfigError(f"time.t_end / time.dt = {steps:.3g} steps is absurd")
        if self.numerics.linear_solver == "krylov" and self.time.scheme == "steady":
            raise ConfigError("numerics.linear_solver = 'krylov' is for time.scheme = 'coupled'; "
                              "the steady Newton solve uses 'mumps'")
        _check_petsc_tables(self.petsc)
        if self.frame.follow:
            from fdfem.coupling.frame import check_frame
            check_frame(self)
        if len(self.gravity) not in (2, 3):
            raise ConfigError(f"gravity has {len(self.gravity)} components; give 2 (2D) or 3 (3D)")
        for name, force in self.forces.items():
            from fdfem.dem.population import body_names   # the one naming of bodies
            if force.body and force.body not in body_names(self):
                raise ConfigError(f"forces.{name}.body = '{force.body}' is not a body of the scene"
                                  f" (bodies: {', '.join(self.body) or 'none'})")

    @property
    def has_fluid(self) -> bool:
        return self.mesh is not None

    @property
    def num_steps(self) -> int:
        return max(1, int(math.ceil(self.time.t_end / self.time.dt - 1e-9)))

    def as_dict(self) -> dict:
        return to_dict(self)


def _check_petsc_tables(tables: dict[str, dict[str, Any]]) -> None:
    """[petsc.PREFIX] tables: names of letters, digits and '_' (the solver checks that
    the prefix is one of its own when it is built)."""
    for prefix, table in tables.items():
        for name in [prefix, *table]:
            if not re.fullmatch(r"[A-Za-z0-9_]+", name):
                raise ConfigError(f"petsc.{prefix}: '{name}' is not a PETSc option name "
                                  "(letters, digits and '_', without the leading '-')")


def scene_from_dict(data: dict, overrides: list[str] | None = None, source: str = "") -> Scene:
    """A validated Scene from plain data plus ``--set`` overrides."""
    data = apply_overrides(copy.deepcopy(data), overrides or [])
    fluid = data.get("fluid")
    if isinstance(fluid, dict) and "viscosity" in fluid and "dynamic_viscosity" in fluid:
        raise ConfigError("fluid.viscosity (kinematic) and fluid.dynamic_viscosity are both given:"
                          " give one")
    if source:
        data.setdefault("source", source)
    scene = from_dict(Scene, data, "scene")
    if scene.mesh is not None and scene.mesh.builder == "file":
        p = Path(scene.mesh.file)
        if not p.is_absolute() and source:
            cand = Path(source).parent / p
            if cand.exists():
                scene.mesh.file = str(cand)
    return scene


def load_scene(path: str | Path, overrides: list[str] | None = None) -> Scene:
    """Load and validate a scene file; raises ConfigError with a one-line message."""
    return scene_from_dict(read_toml(path), overrides, source=str(path))
