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
import functools

import equinox as eqx
import jax.numpy as jnp

from ..fluid.step import FluidParams, FluidState, hold_mean_flow, make_fluid_stages
from ..grid import Grid
from .forcing import direct_forcing, marker_kinematics, marker_offsets, sphere_force_torque
from .markers import MarkerLayout
from ..layout import active
from .split import TableMarkers, owning_devices, regather, sphere_sums, table_rows
from .transfer import TRANSFERS, make_stencils, resolve_transfer, split_stencils, spread_all

MOTIONS = ("fixed", "prescribed")
# "carried": the last step's marker forces enter the predictor, and ``iterations`` passes of direct
# forcing correct the rest of the slip (dt-free steady state); "direct": ``iterations`` passes of
# Uhlmann's direct forcing with no memory (slip at a steady state proportional to dt)
SCHEMES = ("carried", "direct")


@dataclasses.dataclass(frozen=True)
class IBScene:
    """What the IB part of a step contains (static, hashable)."""

    n_spheres: int
    layout: MarkerLayout
    kernel: str = "roma3"
    iterations: int = 1
    motion: str = "fixed"
    transfer: str = "xla"
    scheme: str = "direct"

    def __post_init__(self):
        if self.scheme not in SCHEMES:
            raise ValueError(f"IB scheme {self.scheme!r}; allowed: {', '.join(SCHEMES)}")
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
    during the last step; ``marker_force``: ``(N * N_L, 3)`` the last step's force per unit mass at
    each marker (m/s^2; the carried scheme's memory, attached to the marker, so it moves with its
    sphere); ``stencils``: precomputed for fixed scenes, else ``None``."""

    fluid: FluidState
    spheres: Spheres
    force: jnp.ndarray
    torque: jnp.ndarray
    marker_force: jnp.ndarray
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
    mf = jnp.zeros((scene.n_spheres * scene.layout.count, 3), dtype)
    return IBState(fluid=fluid, spheres=spheres, force=zeros, torque=zeros, marker_force=mf, stencils=stencils)


def make_ib_stage(grid: Grid, dtype, scene: IBScene, hold=None):
    """The fluid prediction and the immersed-boundary forcing, shared by every sphere motion.

    Returns ``stage(predict, pos, vel_p, omega, radius, fluid_params, marker_force, stencils=None,
    table=None) -> (vel, H, F_IB, T_IB, marker_force)``. ``predict(forcing) -> (vel, H)`` is the fluid prediction
    (:func:`fluidbed_jax.fluid.step.make_fluid_stages`) with an extra right-hand side ``forcing``
    (a MAC tuple or ``None``). The markers of spheres at ``pos`` (N, 3) are forced toward the rigid
    velocity ``vel_p + omega x r``; ``F_IB``, ``T_IB`` (N, 3) are the force (N) and torque (N m) of
    the gas on each sphere from the forcing, and ``marker_force`` the markers' force per unit mass
    (m/s^2) of this step.

    * ``scene.scheme == "direct"``: the prediction without forcing, then ``scene.iterations``
      passes of direct forcing; the input ``marker_force`` is not read.
    * ``"carried"``: the input ``marker_force`` (the last step's) is spread at the markers' present
      positions and enters the prediction's right-hand side (inside the Crank–Nicolson solve where
      there is one), then ``hold`` (the mean-flow hold, if given) acts, then ``scene.iterations``
      passes of direct forcing remove the remaining slip; the new marker force is the carried one
      plus the passes' correction. At a steady state the correction vanishes, so the velocity the
      step ends with meets the markers' velocity exactly, whatever ``dt``: the steady force does
      not depend on the time step.

    ``stencils``: precomputed (fixed spheres), or ``None`` to build them from the markers;
    ``table``: with the fields split over devices, the spheres each device works on
    (:func:`fluidbed_jax.ib.split.device_table`), or ``None`` (every device every sphere). With a
    table, ``marker_force`` is given and returned on the device tables
    (:class:`fluidbed_jax.ib.split.TableMarkers`: the last step's, and this step's on ``table``).
    """
    h = uniform_spacing(grid)
    carried = scene.scheme == "carried"

    def stage(predict, pos, vel_p, omega, radius, fp: FluidParams, marker_force, stencils=None, table=None):
        off = marker_offsets(scene.layout, radius, h, dtype=dtype)
        dvl = scene.layout.marker_volume(radius, h)
        if table is not None:
            return split_stage(predict, pos, vel_p, omega, off, dvl, fp, marker_force, table)
        X, V = marker_kinematics(pos, vel_p, omega, off)
        if stencils is None:
            stencils = make_stencils(X, grid, scene.kernel, resolve_transfer(scene.transfer))
        vel, H, incr = forced(predict, stencils, V, marker_force, dvl, fp)
        force, torque = sphere_force_torque(incr, off, scene.n_spheres, dvl, fp.density, fp.dt)
        return vel, H, force, torque, incr / fp.dt

    def forced(predict, stencils, V, marker_force, dvl, fp: FluidParams):
        """The prediction with the carried marker forces, the hold, and the forcing passes: the
        forced velocity, ``H``, and the markers' summed increments ``dt F_l``."""
        forcing = spread_all(marker_force * (dvl / h**3), stencils, grid) if carried else None
        vel, H = predict(forcing)
        if hold is not None:
            vel = hold(vel, fp)
        vel, incr = direct_forcing(vel, stencils, V, scene.iterations, dvl / h**3, grid)
        if carried:
            incr = incr + fp.dt * marker_force
        return vel, H, incr

    def split_stage(predict, pos, vel_p, omega, off, dvl, fp: FluidParams, marker_force: TableMarkers, table):
        """The stage on the device table (:mod:`fluidbed_jax.ib.split`): every marker array in the
        table layout, each device on the markers it owns."""
        P, cap = table.idx.shape
        V, stencils, owned = table_markers(grid, scene.kernel, table, pos, vel_p, omega, off)
        mf = None
        if carried:
            lay = active()
            ring = owning_devices(grid, lay.axis, lay.devices, scene.kernel)
            mf = jnp.where(owned, regather(marker_force, table, scene.n_spheres, ring).reshape(V.shape), 0)
        vel, H, incr = forced(predict, stencils, V, mf, dvl, fp)
        # each slot's sums on its device, then added over the devices per sphere
        force, torque = sphere_force_torque(incr, off, P * cap, dvl, fp.density, fp.dt)
        sums = sphere_sums(jnp.concatenate([force, torque], -1).reshape(P, cap, 6), table.idx, table.valid, scene.n_spheres)
        return vel, H, sums[:, :3], sums[:, 3:], TableMarkers(values=incr.reshape(P, cap, -1, 3) / fp.dt, idx=table.idx,
                                                              valid=table.valid)

    return stage


