"""Unresolved CFD-DEM: the volume-averaged gas on coarse cells, closure drag, the DNS's particles."""

from __future__ import annotations

import dataclasses
from typing import final

import jax.numpy as jnp

from ..cfd_dem import CFDDEMParams, CFDDEMScene, CFDDEMState, make_cfd_dem_step, porosities
from ..cfd_dem import init_state as init_cfd_dem_state
from ..particles import init_state
from ._common import (
    AbstractFreeSpheres,
    attribute_fields,
    enable_precision,
    fluid_params_from_config,
    gas_fields,
    gas_keys,
    initial_fluid_state,
    particle_fields,
    particle_keys,
    particle_params_from_config,
    particle_scene_from_config,
    scene_grid,
    start_particles,
)
from .base import Differentiable, Scene


@final
class CFDDEMModel(AbstractFreeSpheres):
    """``CFDDEMState`` stepped by :func:`fluidbed_jax.cfd_dem.make_cfd_dem_step`; params ``CFDDEMParams``."""

    name = "cfd-dem"
    state_type = CFDDEMState
    diagnostic_groups = ("fluid", "particles", "bed", "contacts")
    checkpoint_fields = {**gas_fields(lambda s: s.gas, tendency=False, porosity=True), **particle_fields(lambda s: s.particles),
                         **attribute_fields(force="force", drag="drag", torque="torque")}
    differentiable = {**gas_keys(lambda p: p.fluid), **particle_keys(lambda p: p.particles),
                      "cfd_dem.drag_scale": Differentiable(lambda p: [p.drag_scale])}
    fixed_start_keys = {"particles.diameter": "initial porosity"}

    def from_config(self, cfg, positions) -> Scene:
        enable_precision(cfg)
        grid = scene_grid(cfg)
        pscene = particle_scene_from_config(cfg, positions)
        cd = CFDDEMScene(grid, pscene, cfg.cfd_dem.closure, cfg.run.precision, fixed=cfg.particles.motion == "fixed",
                         mapping=cfg.cfd_dem.mapping, smoothing_length=cfg.cfd_dem.smoothing_length)
        return Scene(grid=grid, model=self, precision=cfg.run.precision, viscous=cfg.numerics.viscous, poisson="dense",
                     particles=pscene, cfd_dem=cd)

    def init(self, cfg, scene, positions):
        pos, vel0 = start_particles(cfg, scene, positions)
        st = init_cfd_dem_state(init_state(scene.particles, pos, vel0, dtype=scene.dtype), scene.cfd_dem, cfg.particles.diameter / 2)
        fl = initial_fluid_state(cfg, scene)  # the inflow faces of a gas at rest (superficial over eps there)
        return dataclasses.replace(st, gas=dataclasses.replace(st.gas, vel=fl.vel))

    def step(self, scene):
        return make_cfd_dem_step(scene.cfd_dem)

    def params(self, cfg, scene):
        return CFDDEMParams(fluid=fluid_params_from_config(cfg, scene.dtype), particles=particle_params_from_config(cfg, scene.dtype),
                            drag_scale=jnp.asarray(cfg.cfd_dem.drag_scale, scene.dtype),
                            correction=jnp.asarray(cfg.cfd_dem.correction, scene.dtype))

    def diagnostics(self, state, params, scene):
        ps = state.particles
        _, eps_f = porosities(ps.pos, params.particles.radius, scene.grid, ps.pos.dtype, scene.cfd_dem.map_kw)
        return self.sphere_diagnostics(state, params, scene, state.force, gas=state.gas, face_porosity=eps_f)

    def describe(self, cfg):
        return "cfd-dem (unresolved: volume-averaged gas on the cells, closure drag)"

    def fluid(self, state):
        return state.gas

    def with_particle_scene(self, scene, pscene):
        """A CFD-DEM scene's step reads its own copy of the particle scene: both get the capacities."""
        return dataclasses.replace(scene, particles=pscene, cfd_dem=dataclasses.replace(scene.cfd_dem, particles=pscene))
