"""The particle-resolved step: fluid prediction, immersed-boundary forcing, projection.

Static choices (:class:`IBScene`): number of spheres, marker layout, kernel, forcing iterations, the
transfer implementation (XLA's windowed gather and scatter, or on a CPU the host loops of
:mod:`fluidbed_jax.ib.host`, for spheres that move: fixed spheres keep their precomputed XLA
stencils) and the sphere motion:

* ``"fixed"``: spheres never move; the stencils are computed once, outside the step, and carried in
  the state (no kernel evaluation inside the step);
* ``"prescribed"``: spheres move with their (constant) velocity and spin; stencils are rebuilt every
  step from the positions.

Freely moving spheres (Newton–Euler and collisions) build on this in :mod:`fluidbed_jax.particles`.
Markers are placed at the sphere positions of the start of the step and forced toward the rigid
velocity; prescribed spheres then advance by ``v dt`` (exact for uniform translation).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp

from ..fluid.step import FluidParams, FluidState, make_fluid_stages
from ..grid import Grid
from .forcing import direct_forcing, marker_kinematics, marker_offsets, sphere_force_torque
from .markers import MarkerLayout
from .transfer import TRANSFERS, make_stencils, resolve_transfer

MOTIONS = ("fixed", "prescribed")


@dataclasses.dataclass(frozen=True)
class IBScene:
    """What the IB part of a step contains (static, hashable)."""

    n_spheres: int
    layout: MarkerLayout
    kernel: str = "roma3"
    iterations: int = 1
    motion: str = "fixed"
    transfer: str = "xla"

    def __post_init__(self):
        if self.motion not in MOTIONS:
            raise ValueError(f"sphere motion {self.motion!r}; allowed: {MOTIONS}")
        if self.iterations < 1:
            raise ValueError(f"forcing iterations {self.iterations}: must be >= 1")
        if self.transfer not in TRANSFERS:
            raise ValueError(f"IB transfer {self.transfer!r}; allowed: {', '.join(TRANSFERS)}")


class Spheres(eqx.Module):
    """Sphere kinematics, arrays only: ``pos``, ``vel``, ``omega`` ``(N, 3)`` in m, m/s, rad/s."""

    pos: jnp.ndarray
    vel: jnp.ndarray
    omega: jnp.ndarray


class IBState(eqx.Module):
    """Fluid + spheres. ``force``/``torque``: the fluid's force (N) and torque (N m) on each sphere
    during the last step; ``stencils``: precomputed for fixed scenes, else ``None``."""

    fluid: FluidState
    spheres: Spheres
    force: jnp.ndarray
    torque: jnp.ndarray
    stencils: tuple | None = None


class IBParams(eqx.Module):
    fluid: FluidParams
    radius: jnp.ndarray = eqx.field(converter=jnp.asarray)  # m


def uniform_spacing(grid: Grid) -> float:
    """The grid spacing, which the IB needs equal on all axes (ValueError otherwise)."""
    h = grid.spacing
    if max(h) - min(h) > 1e-9 * max(h):
        raise ValueError(f"the immersed boundary needs a uniform grid spacing; got {h}")
    return h[0]


def init_ib_state(fluid: FluidState, spheres: Spheres, scene: IBScene, grid: Grid, radius) -> IBState:
    dtype = fluid.vel[0].dtype
    zeros = jnp.zeros((scene.n_spheres, 3), dtype)
    stencils = None
    if scene.motion == "fixed":
        off = marker_offsets(scene.layout, radius, uniform_spacing(grid), dtype=dtype)
        X, _ = marker_kinematics(spheres.pos, spheres.vel, spheres.omega, off)
        stencils = make_stencils(X, grid, scene.kernel)
    return IBState(fluid=fluid, spheres=spheres, force=zeros, torque=zeros, stencils=stencils)


def make_ib_stage(grid: Grid, dtype, scene: IBScene):
    """The immersed-boundary stage shared by every sphere motion (fixed, prescribed, free).

    Returns ``stage(vel, pos, vel_p, omega, radius, fluid_params, stencils=None) -> (vel, F_IB, T_IB)``:
    the markers of spheres at ``pos`` (N, 3) forced toward the rigid velocity ``vel_p + omega x r``
    (direct forcing, ``scene.iterations`` passes) on the predicted velocity ``vel``; ``F_IB``,
    ``T_IB`` (N, 3) the force (N) and torque (N m) of the gas on each sphere from the forcing.
    ``stencils``: precomputed (fixed spheres), or ``None`` to build them from the markers.
    """
    h = uniform_spacing(grid)

    def stage(vel, pos, vel_p, omega, radius, fp: FluidParams, stencils=None):
        off = marker_offsets(scene.layout, radius, h, dtype=dtype)
        X, V = marker_kinematics(pos, vel_p, omega, off)
        if stencils is None:
            stencils = make_stencils(X, grid, scene.kernel, resolve_transfer(scene.transfer))
        dvl = scene.layout.marker_volume(radius, h)
        vel, incr = direct_forcing(vel, stencils, V, scene.iterations, dvl / h**3, grid)
        force, torque = sphere_force_torque(incr, off, scene.n_spheres, dvl, fp.density, fp.dt)
        return vel, force, torque

    return stage


def make_ib_step(grid: Grid, dtype, scene: IBScene, *, viscous="explicit", poisson="dense", mean_flow_axes=()):
    """``step(state: IBState, params: IBParams) -> IBState``, pure and jit-able."""
    predict, correct = make_fluid_stages(grid, dtype, viscous=viscous, poisson=poisson, mean_flow_axes=mean_flow_axes)
    ib_stage = make_ib_stage(grid, dtype, scene)

    def step(state: IBState, params: IBParams) -> IBState:
        fp = params.fluid
        sph = state.spheres
        vel, H = predict(state.fluid, fp)
        stencils = state.stencils if scene.motion == "fixed" else None
        vel, force, torque = ib_stage(vel, sph.pos, sph.vel, sph.omega, params.radius, fp, stencils)
        fluid = correct(vel, H, state.fluid, fp)
        if scene.motion == "prescribed":
            sph = Spheres(pos=sph.pos + fp.dt * sph.vel, vel=sph.vel, omega=sph.omega)
        return IBState(fluid=fluid, spheres=sph, force=force, torque=torque, stencils=state.stencils)

    return step
