"""The DNS bed: free spheres in the gas, the immersed boundary coupled to Newton–Euler and the
collision resolver."""

from __future__ import annotations

from typing import final

from ..coupled import BedParams, BedState, init_bed_state, make_bed_step
from ..particles import init_state
from ._common import (
    AbstractFreeSpheres,
    attribute_fields,
    enable_precision,
    fluid_kw,
    fluid_params_from_config,
    gas_fields,
    gas_keys,
    initial_fluid_state,
    particle_fields,
    particle_keys,
    particle_params_from_config,
    particle_scene_from_config,
    split_spheres,
    resolved_scene_kw,
    scene_grid,
    start_particles,
)
from .base import Scene
from .spheres import check_resolved_spheres, ib_plan, ib_scene


@final
class BedModel(AbstractFreeSpheres):
    """``BedState`` stepped by :func:`fluidbed_jax.coupled.make_bed_step`; params ``BedParams``."""

    name = "bed"
    state_type = BedState
    diagnostic_groups = ("fluid", "particles", "bed", "contacts")
    checkpoint_fields = {**gas_fields(lambda s: s.fluid), **particle_fields(lambda s: s.particles),
                         **attribute_fields(force="force", torque="torque", acceleration="accel",
                                            angular_acceleration="alpha", marker_force="marker_force")}
    differentiable = {**gas_keys(lambda p: p.fluid), **particle_keys(lambda p: p.particles)}

    def check(self, cfg) -> None:
        check_resolved_spheres(cfg)

    def plan(self, cfg, grid, nbytes):
        return ib_plan(cfg, grid, nbytes)

    def from_config(self, cfg, positions) -> Scene:
        enable_precision(cfg)
        grid = scene_grid(cfg)
        kw = resolved_scene_kw(cfg, grid)
        return Scene(model=self, ib=ib_scene(cfg, grid), particles=split_spheres(particle_scene_from_config(cfg, positions),
                                                                                 cfg, grid, positions, kw), **kw)

    def init(self, cfg, scene, positions):
        pos, vel0 = start_particles(cfg, scene, positions)
        return init_bed_state(initial_fluid_state(cfg, scene), init_state(scene.particles, pos, vel0, dtype=scene.dtype), scene.ib)

    def step(self, scene):
        return make_bed_step(scene.grid, scene.dtype, scene.ib, scene.particles, hold_particle_mean=scene.hold_particle_mean,
                             **fluid_kw(scene))

    def params(self, cfg, scene):
        return BedParams(fluid=fluid_params_from_config(cfg, scene.dtype), particles=particle_params_from_config(cfg, scene.dtype))

    def diagnostics(self, state, params, scene):
        return self.sphere_diagnostics(state, params, scene, state.force, gas=state.fluid)

    def describe(self, cfg):
        return "bed (free spheres)"

    def fluid(self, state):
        return state.fluid
