"""Unresolved CFD-DEM: the volume-averaged gas on coarse cells, closure drag, the DNS's particles."""

from __future__ import annotations

import dataclasses
import math
from typing import final

import jax.numpy as jnp

from ..cfd_dem import MAX_DENSE_CELLS, CFDDEMParams, CFDDEMScene, CFDDEMState, make_cfd_dem_step, porosities
from ..cfd_dem import init_state as init_cfd_dem_state
from ..closures.drag import get_closure
from ..config import ConfigError
from ..particles import init_state
from ..tables import CLOSURE_NAMES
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
    resolved_forces = False  # the closures give the force
    continuity = "(eps u)"

    def check(self, cfg) -> None:
        """The gas cells against the particles, the closure and correction, the mapping, the explicit
        drag's time-step limit and the dense pressure solve's size."""
        pt, c = cfg.particles, cfg.cfd_dem
        if c.closure not in CLOSURE_NAMES:
            raise ConfigError(f"cfd_dem.closure = {c.closure!r}: must be one of {', '.join(CLOSURE_NAMES)}")
        if not c.drag_scale > 0:
            raise ConfigError(f"cfd_dem.drag_scale = {c.drag_scale}: must be > 0 (1 = the closure as published)")
        if any(abs(a) > 50 for a in c.correction):
            raise ConfigError(f"cfd_dem.correction = {list(c.correction)}: coefficients of exp(a0 + a1 (1 - eps) + a2 T*) "
                              "must lie in [-50, 50] (0, 0, 0: the closure as published)")
        if c.correction[2] != 0 and not cfg.boundary.inflow_velocity > 0:
            raise ConfigError("cfd_dem.correction: a2 (the granular-temperature term, T* = theta / U0^2) needs an inflow "
                              "velocity U0 > 0")
        if pt.motion == "prescribed":
            raise ConfigError("particles.motion = 'prescribed': run.model = 'cfd-dem' takes 'free' or 'fixed' particles")
        if (c.mapping == "gaussian") != (c.smoothing_length > 0) or c.smoothing_length < 0:
            raise ConfigError(f"cfd_dem.smoothing_length = {c.smoothing_length}: must be > 0 (m) with mapping = 'gaussian' "
                              f"and 0 otherwise (mapping = {c.mapping!r})")
        if not cfg.fluid.enabled or cfg.fluid.hold_mean_velocity or any(v != 0.0 for v in cfg.fluid.body_force):
            raise ConfigError("run.model = 'cfd-dem': needs fluid.enabled = true, without hold_mean_velocity or body_force")
        if pt.hold_mean_velocity:
            raise ConfigError("particles.hold_mean_velocity: not available with run.model = 'cfd-dem'")
        h = min(cfg.spacing)
        if h < 1.5 * pt.diameter:
            raise ConfigError(f"domain.cells = {list(cfg.domain.cells)}: gas cells of {h * 1e3:.3g} mm are {h / pt.diameter:.2f} "
                              f"particle diameters; run.model = 'cfd-dem' needs >= 1.5 (about 3 is usual)")
        # the drag is explicit: the gas's relaxation rate beta / (eps rho) = 18 mu (1 - eps) F_A / (rho d^2)
        # in a dense packing (eps = 0.36) times dt must stay below 1 (forward Euler: 2 is the stability edge)
        eps = 0.36
        u = max(cfg.boundary.inflow_velocity, 0.1)
        fa = float(get_closure(c.closure)(eps, cfg.fluid.density * pt.diameter * u / cfg.fluid.viscosity)) * c.drag_scale
        rate = 18.0 * cfg.fluid.viscosity * (1.0 - eps) * fa / (cfg.fluid.density * pt.diameter**2)
        if rate * cfg.run.dt > 1.0:
            raise ConfigError(f"run.dt = {cfg.run.dt:g}: the explicit drag relaxes the gas at {rate:.3g} 1/s in a packed bed "
                              f"(dt x rate = {rate * cfg.run.dt:.3g} > 1); allowed run.dt <= {1.0 / rate:.3g} s")
        n = math.prod(cfg.domain.cells)
        if n > MAX_DENSE_CELLS:
            raise ConfigError(f"domain.cells = {list(cfg.domain.cells)}: {n} gas cells; run.model = 'cfd-dem' solves the "
                              f"pressure densely and allows at most {MAX_DENSE_CELLS}")

    def plan(self, cfg, grid, nbytes):
        """The gas cells in particle diameters and the closure; the pressure is solved densely."""
        return {"poisson": "dense direct, variable coefficient", "gas_cell_over_d": [h / cfg.particles.diameter for h in grid.spacing],
                "closure": cfg.cfd_dem.closure, "drag_scale": cfg.cfd_dem.drag_scale}, 0.0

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
