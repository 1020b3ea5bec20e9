"""Pieces the models share: the scene's common part, the gas's parameters and start, the spheres'
static scene, parameters and start, and the stable checkpoint names of the gas and the spheres."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..config import ConfigError
from ..fluid.operators import apply_velocity_bc
from ..fluid.poisson import default_poisson_method
from ..fluid.step import FluidParams, FluidState, zero_state
from ..grid import Grid
from ..ib.split import auto_capacity
from ..particles import ParticleParams, faces_from_bc, particle_scene
from ..sharding import SHARD_AXES, DeviceError, device_mesh
from . import diagnostics as dg
from .base import AbstractModel


def enable_precision(cfg) -> None:
    """float64 arrays need JAX's x64 mode; without it jnp silently makes float32."""
    if cfg.run.precision == "float64" and not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)


def scene_grid(cfg) -> Grid:
    return Grid(tuple(cfg.domain.cells), tuple(cfg.domain.size), cfg.bc)


def resolved_scene_kw(cfg, grid: Grid) -> dict:
    """The scene fields of a DNS (the resolved gas): solver choices, mean-flow hold and devices."""
    poisson = cfg.numerics.poisson
    if poisson == "auto":
        poisson = default_poisson_method(grid)
    devices = cfg.run.devices * jax.process_count()  # the mesh spans every process's devices
    if devices > 1:
        try:
            device_mesh(devices)
        except DeviceError as e:
            raise ConfigError(str(e)) from None
    return dict(grid=grid, precision=cfg.run.precision, viscous=cfg.numerics.viscous, poisson=poisson,
                mean_flow_axes=tuple(a for a in range(3) if cfg.fluid.hold_mean_velocity and grid.periodic(a)),
                hold_particle_mean=cfg.particles.hold_mean_velocity, fluid=cfg.fluid.enabled,
                devices=devices, shard_axis=SHARD_AXES[cfg.run.shard_axis])


def fluid_kw(scene) -> dict:
    return dict(viscous=scene.viscous, poisson=scene.poisson, mean_flow_axes=scene.mean_flow_axes)


def fluid_params_from_config(cfg, dtype) -> FluidParams:
    return FluidParams(
        density=jnp.asarray(cfg.fluid.density, dtype),
        viscosity=jnp.asarray(cfg.fluid.viscosity, dtype),
        dt=jnp.asarray(cfg.run.dt, dtype),
        body_force=jnp.asarray(cfg.fluid.body_force, dtype),
        inflow_velocity=jnp.asarray(cfg.boundary.inflow_velocity, dtype),
        inflow_ramp_time=jnp.asarray(cfg.boundary.inflow_ramp_time, dtype),
        mean_velocity=jnp.asarray(cfg.fluid.mean_velocity, dtype),
        time_origin=jnp.asarray(0.0, dtype),
    )


def taylor_green_fields(grid: Grid, amplitude: float = 1.0):
    """2-D Taylor–Green vortex in x–y on a 2 pi periodic box: u = A sin x cos y, v = -A cos x sin y."""
    X = np.meshgrid(*grid.component_coords(0), indexing="ij")
    Y = np.meshgrid(*grid.component_coords(1), indexing="ij")
    u = amplitude * np.sin(X[0]) * np.cos(X[1])
    v = -amplitude * np.cos(Y[0]) * np.sin(Y[1])
    w = np.zeros(grid.component_shape(2))
    return u, v, w


def initial_fluid_state(cfg, scene) -> FluidState:
    grid, dt = scene.grid, scene.dtype
    st = zero_state(grid, dt)
    init = cfg.initial
    if init.kind == "rest":
        vel = st.vel
    elif init.kind == "uniform":
        vel = tuple(jnp.full(grid.component_shape(c), init.velocity[c], dt) for c in range(3))
    else:
        vel = tuple(jnp.asarray(f, dt) for f in taylor_green_fields(grid, init.amplitude))
    inflow = jnp.asarray(cfg.boundary.inflow_velocity if cfg.boundary.inflow_ramp_time == 0 else 0.0, dt)
    vel = tuple(apply_velocity_bc(vel[c], c, grid, inflow) for c in range(3))
    return FluidState(vel=vel, p=st.p, tendency=st.tendency, time=st.time, step=st.step)


def particle_faces(cfg):
    """The spheres' face kinds: the fluid's (:func:`faces_from_bc`), with a wall at each sieve."""
    faces = faces_from_bc(cfg.bc)
    if not (cfg.particles.top_sieve and cfg.fluid.enabled):
        return faces
    return tuple((f[0], "wall" if cfg.bc[a][1] == "outflow" else f[1]) for a, f in enumerate(faces))


def particle_scene_from_config(cfg, positions):
    """The collision resolver's static scene, its capacities sized from ``positions``."""
    pt = cfg.particles
    return particle_scene(
        pt.count, cfg.particle_box(), particle_faces(cfg), pt.diameter / 2, positions,
        substeps=cfg.collisions.substeps, contact_substeps=cfg.collisions.contact_substeps, search=cfg.collisions.search,
    )


def split_spheres(pscene, cfg, grid: Grid, positions, scene_kw: dict):
    """``pscene`` with its per-device sphere capacity (:mod:`fluidbed_jax.ib.split`) sized from
    ``positions`` when the fields are split over devices; unchanged otherwise (or without positions:
    every device then works on every sphere)."""
    if scene_kw["devices"] <= 1 or positions is None:
        return pscene
    cap = auto_capacity(np.asarray(positions), grid, scene_kw["shard_axis"], scene_kw["devices"], cfg.ib.kernel,
                        pscene.radius_max)
    return dataclasses.replace(pscene, device_spheres=cap)


