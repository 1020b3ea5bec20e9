"""Spheres without gas: the collision resolver alone (packings, granular tests)."""

from __future__ import annotations

from typing import final

import equinox as eqx
import jax.numpy as jnp

from ..particles import ParticleParams, ParticleState, init_state, make_advance
from ._common import (
    AbstractFreeSpheres,
    enable_precision,
    particle_fields,
    particle_keys,
    particle_params_from_config,
    particle_scene_from_config,
    resolved_scene_kw,
    scene_grid,
    start_particles,
)
from .base import Scene


class GranularState(eqx.Module):
    """Spheres without fluid, with the step counter and time the driver needs."""

    particles: ParticleState
    time: jnp.ndarray
    step: jnp.ndarray


class GranularParams(eqx.Module):
    particles: ParticleParams
    dt: jnp.ndarray = eqx.field(converter=jnp.asarray)
    time_origin: jnp.ndarray = eqx.field(converter=jnp.asarray, default=0.0)  # s, as FluidParams.time_origin


@final
class GranularModel(AbstractFreeSpheres):
    """``GranularState`` stepped by the collision resolver (no gas force); params ``GranularParams``."""

    name = "granular"
    state_type = GranularState
    diagnostic_groups = ("particles", "contacts")
    checkpoint_fields = {**particle_fields(lambda s: s.particles), "time": lambda s: s.time, "step": lambda s: s.step}
    differentiable = particle_keys(lambda p: p.particles)
    resolved_forces = False  # no gas

    def from_config(self, cfg, positions) -> Scene:
        enable_precision(cfg)
        grid = scene_grid(cfg)
        return Scene(model=self, particles=particle_scene_from_config(cfg, positions), **resolved_scene_kw(cfg, grid))

    def init(self, cfg, scene, positions):
        pos, vel0 = start_particles(cfg, scene, positions)
        ps = init_state(scene.particles, pos, vel0, dtype=scene.dtype)
        return GranularState(particles=ps, time=jnp.zeros((), scene.dtype), step=jnp.zeros((), jnp.int32))

    def step(self, scene):
        advance = make_advance(scene.particles)

        def granular(state: GranularState, params: GranularParams) -> GranularState:
            z = jnp.zeros_like(state.particles.pos)
            new = advance(state.particles, params.particles, z, z, params.dt)
            step = state.step + 1
            dtype = state.time.dtype
            return GranularState(particles=new, time=params.time_origin.astype(dtype) + step.astype(dtype) * params.dt, step=step)

        return granular

    def params(self, cfg, scene):
        return GranularParams(particles=particle_params_from_config(cfg, scene.dtype), dt=jnp.asarray(cfg.run.dt, scene.dtype),
                              time_origin=jnp.asarray(0.0, scene.dtype))

    def diagnostics(self, state, params, scene):
        return self.sphere_diagnostics(state, params, scene, None)

    def with_time_origin(self, params, origin):
        return eqx.tree_at(lambda q: q.time_origin, params, jnp.asarray(origin, jnp.result_type(params.dt)))