def table_markers(grid: Grid, kernel: str, table, pos, vel_p, omega, off):
    """The markers of each device's spheres in the table layout (:mod:`fluidbed_jax.ib.split`):
    their rigid-body velocities ``(P, capacity L, 3)``, the three :class:`SplitStencil` s, and which
    marker components each device owns ``(P, capacity L, 3)``."""
    P, cap = table.idx.shape
    L = off.shape[-2]
    p, v, w = table_rows(table, pos, vel_p, omega)  # (P, capacity, 3)
    X = (p[:, :, None, :] + off).reshape(P, cap * L, 3)
    V = (v[:, :, None, :] + jnp.cross(w[:, :, None, :], jnp.broadcast_to(off, (P, cap, L, 3)))).reshape(P, cap * L, 3)
    stencils = split_stencils(X, jnp.repeat(table.valid, L, axis=1), grid, kernel)
    return V, stencils, jnp.stack([st.owned for st in stencils], axis=-1)


def to_table(marker_force, grid: Grid, kernel: str, table, pos, off) -> TableMarkers:
    """Per-marker values ``(N L, 3)`` laid out on ``table`` for spheres at ``pos``, each marker
    component on its owner's row."""
    P, cap = table.idx.shape
    L = off.shape[-2]
    z = jnp.zeros_like(pos)
    _, _, owned = table_markers(grid, kernel, table, pos, z, z, off)
    (rows,) = table_rows(table, marker_force.reshape(pos.shape[0], L, 3))
    return TableMarkers(values=jnp.where(owned.reshape(P, cap, L, 3), rows, 0), idx=table.idx, valid=table.valid)


def make_held_ib_stage(grid: Grid, dtype, scene: IBScene, mean_flow_axes=()):
    """The IB stage and where the mean-flow hold goes: ``(stage, hold_after_projection)``.

    The direct scheme keeps the hold after the projection; the carried scheme applies it inside the
    stage, after the carried force and before the correcting passes, so that the hold's uniform
    shift is not left at the markers as a slip.
    """
    if scene.scheme == "carried" and mean_flow_axes:
        hold = functools.partial(hold_mean_flow, mean_flow_axes=tuple(mean_flow_axes))
        return make_ib_stage(grid, dtype, scene, hold=hold), False
    return make_ib_stage(grid, dtype, scene), True


def make_ib_step(grid: Grid, dtype, scene: IBScene, *, viscous="explicit", poisson="dense", mean_flow_axes=()):
    """``step(state: IBState, params: IBParams) -> IBState``, pure and jit-able."""
    predict, correct = make_fluid_stages(grid, dtype, viscous=viscous, poisson=poisson, mean_flow_axes=mean_flow_axes)
    ib_stage, hold_after = make_held_ib_stage(grid, dtype, scene, mean_flow_axes)

    def step(state: IBState, params: IBParams) -> IBState:
        fp = params.fluid
        sph = state.spheres
        stencils = state.stencils if scene.motion == "fixed" else None
        vel, H, force, torque, mf = ib_stage(lambda f: predict(state.fluid, fp, f), sph.pos, sph.vel, sph.omega,
                                             params.radius, fp, state.marker_force, stencils)
        fluid = correct(vel, H, state.fluid, fp, hold=hold_after)
        if scene.motion == "prescribed":
            sph = Spheres(pos=sph.pos + fp.dt * sph.vel, vel=sph.vel, omega=sph.omega)
        return IBState(fluid=fluid, spheres=sph, force=force, torque=torque, marker_force=mf, stencils=state.stencils)

    return step
