"""Freely moving spheres in the fluid: the fully coupled DNS step.

One step (explicit coupling, the particle update of Uhlmann 2005 with the rigid-body estimate of the
inner fluid):

1. fluid prediction ``u*`` (:func:`fluidbed_jax.fluid.step.make_fluid_stages`);
2. direct forcing at the markers of the spheres at ``x^n`` toward ``v^n + omega^n x r``, giving the IB
   force ``F_IB`` and torque ``T_IB`` (:mod:`fluidbed_jax.ib.forcing`); projection;
3. the hydrodynamic force ``F_h = F_IB + rho_f V_p dv/dt`` and torque ``T_h = T_IB + (rho_f/rho_p) I_p
   domega/dt`` (the inner-fluid terms, with the particle's acceleration of the previous step). The
   forcing of step n accelerates the inner fluid from ``v^{n-1}`` to ``v^n``, so ``F_IB`` holds
   ``-rho_f V_p (v^n - v^{n-1}) / dt``, which the lagged term cancels: unlike the form
   ``(rho_p - rho_f) V_p dv/dt = ...`` of Uhlmann (2005), unstable below ``rho_p/rho_f ~ 1.2``, no
   factor ``1 / (rho_p/rho_f - 1)`` amplifies errors. That is the direct scheme's estimate; with the
   carried scheme (``ib.scheme = "carried"``) the lagged term no longer cancels the inner fluid's
   share of the IB force and light spheres diverge, so there the inner fluid's momentum change over
   the step is integrated on the grid (:mod:`fluidbed_jax.ib.inner`, Kempe & Fröhlich 2012), following
   the sphere: ``u^{n+1}`` over the sphere at ``x^n`` minus ``u^n`` over it at ``x^n - dt v^n``. Measured bounded and accurate down to
   ``rho_p/rho_f = 1.02`` (a settling sphere, benchmarks/stability.py) and against the liquid
   experiments of ten Cate et al. (2002) at 1.16 (``fluidbed validate ten-cate``); the gas beds have ~830;
4. Newton–Euler with collisions over the resolver's substeps (:mod:`fluidbed_jax.particles`), with the
   external force ``F_h - rho_f V_p g`` (the fluid's pressure excludes the hydrostatic part, so buoyancy
   is added here) plus gravity ``m_p g`` and the contact forces.

A sphere whose markers' kernel support reaches an outflow face is flagged ``escaped`` (the run stops
with its id): a sphere lifted through the outflow of a first cpu_bed run received an IB force of
1e5 times its weight within a few steps (a likely cause, not isolated: the outflow's even mirror image
adds the weights of a marker and its image, so the forcing overshoots there), and a sphere at the
outflow is leaving the box anyway.

``BedState.force`` is ``F_h``: the gas–solid force on each sphere *without* the hydrostatic buoyancy
``-rho_f V_p g``. The a-priori DEM comparison adds it back where a closure's convention needs it.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax.numpy as jnp

from .driver import carried_state
from .fluid.step import FluidParams, FluidState, make_fluid_stages
from .grid import Grid
from .ib.forcing import marker_offsets
from .ib.inner import make_inner_integral
from .ib.kernels import KERNELS
from .ib.split import TableMarkers, device_table, from_table
from .ib.step import SCHEMES, IBScene, make_held_ib_stage, to_table, uniform_spacing
from .layout import active
from .particles import ParticleParams, ParticleScene, ParticleState, make_advance
from .particles.state import OVERFLOW_BITS


class BedState(eqx.Module):
    """Fluid + free spheres. ``force``/``torque``: hydrodynamic force (N) / torque (N m) on each sphere in
    the last step; ``accel``/``alpha``: each sphere's linear / angular acceleration over it;
    ``marker_force``: the last step's force per unit mass at each marker (m/s^2), which the carried
    IB scheme adds to the next predictor at the markers' new positions; inside a run's scan on a
    device split, the same on the device table (:class:`fluidbed_jax.ib.split.TableMarkers`)."""

    fluid: FluidState
    particles: ParticleState
    force: jnp.ndarray
    torque: jnp.ndarray
    accel: jnp.ndarray
    alpha: jnp.ndarray
    marker_force: jnp.ndarray


class BedParams(eqx.Module):
    fluid: FluidParams
    particles: ParticleParams


def init_bed_state(fluid: FluidState, particles: ParticleState, ib: IBScene) -> BedState:
    z = jnp.zeros_like(particles.pos)
    mf = jnp.zeros((particles.pos.shape[0] * ib.layout.count, 3), z.dtype)
    return BedState(fluid=fluid, particles=particles, force=z, torque=z, accel=z, alpha=z, marker_force=mf)


INNER_FLUID = {"carried": "co-moving integral", "direct": "lagged rigid-body estimate"}
"""How each ``ib.scheme`` treats a free sphere's inner fluid (recorded in the validation cases' params)."""
assert set(INNER_FLUID) == set(SCHEMES), "every forcing scheme states its inner-fluid treatment"


def inner_momentum_change(inner, vel_new, vel_old, pos, sphere_vel, radius, dt, table=None):
    """``(dm, dl)``: the change over one step of the fluid momentum and angular momentum inside each
    sphere, following it (per unit fluid density).

    The step's forcing held ``vel_new`` rigid about the sphere's position ``pos`` (x^n) and the previous
    step's held ``vel_old`` about x^{n-1} = x^n - dt v^n, so the two integrals are taken there; their
    difference vanishes for a sphere that translates steadily with its flow. (The same integral over
    one fixed volume adds the flux of the smeared interface's momentum through it, a spurious thrust
    along v: 6 % of the drag at d/6, Re 32.) ``inner`` is :func:`fluidbed_jax.ib.inner.make_inner_integral`'s.
    """
    m1, l1 = inner(vel_new, pos, radius, table)
    m0, l0 = inner(vel_old, pos - dt * sphere_vel, radius, table)
    return m1 - m0, l1 - l0


def make_bed_step(grid: Grid, dtype, ib: IBScene, pscene: ParticleScene, *, viscous="explicit", poisson="dense", mean_flow_axes=(),
                  hold_particle_mean=False):
    """``step(state: BedState, params: BedParams) -> BedState``, pure and jit-able.

    ``hold_particle_mean`` (static; a fully periodic box): one uniform force on every sphere, equal
    to minus the spheres' mean external force (gas, gravity) less ``m_p <v> / dt``, so that the
    spheres' mean velocity is zero after every step and the mean gas–solid force balances the
    weight by construction — the freely evolving suspension with the mean slip held (Tenneti et
    al. 2010; Tang, Peters & Kuipers 2016), together with the box-mean gas velocity held by
    ``mean_flow_axes``. Collisions conserve the mean, so it holds through the substeps.
    """
    h = uniform_spacing(grid)
    predict, correct = make_fluid_stages(grid, dtype, viscous=viscous, poisson=poisson, mean_flow_axes=mean_flow_axes)
    advance = make_advance(pscene)
    ib_stage, hold_after = make_held_ib_stage(grid, dtype, ib, mean_flow_axes)
    integrated = ib.scheme == "carried"
    inner = make_inner_integral(grid, pscene.radius_max) if integrated else None
    n = pscene.n
    reach = 0.5 * KERNELS[ib.kernel][1] * h  # kernel support beyond a marker
    outflow_faces = [(a, side) for a in range(3) for side in (0, 1) if grid.bc[a][side] == "outflow"]

    def step(state: BedState, params: BedParams) -> BedState:
        fp, pp = params.fluid, params.particles
        ps = state.particles
        R = jnp.asarray(pp.radius, dtype)
        # fields split over devices: each works on the spheres near its slab, the marker forces on
        # its table (the carry of enter)
        tab = None if active() is None else table(ps.pos)
        vel, H, f_ib, t_ib, mf = ib_stage(lambda f: predict(state.fluid, fp, f), ps.pos, ps.vel, ps.omega, R, fp,
                                          state.marker_force, table=tab)
        fluid = correct(vel, H, state.fluid, fp, hold=hold_after)
        vp = 4.0 / 3.0 * math.pi * R**3
        m_f = fp.density * vp
        i_f = 0.4 * m_f * R * R
        if integrated:  # the inner fluid's momentum change over this step, on the grid, following the
            # sphere: u^{n+1} was forced rigid about x^n and u^n about x^{n-1} = x^n - dt v^n, so the
            # change of the co-moving integral is the difference of the two (over one fixed volume it
            # would add the flux of the smeared interface's momentum, a thrust along v that made a
            # settling sphere fast: docs/results/ib_accuracy.md, ten Cate's settling sphere)
            dm, dl = inner_momentum_change(inner, fluid.vel, state.fluid.vel, ps.pos, ps.vel, R, fp.dt, tab)
            force = f_ib + fp.density * dm / fp.dt
            torque = t_ib + fp.density * dl / fp.dt
        else:
            force = f_ib + m_f * state.accel
            torque = t_ib + i_f * state.alpha
        g = jnp.asarray(pp.gravity, dtype)
        external = force - m_f * g[None, :]
        if hold_particle_mean:
            m_p = jnp.asarray(pp.density, dtype) * vp
            external = (external - jnp.mean(external + m_p * g[None, :], axis=0, keepdims=True)
                        - m_p * jnp.mean(ps.vel, axis=0, keepdims=True) / fp.dt)
        new = advance(ps, pp, external, torque, fp.dt)
        if tab is not None:
            over = jnp.any(tab.count > tab.idx.shape[1])
            new = dataclasses.replace(new, overflow=new.overflow | jnp.where(over, OVERFLOW_BITS["device_spheres"], 0))
        if outflow_faces:
            r_out = ib.layout.marker_radius(R, h) + reach
            near = jnp.zeros((n,), bool)
            for a, side in outflow_faces:
                gap = ps.pos[:, a] if side == 0 else grid.size[a] - ps.pos[:, a]
                near = near | (gap < r_out)
            new = dataclasses.replace(new, escaped=new.escaped | near)
        accel = (new.vel - ps.vel) / fp.dt
        alpha = (new.omega - ps.omega) / fp.dt
        return BedState(fluid=fluid, particles=new, force=force, torque=torque, accel=accel, alpha=alpha, marker_force=mf)

    def table(pos):
        lay = active()
        return device_table(pos, grid, lay.axis, lay.devices, ib.kernel, pscene.radius_max, pscene.device_spheres or n)

    def enter(state: BedState, params: BedParams) -> BedState:
        """The scan's carry: on a device split, the marker forces on the device table (module
        :mod:`fluidbed_jax.ib.split`); otherwise the state itself."""
        if active() is None:
            return state
        pos = state.particles.pos
        off = marker_offsets(ib.layout, jnp.asarray(params.particles.radius, dtype), h, dtype=dtype)
        return dataclasses.replace(state, marker_force=to_table(state.marker_force, grid, ib.kernel, table(pos), pos, off))

    def leave(state: BedState, params: BedParams) -> BedState:
        if not isinstance(state.marker_force, TableMarkers):
            return state
        return dataclasses.replace(state, marker_force=from_table(state.marker_force, n))

    def one(state: BedState, params: BedParams) -> BedState:
        if active() is not None and not isinstance(state.marker_force, TableMarkers):
            return leave(step(enter(state, params), params), params)  # one step on its own
        return step(state, params)

    return carried_state(one, enter, leave)
