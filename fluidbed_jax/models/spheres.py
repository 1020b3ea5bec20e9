"""Fixed or prescribed spheres in the gas: the fluid step with the immersed boundary's forcing."""

from __future__ import annotations

from typing import final

import jax.numpy as jnp

from ..config import MIN_FREE_DENSITY_RATIO, ConfigError
from ..tables import KERNEL_SUPPORT
from ..ib import IBParams, IBScene, IBState, MarkerLayout, Spheres, auto_marker_count, init_ib_state, make_ib_step
from . import diagnostics as dg
from ._common import (
    attribute_fields,
    enable_precision,
    fluid_kw,
    fluid_params_from_config,
    gas_fields,
    gas_keys,
    initial_fluid_state,
    kinematics_fields,
    resolved_scene_kw,
    scene_grid,
    sphere_triple,
    start_particles,
)
from .base import AbstractModel, Differentiable, Scene


def ib_scene(cfg, grid) -> IBScene:
    """The immersed boundary's static scene: markers, kernel, passes, scheme and transfers."""
    pt = cfg.particles
    count = cfg.ib.markers or auto_marker_count(pt.diameter / 2, grid.spacing[0], cfg.ib.retraction)
    # free spheres: the bed step (coupled.py) always rebuilds the stencils and ignores
    # IBScene.motion, which only selects the fixed/prescribed variants of make_ib_step
    motion = "fixed" if pt.motion == "free" else pt.motion
    return IBScene(pt.count, MarkerLayout(count, cfg.ib.retraction), cfg.ib.kernel, cfg.ib.iterations, motion,
                   cfg.ib.transfer, cfg.ib.scheme)


def check_resolved_spheres(cfg) -> None:
    """Spheres resolved by the immersed boundary: equal spacing, at least 4 grid spacings per
    diameter, and free spheres not lighter than the lowest density ratio measured stable."""
    pt, h = cfg.particles, cfg.spacing
    if max(h) - min(h) > 1e-6 * max(h):
        raise ConfigError(f"domain: the immersed boundary needs equal spacing on all axes, got h = {list(h)} m")
    ratio = pt.diameter / h[0]
    if ratio < 4.0:
        raise ConfigError(f"particles.diameter = {pt.diameter:g} m is {ratio:.2f} grid spacings: need >= 4 (refine domain.cells)")
    if pt.density < MIN_FREE_DENSITY_RATIO * cfg.fluid.density and pt.motion == "free":
        raise ConfigError(
            f"particles.density = {pt.density:g}: free spheres need rho_p / rho_f >= {MIN_FREE_DENSITY_RATIO} "
            f"(got {pt.density / cfg.fluid.density:.3g}; the lowest density ratio measured stable)"
        )


def ib_plan(cfg, grid, nbytes: int) -> tuple[dict, float]:
    """The resolved spheres' resolution, markers and the immersed boundary's memory."""
    pt = cfg.particles
    nl = cfg.ib.markers or auto_marker_count(pt.diameter / 2, grid.spacing[0], cfg.ib.retraction)
    W = KERNEL_SUPPORT[cfg.ib.kernel]
    M = nl * pt.count
    # stencils (corner + 2 x 3 one-dimensional weight vectors, per component) and the
    # W^3 windows of one transfer, per component
    ib_bytes = 3 * M * (3 * 4 + 6 * W * nbytes) + 2 * M * W**3 * nbytes
    return {"d_over_dx": pt.diameter / grid.spacing[0], "markers_per_sphere": nl, "markers": M,
            "ib_forcing_passes": cfg.ib.iterations, "ib_memory_MB": ib_bytes / 1e6}, ib_bytes


@final
class SpheresModel(AbstractModel):
    """``IBState``: the gas and spheres that are held fixed or move as prescribed (``IBParams``).
    Fixed spheres' interpolation stencils are computed once at the start (derived on restart)."""

    name = "ib"
    state_type = IBState
    diagnostic_groups = ("fluid", "particles")
    checkpoint_fields = {**gas_fields(lambda s: s.fluid), **kinematics_fields(lambda s: s.spheres),
                         **attribute_fields(force="force", torque="torque", marker_force="marker_force")}
    derived_fields = (lambda s: s.stencils,)
    differentiable = {**gas_keys(lambda p: p.fluid), "particles.diameter": Differentiable(lambda p: [p.radius], 0.5)}
    fixed_start_keys = {"particles.diameter": "precomputed stencils"}

    def check(self, cfg) -> None:
        check_resolved_spheres(cfg)

    def plan(self, cfg, grid, nbytes):
        return ib_plan(cfg, grid, nbytes)

    def from_config(self, cfg, positions) -> Scene:
        enable_precision(cfg)
        grid = scene_grid(cfg)
        return Scene(model=self, ib=ib_scene(cfg, grid), **resolved_scene_kw(cfg, grid))

    def init(self, cfg, scene, positions):
        pos, vel0 = start_particles(cfg, scene, positions)
        sph = Spheres(pos=pos, vel=vel0, omega=jnp.zeros_like(pos))
        radius = jnp.asarray(cfg.particles.diameter / 2, scene.dtype)
        return init_ib_state(initial_fluid_state(cfg, scene), sph, scene.ib, scene.grid, radius)

    def step(self, scene):
        return make_ib_step(scene.grid, scene.dtype, scene.ib, **fluid_kw(scene))

    def params(self, cfg, scene):
        return IBParams(fluid=fluid_params_from_config(cfg, scene.dtype), radius=jnp.asarray(cfg.particles.diameter / 2, scene.dtype))

    def diagnostics(self, state, params, scene):
        out = dg.fluid_diagnostics(state.fluid, params.fluid, scene.grid)
        pos, vel, _ = self.kinematics(state)
        out.update(dg.particle_diagnostics(pos, vel, state.force, None, params.radius, scene.grid))
        return out

    def describe(self, cfg):
        return f"{cfg.particles.motion} spheres"

    def fluid(self, state):
        return state.fluid

    def kinematics(self, state):
        return sphere_triple(state.spheres)
