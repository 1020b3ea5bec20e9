"""The gas alone: the incompressible Navier–Stokes step on the staggered grid."""

from __future__ import annotations

from typing import final

import equinox as eqx
import jax.numpy as jnp

from ..fluid.step import FluidState, make_fluid_step
from . import diagnostics as dg
from ._common import (
    enable_precision,
    fluid_kw,
    fluid_params_from_config,
    gas_fields,
    gas_keys,
    initial_fluid_state,
    resolved_scene_kw,
    scene_grid,
)
from .base import AbstractModel, Scene


@final
class FluidModel(AbstractModel):
    """``FluidState`` stepped by :func:`fluidbed_jax.fluid.step.make_fluid_step`; params ``FluidParams``."""

    name = "fluid"
    state_type = FluidState
    diagnostic_groups = ("fluid",)
    has_spheres = False
    checkpoint_fields = gas_fields(lambda s: s)
    differentiable = gas_keys(lambda p: p)

    def from_config(self, cfg, positions) -> Scene:
        enable_precision(cfg)
        return Scene(model=self, **resolved_scene_kw(cfg, scene_grid(cfg)))

    def init(self, cfg, scene, positions):
        return initial_fluid_state(cfg, scene)

    def step(self, scene):
        return make_fluid_step(scene.grid, scene.dtype, **fluid_kw(scene))

    def params(self, cfg, scene):
        return fluid_params_from_config(cfg, scene.dtype)

    def diagnostics(self, state, params, scene):
        return dg.fluid_diagnostics(state, params, scene.grid)

    def fluid(self, state):
        return state

    def with_time_origin(self, params, origin):
        return eqx.tree_at(lambda q: q.time_origin, params, jnp.asarray(origin, jnp.result_type(params.dt)))

