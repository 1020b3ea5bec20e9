"""Config -> static :class:`Scene` (what the step contains) + initial state + parameters.

The Scene is frozen and hashable: it decides shapes and code paths at trace time, and is the
cache key of compiled steps (:func:`fluidbed_jax.simulate.compiled_chunk`). Physical numbers live in
:class:`~fluidbed_jax.fluid.step.FluidParams` as arrays, so a sweep over them reuses the compiled step.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .config import Config
from .fluid.operators import apply_velocity_bc
from .fluid.poisson import default_poisson_method
from .fluid.step import FluidParams, FluidState, make_fluid_step, zero_state
from .grid import Grid


@dataclasses.dataclass(frozen=True)
class Scene:
    grid: Grid
    precision: str = "float32"
    viscous: str = "explicit"
    poisson: str = "dense"

    @property
    def dtype(self):
        return jnp.float64 if self.precision == "float64" else jnp.float32


def scene_from_config(cfg: Config) -> Scene:
    if cfg.run.precision == "float64" and not jax.config.jax_enable_x64:
        # float64 arrays need JAX's x64 mode; without it jnp silently makes float32.
        jax.config.update("jax_enable_x64", True)
    grid = Grid(tuple(cfg.domain.cells), tuple(cfg.domain.size), cfg.bc)
    poisson = cfg.numerics.poisson
    if poisson == "auto":
        poisson = default_poisson_method(grid)
    return Scene(grid=grid, precision=cfg.run.precision, viscous=cfg.numerics.viscous, poisson=poisson)


def make_step(scene: Scene):
    """The pure step ``(state, params) -> state`` of a scene."""
    return make_fluid_step(scene.grid, scene.dtype, viscous=scene.viscous, poisson=scene.poisson)


def params_from_config(cfg: Config, scene: Scene) -> FluidParams:
    dt = scene.dtype
    return FluidParams(
        density=jnp.asarray(cfg.fluid.density, dt),
        viscosity=jnp.asarray(cfg.fluid.viscosity, dt),
        dt=jnp.asarray(cfg.run.dt, dt),
        body_force=jnp.asarray(cfg.fluid.body_force, dt),
        inflow_velocity=jnp.asarray(cfg.boundary.inflow_velocity, dt),
    )


def taylor_green_fields(grid: Grid, amplitude: float = 1.0):
    """2-D Taylor–Green vortex in x–y on a 2 pi periodic box: u = A sin x cos y, v = -A cos x sin y."""
    X = np.meshgrid(*grid.component_coords(0), indexing="ij")
    Y = np.meshgrid(*grid.component_coords(1), indexing="ij")
    u = amplitude * np.sin(X[0]) * np.cos(X[1])
    v = -amplitude * np.cos(Y[0]) * np.sin(Y[1])
    w = np.zeros(grid.component_shape(2))
    return u, v, w


def initial_state(cfg: Config, scene: Scene) -> FluidState:
    grid, dt = scene.grid, scene.dtype
    st = zero_state(grid, dt)
    init = cfg.initial
    if init.kind == "rest":
        vel = st.vel
    elif init.kind == "uniform":
        vel = tuple(jnp.full(grid.component_shape(c), init.velocity[c], dt) for c in range(3))
    else:
        vel = tuple(jnp.asarray(f, dt) for f in taylor_green_fields(grid, init.amplitude))
    inflow = jnp.asarray(cfg.boundary.inflow_velocity, dt)
    vel = tuple(apply_velocity_bc(vel[c], c, grid, inflow) for c in range(3))
    return FluidState(vel=vel, p=st.p, tendency=st.tendency, time=st.time, step=st.step)