def particle_params_from_config(cfg, dtype) -> ParticleParams:
    pt = cfg.particles
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return ParticleParams(
        f(pt.diameter / 2), f(pt.density), f(pt.restitution), f(pt.friction), f(pt.tangential_restitution),
        wall_restitution=None if pt.wall_restitution == -1.0 else f(pt.wall_restitution),
        wall_friction=None if pt.wall_friction == -1.0 else f(pt.wall_friction),
        wall_tangential_restitution=None if pt.wall_tangential_restitution == -2.0 else f(pt.wall_tangential_restitution),
        gravity=f(pt.gravity),
    )


def start_particles(cfg, scene, positions):
    """The spheres' start: ``positions`` and the config's initial velocity, in the scene's dtype."""
    pos = jnp.asarray(positions, scene.dtype)
    vel0 = jnp.broadcast_to(jnp.asarray(cfg.particles.velocity, scene.dtype), pos.shape)
    return pos, vel0


def sphere_triple(ps):
    return ps.pos, ps.vel, ps.omega


# ---------------------------------------------------------------------------------------------
# Stable checkpoint names. ``at`` is the path from the model's state to the part named.


def gas_fields(at, tendency: bool = True, porosity: bool = False) -> dict:
    """The gas's velocity components, pressure (and tendencies or porosity) and clock."""
    out = {n: (lambda s, c=c: at(s).vel[c]) for c, n in enumerate("uvw")}
    out["p"] = lambda s: at(s).p
    if tendency:
        out.update({f"tendency_{n}": (lambda s, c=c: at(s).tendency[c]) for c, n in enumerate("uvw")})
    if porosity:
        out["porosity"] = lambda s: at(s).eps
    out["time"] = lambda s: at(s).time
    out["step"] = lambda s: at(s).step
    return out


def kinematics_fields(at) -> dict:
    """The spheres' centres, velocities and spins (``at``: state -> its ``pos``, ``vel``, ``omega``
    holder, the IB's ``Spheres`` or the resolver's ``Kinematics``)."""
    return {"sphere_position": lambda s: at(s).pos, "sphere_velocity": lambda s: at(s).vel,
            "sphere_spin": lambda s: at(s).omega}


# The collision resolver's state: stable name -> path from the ParticleState.
PARTICLE_STATE_NAMES = {
    "neighbours": ("neighbours", "idx"), "neighbour_reference": ("neighbours", "reference"),
    "contact_age": ("pair_history", "age"), "contact_impact": ("pair_history", "impact"),
    "contact_spring": ("pair_history", "spring"), "contact_normal": ("pair_history", "normal"),
    "wall_contact_age": ("wall_history", "age"), "wall_contact_impact": ("wall_history", "impact"),
    "wall_contact_spring": ("wall_history", "spring"),
    "escaped": ("escaped",), "overflow": ("overflow",), "contact_count": ("contacts",), "max_overlap": ("max_overlap",),
}
# the wall histories' stable names -> their WallHistory field (a sieve added on restart widens them)
WALL_HISTORY_FIELDS = {n: path[1] for n, path in PARTICLE_STATE_NAMES.items() if path[0] == "wall_history"}


def particle_fields(at) -> dict:
    out = kinematics_fields(lambda s: at(s).kinematics)
    out.update({n: (lambda s, path=path: functools.reduce(getattr, path, at(s))) for n, path in PARTICLE_STATE_NAMES.items()})
    return out


def gas_keys(at) -> dict:
    """The gas's differentiable config keys; ``at`` is the path from the params to the ``FluidParams``."""
    from .base import Differentiable

    return {"fluid.density": Differentiable(lambda p: [at(p).density]),
            "fluid.viscosity": Differentiable(lambda p: [at(p).viscosity]),
            "boundary.inflow_velocity": Differentiable(lambda p: [at(p).inflow_velocity])}


def particle_keys(at) -> dict:
    """The spheres' differentiable config keys (``at``: params -> ``ParticleParams``). A sphere
    parameter moves its wall twin too where the config leaves the wall's at "same as the spheres"
    (:func:`fluidbed_jax.sensitivity._leaves_of`)."""
    from .base import Differentiable

    names = ("restitution", "friction", "tangential_restitution", "wall_restitution", "wall_friction",
             "wall_tangential_restitution")
    out = {"particles.density": Differentiable(lambda p: [at(p).density]),
           "particles.diameter": Differentiable(lambda p: [at(p).radius], 0.5)}
    out.update({f"particles.{n}": Differentiable(lambda p, n=n: [getattr(at(p), n)]) for n in names})
    return out


def attribute_fields(**names) -> dict:
    """Top-level state attributes under stable names: ``force="force"``."""
    return {n: (lambda s, a=a: getattr(s, a)) for n, a in names.items()}


class AbstractFreeSpheres(AbstractModel):
    """The models whose spheres the collision resolver moves (``state.particles``, a
    ``ParticleState``; ``params.particles``, ``ParticleParams``): the bed, granular, CFD-DEM."""

    scene_needs_positions = True

    def kinematics(self, state):
        return sphere_triple(state.particles)

    def particle_state(self, state):
        return state.particles

    def sphere_diagnostics(self, state, params, scene, force, gas=None, face_porosity=None) -> dict:
        """The gas's diagnostics (``gas``: its state, or ``None``), the spheres', their largest
        overlap, and with gas the pressure drop."""
        out = {} if gas is None else dg.fluid_diagnostics(gas, params.fluid, scene.grid, face_porosity)
        ps, pp = state.particles, params.particles
        out.update(dg.particle_diagnostics(ps.pos, ps.vel, force, dg.sphere_mass(pp, ps.pos.dtype), pp.radius, scene.grid))
        out["max_overlap"] = ps.max_overlap
        if gas is not None:
            out["pressure_drop"] = dg.pressure_drop(gas.p)
        return out
