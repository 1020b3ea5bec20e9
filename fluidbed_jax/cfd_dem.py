"""Unresolved CFD-DEM: the volume-averaged gas on a coarse grid, the particles of the DNS.

The gas phase is Kuipers' model A (the pressure gradient shared by both phases; Kuipers et al.
1992, Deen et al. 2007) on a coarse uniform staggered grid (cells of about 3 d), with the porosity
``eps`` in continuity and momentum:

    d(eps)/dt + div(eps u) = 0
    d(eps rho u)/dt + div(eps rho u u) = -eps grad p - S + mu div(eps grad u)

``u`` is the interstitial gas velocity (on the faces, like the DNS), ``p`` the pressure less its
hydrostatic part (as in the DNS), ``S`` the drag the particles take from the gas per unit volume.
The viscous term keeps only the ``mu div(eps grad u)`` part of ``div(eps tau)`` (the others are
small for a gas on cells of several diameters); it is in flux form, like the convection (central),
so that both conserve momentum.

Each particle feels (DEM, no torque from the gas)

    F_i = K_i (u(x_i) - v_i) - V_p grad p(x_i) - rho_f V_p g,     K_i = 3 pi mu d eps_i F_A(eps_i, Re_i) s,

the closure's drag (convention A, :mod:`fluidbed_jax.closures.drag`, scaled by ``drag_scale = s``), the
pressure force and the hydrostatic buoyancy the dynamic pressure leaves out; gravity and collisions
are the DNS's resolver (:mod:`fluidbed_jax.particles`). ``Re_i = rho d eps_i |u - v_i| / mu``.

Mapping (``CFDDEMScene.mapping``): trilinear (default), PCM or Gaussian with a smoothing length.
Gas velocity and pressure gradient are interpolated to the particle from the face lattice of each
component, the porosity from the cell centres (:func:`fluidbed_jax.closures.coarse_grain.interpolate`,
the a-priori analysis's interpolation); the particles' solid volume and drag are deposited with the
transposed weights
(:func:`~fluidbed_jax.closures.coarse_grain.deposit`), onto the cells (porosity for continuity) and
onto each face lattice (porosity and drag for momentum). With the same weights both ways, the drag
the gas loses is the drag the particles gain to round-off, and the pressure forces on gas
(``eps_f``) and particles (``1 - eps_f``) add up to ``grad p`` over the whole box, which sums to
zero in a periodic box: total momentum is conserved (see below for the one-step lag).

Step ``n -> n + 1`` (explicit coupling, first order in time, as the DNS's particle update):

1. the particle forces from the gas at step ``n`` and the particles at ``x^n``;
2. the particles advance (Newton's law with collisions) to ``x^{n+1}``; their solid volume gives
   ``eps^{n+1}`` on cells and faces;
3. gas predictor ``eps^{n+1} rho u* = eps^n rho u^n + dt (-div(eps rho u u) + mu div(eps grad u) - S)``
   with the drag of step 1 (explicit: the drag relaxation rate ``beta / (eps rho)`` times ``dt``
   must stay well below 1; ``check_time_step``), boundary faces set (walls 0, inflow the superficial
   ``U0`` over the face porosity, outflow zero gradient);
4. projection (non-incremental): ``div(eps^{n+1} grad p) = (rho/dt) (div(eps^{n+1} u*) +
   (eps^{n+1} - eps^n)/dt)``, ``u^{n+1} = u* - (dt/rho) grad p``, so that the volume-averaged continuity
   holds to the solver's round-off. The variable-coefficient operator is assembled densely and
   solved directly (the coarse grids have tens to a few thousand cells).

The particles receive ``-V_p grad p^{n+1}`` in the next step (step 1), at ``x^{n+1}``, where the gas
took ``-eps^{n+1} grad p^{n+1}``; total momentum, counting that pending impulse, is conserved to
round-off in a periodic box without gravity (tested).
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .calibration import correction
from .closures import coarse_grain as cg
from .closures.drag import get_closure
from .fluid import operators as ops
from .fluid.step import FluidParams
from .grid import INFLOW, OUTFLOW, Grid
from .particles import ParticleParams, ParticleScene, ParticleState, make_advance
from .tables import MAX_DENSE_CELLS as MAX_DENSE_CELLS  # the dense pressure operator has n_cells^2 entries

POROSITY_FLOOR = 0.2  # eps is clipped below this (a deposit that overfills a node)


@dataclasses.dataclass(frozen=True)
class CFDDEMScene:
    """Static choices: the coarse gas grid, the particle scene, the closure and the precision;
    ``fixed``: the particles never move (a fixed bed); ``two_way = False``: the gas is held as it is
    (one-way coupling: the particles feel the gas, the gas does not feel them); ``mapping``:
    ``"trilinear"``, ``"pcm"`` or ``"gaussian"`` (standard deviation ``smoothing_length``, m) for the
    particle-gas mapping both ways (:func:`fluidbed_jax.closures.coarse_grain.deposit`)."""

    grid: Grid
    particles: ParticleScene
    closure: str = "beetstra"
    precision: str = "float32"
    fixed: bool = False
    two_way: bool = True
    mapping: str = "trilinear"
    smoothing_length: float = 0.0

    def __post_init__(self):
        get_closure(self.closure)
        if self.mapping not in cg.MAPPINGS:
            raise ValueError(f"mapping {self.mapping!r}; allowed: {', '.join(cg.MAPPINGS)}")
        if self.mapping == "gaussian" and not self.smoothing_length > 0:
            raise ValueError("mapping 'gaussian' needs a smoothing_length > 0 (m)")
        if self.grid.n_cells > MAX_DENSE_CELLS:
            raise ValueError(f"CFD-DEM gas grid {self.grid.shape}: {self.grid.n_cells} cells; the dense pressure solve "
                             f"allows at most {MAX_DENSE_CELLS} (coarsen the gas cells)")

    @property
    def dtype(self):
        return jnp.float64 if self.precision == "float64" else jnp.float32

    @property
    def map_kw(self) -> dict:
        return {"method": self.mapping, "width": self.smoothing_length if self.mapping == "gaussian" else None}


class GasState(eqx.Module):
    """``vel``: interstitial gas velocity ``(u, v, w)`` on the faces (m/s); ``p``: dynamic pressure (Pa)
    and ``eps``: porosity, both on the cells."""

    vel: tuple
    p: jnp.ndarray
    eps: jnp.ndarray
    time: jnp.ndarray
    step: jnp.ndarray


class CFDDEMState(eqx.Module):
    """Gas + particles. ``force``: the gas force on each particle in the last step (drag plus
    pressure, without the hydrostatic buoyancy, N; the DNS's ``BedState.force`` convention);
    ``drag``: its drag part (N); ``torque``: zero (DEM: no torque from the gas), kept for the run
    file's particle layout."""

    gas: GasState
    particles: ParticleState
    force: jnp.ndarray
    drag: jnp.ndarray
    torque: jnp.ndarray


class CFDDEMParams(eqx.Module):
    """Differentiable parameters: the gas's (``FluidParams``: density, viscosity, dt, inflow), the
    particles', the factor on the closure's drag, and the coefficients ``(a0, a1, a2)`` of the
    correction ``exp(a0 + a1 (1 - eps) + a2 T*)`` (:mod:`fluidbed_jax.calibration`)."""

    fluid: FluidParams
    particles: ParticleParams
    drag_scale: jnp.ndarray = eqx.field(converter=jnp.asarray, default=1.0)
    correction: jnp.ndarray = eqx.field(converter=jnp.asarray, default=(0.0, 0.0, 0.0))


def _node_volumes(grid: Grid, lattice):
    """Volume each node of a lattice stands for: a cell; half a cell at a bounded axis's end faces."""
    if lattice == "cells":
        return jnp.full(grid.shape, grid.cell_volume)
    shape = grid.component_shape(lattice)
    v = np.full(shape, grid.cell_volume)
    if not grid.periodic(lattice):
        idx = [slice(None)] * 3
        for end in (0, shape[lattice] - 1):
            idx[lattice] = end
            v[tuple(idx)] *= 0.5
    return jnp.asarray(v)


def porosities(pos, radius, grid: Grid, dtype, map_kw=None):
    """Porosity on the cells and on the three face lattices from deposits of the particles' volume
    (trilinear unless ``map_kw`` names another mapping), clipped below at :data:`POROSITY_FLOOR`."""
    map_kw = map_kw or {}
    n = pos.shape[0]
    vp = jnp.full((n,), 4.0 / 3.0 * math.pi, dtype) * jnp.asarray(radius, dtype) ** 3
    out = []
    for lattice in ("cells", 0, 1, 2):
        solid = cg.deposit(vp, grid, pos, lattice=lattice, **map_kw) / _node_volumes(grid, lattice).astype(dtype)
        out.append(jnp.clip(1.0 - solid, POROSITY_FLOOR, 1.0))
    return out[0], tuple(out[1:])


def _pad_scalar_even(x, grid: Grid):
    """One ghost layer holding the edge value (periodic axes wrap)."""
    return ops._pad(x, [(1.0, 1.0)] * 3, grid)


def viscous_term(vel, eps_f, grid: Grid):
    """``div(eps grad u_c)`` per component in flux form, the porosity at the half-points the average of
    its two face-lattice neighbours. Returns arrays of ``component_shape(c)`` (1/s^... times m/s / m^2)."""
    h = grid.spacing
    out = []
    for c in range(3):
        P = ops.pad_velocity(vel[c], c, grid)
        E = _pad_scalar_even(eps_f[c], grid)
        centre = ops._interior(P)
        e_c = ops._interior(E)
        total = 0.0
        for a in range(3):
            n = P.shape[a]
            up = ops._inner(P, a, 2, n) - centre
            down = centre - ops._inner(P, a, 0, n - 2)
            e_up = 0.5 * (ops._inner(E, a, 2, n) + e_c)
            e_down = 0.5 * (ops._inner(E, a, 0, n - 2) + e_c)
            total = total + (e_up * up - e_down * down) / (h[a] * h[a])
        out.append(total)
    return tuple(out)


def convection_term(vel, eps_f, grid: Grid):
    """``div(eps u u_c)`` per component in divergence form (central): the superficial velocity
    ``q = eps u`` advects ``u_c``. Periodic sums telescope, so it conserves momentum."""
    q = tuple(eps_f[c] * vel[c] for c in range(3))
    Pq = tuple(ops.pad_velocity(q[c], c, grid) for c in range(3))
    Pu = tuple(ops.pad_velocity(vel[c], c, grid) for c in range(3))
    h = grid.spacing
    out = []
    for c in range(3):
        n = Pu[c].shape[c]
        mq = 0.5 * (ops._inner(Pq[c], c, 1, n) + ops._inner(Pq[c], c, 0, n - 1))
        mu_ = 0.5 * (ops._inner(Pu[c], c, 1, n) + ops._inner(Pu[c], c, 0, n - 1))
        flux = mq * mu_
        nf = flux.shape[c]
        out.append((ops.take(flux, c, 1, nf) - ops.take(flux, c, 0, nf - 1)) / h[c])
    for a, c in ((0, 1), (0, 2), (1, 2)):
        # c-momentum through a-faces: q_a at the edges times u_c at the edges; and a-momentum through c-faces
        qa_uc = ops.edge_product(Pq[a], Pu[c], a, c, grid)
        qc_ua = ops.edge_product(Pu[a], Pq[c], a, c, grid)
        na, nc = grid.shape[a], grid.shape[c]
        Ec = ops.take(qa_uc, c, 0, grid.n_faces(c))
        out[c] = out[c] + (ops.take(Ec, a, 1, na + 1) - ops.take(Ec, a, 0, na)) / h[a]
        Ea = ops.take(qc_ua, a, 0, grid.n_faces(a))
        out[a] = out[a] + (ops.take(Ea, c, 1, nc + 1) - ops.take(Ea, c, 0, nc)) / h[c]
    return tuple(out)


def weighted_divergence(vel, eps_f, grid: Grid):
    return ops.divergence(tuple(eps_f[c] * vel[c] for c in range(3)), grid)


def _has_dirichlet(grid: Grid) -> bool:
    return any(k == OUTFLOW for f in grid.bc for k in f)


def pressure_operator_matrix(eps_f, grid: Grid, dtype):
    """Dense matrix of ``p -> div(eps_f grad p)`` (the DNS's pressure ghost rules: Neumann at walls and
    inflow, ``p = 0`` on outflow faces). Without an outflow face the constant is added to every
    entry (a rank-one term that fixes the mean of ``p`` at zero for a zero-mean right-hand side)."""
    n = grid.n_cells
    basis = jnp.eye(n, dtype=dtype).reshape((n,) + grid.shape)

    def apply(e):
        return weighted_divergence(tuple(ops.gradient(e, c, grid) for c in range(3)), eps_f, grid).ravel()

    A = jax.vmap(apply)(basis).T
    if not _has_dirichlet(grid):
        A = A + jnp.full((n, n), 1.0 / (n * min(grid.spacing) ** 2), dtype)
    return A


def set_gas_boundary(u, c: int, grid: Grid, inflow_superficial, eps_face):
    """Boundary faces of component ``c``: walls 0, inflow the superficial velocity over the face's
    porosity (interstitial), outflow a copy of the first interior face."""
    inflow = 0.0
    if not grid.periodic(c) and INFLOW in grid.bc[c]:
        idx = 0 if grid.bc[c][0] == INFLOW else u.shape[c] - 1  # one inflow face per axis (an outflow is needed)
        inflow = inflow_superficial / ops.take(eps_face, c, idx, idx + 1)
    return ops.apply_velocity_bc(u, c, grid, inflow)


def particle_gas_force(gas: GasState, ps: ParticleState, params: CFDDEMParams, scene: CFDDEMScene):
    """``(drag, pressure force)`` on every particle from the gas state, each ``(N, 3)`` N."""
    grid, dtype = scene.grid, scene.dtype
    fp, pp = params.fluid, params.particles
    pos = ps.pos
    R = jnp.asarray(pp.radius, dtype)
    d = 2.0 * R
    vp = 4.0 / 3.0 * math.pi * R**3
    kw = scene.map_kw
    u = jnp.stack([cg.interpolate(gas.vel[c], grid, pos, lattice=c, **kw) for c in range(3)], axis=-1)
    gradp = jnp.stack([cg.interpolate(ops.gradient(gas.p, c, grid), grid, pos, lattice=c, **kw) for c in range(3)], axis=-1)
    eps = cg.interpolate(gas.eps, grid, pos, **kw)
    slip = u - ps.vel
    speed = jnp.sqrt(jnp.sum(slip * slip, axis=-1))
    re = fp.density * d * eps * speed / fp.viscosity
    K = 3.0 * math.pi * fp.viscosity * d * eps * get_closure(scene.closure)(eps, re) * params.drag_scale
    # in the scene's precision: a default (0, 0, 0) built under x64 must not promote a float32 step
    coef = jnp.asarray(params.correction).astype(dtype)
    K = K * correction(coef, eps, local_temperature(ps.pos, ps.vel, grid, fp.inflow_velocity).astype(dtype))
    return K[:, None] * slip, -vp * gradp


def local_temperature(pos, vel, grid: Grid, u0):
    """``T* = theta / U0^2`` of each particle: ``theta`` its squared velocity fluctuation about the mean
    velocity of the particles of its cell, per component (the a-priori analysis's
    ``velocity_fluctuation_sq``); 0 without an inflow velocity."""
    idx = [jnp.clip(jnp.floor(pos[:, a] / grid.spacing[a]).astype(jnp.int32), 0, grid.shape[a] - 1) for a in range(3)]
    flat = (idx[0] * grid.shape[1] + idx[1]) * grid.shape[2] + idx[2]
    n = math.prod(grid.shape)
    count = jax.ops.segment_sum(jnp.ones_like(pos[:, 0]), flat, num_segments=n)
    mean = jax.ops.segment_sum(vel, flat, num_segments=n) / jnp.maximum(count, 1.0)[:, None]
    theta = jnp.sum((vel - mean[flat]) ** 2, axis=-1) / 3.0
    u2 = jnp.asarray(u0) ** 2
    return jnp.where(u2 > 0, theta / jnp.where(u2 > 0, u2, 1.0), 0.0)


def init_gas(pos, radius, scene: CFDDEMScene) -> GasState:
    dtype = scene.dtype
    eps_c, _ = porosities(jnp.asarray(pos, dtype), radius, scene.grid, dtype, scene.map_kw)
    vel = tuple(jnp.zeros(scene.grid.component_shape(c), dtype) for c in range(3))
    return GasState(vel=vel, p=jnp.zeros(scene.grid.shape, dtype), eps=eps_c, time=jnp.zeros((), dtype),
                    step=jnp.zeros((), jnp.int32))


def init_state(particles: ParticleState, scene: CFDDEMScene, radius) -> CFDDEMState:
    z = jnp.zeros_like(particles.pos)
    return CFDDEMState(gas=init_gas(particles.pos, radius, scene), particles=particles, force=z, drag=z, torque=z)


def make_cfd_dem_step(scene: CFDDEMScene):
    """``step(state: CFDDEMState, params: CFDDEMParams) -> CFDDEMState``, pure and jit-able."""
    grid, dtype = scene.grid, scene.dtype
    advance = make_advance(scene.particles)
    vol = tuple(_node_volumes(grid, c).astype(dtype) for c in range(3))

    def step(state: CFDDEMState, params: CFDDEMParams) -> CFDDEMState:
        fp, pp = params.fluid, params.particles
        gas, ps = state.gas, state.particles
        rho, mu, dt = fp.density, fp.viscosity, fp.dt
        R = jnp.asarray(pp.radius, dtype)
        vp = 4.0 / 3.0 * math.pi * R**3
        g = jnp.asarray(pp.gravity, dtype)
        # 1. forces on the particles from the gas at step n, at x^n
        drag, fpress = particle_gas_force(gas, ps, params, scene)
        force = drag + fpress
        # 2. particles to x^{n+1} (gravity inside the resolver; buoyancy of the hydrostatic part here)
        new_ps = ps if scene.fixed else advance(ps, pp, force - rho * vp * g[None, :], jnp.zeros_like(force), dt)
        # the clock as the DNS's: origin + step * dt (a float32 running sum drifts by 1.2e-3 over 3e5 steps)
        t1 = fp.time_origin.astype(dtype) + (gas.step + 1).astype(dtype) * dt
        eps_c1, eps_f1 = porosities(new_ps.pos, R, grid, dtype, scene.map_kw)
        if not scene.two_way:  # the gas velocity and pressure held; the porosity follows the particles
            held = GasState(vel=gas.vel, p=gas.p, eps=eps_c1, time=t1, step=gas.step + 1)
            return CFDDEMState(gas=held, particles=new_ps, force=force, drag=drag, torque=state.torque)
        _, eps_f0 = porosities(ps.pos, R, grid, dtype, scene.map_kw)
        # 3. predictor: momentum density eps rho u, with the drag sink deposited on each face lattice
        conv = convection_term(gas.vel, eps_f0, grid)
        visc = viscous_term(gas.vel, eps_f0, grid)
        u_in = fp.inflow_at(t1)
        star = []
        for c in range(3):
            sink = cg.deposit(drag[:, c], grid, ps.pos, lattice=c, **scene.map_kw) / vol[c]
            m = eps_f0[c] * rho * gas.vel[c] + dt * (-rho * conv[c] + mu * visc[c] - sink)  # the gas loses the drag
            u = m / (eps_f1[c] * rho)
            star.append(set_gas_boundary(u, c, grid, u_in, eps_f1[c]))
        # 4. projection with the new porosity
        rhs = (rho / dt) * (weighted_divergence(star, eps_f1, grid) + (eps_c1 - gas.eps) / dt)
        A = pressure_operator_matrix(eps_f1, grid, dtype)
        p = jnp.linalg.solve(A, rhs.ravel()).reshape(grid.shape)
        vel = tuple(star[c] - (dt / rho) * ops.gradient(p, c, grid) for c in range(3))
        new_gas = GasState(vel=vel, p=p, eps=eps_c1, time=t1, step=gas.step + 1)
        return CFDDEMState(gas=new_gas, particles=new_ps, force=force, drag=drag, torque=state.torque)

    return step


def gas_momentum(state: CFDDEMState, scene: CFDDEMScene, params: CFDDEMParams):
    """Total gas momentum ``sum_f V_f eps_f rho u_f`` per component (kg m/s)."""
    grid, dtype = scene.grid, scene.dtype
    _, eps_f = porosities(state.particles.pos, params.particles.radius, grid, dtype, scene.map_kw)
    return jnp.stack([jnp.sum(_node_volumes(grid, c).astype(dtype) * eps_f[c] * params.fluid.density * state.gas.vel[c])
                      for c in range(3)])


def continuity_residual(old: CFDDEMState, new: CFDDEMState, scene: CFDDEMScene, params: CFDDEMParams):
    """``div(eps^{n+1} u^{n+1}) + (eps^{n+1} - eps^n)/dt`` on the cells (1/s)."""
    _, eps_f = porosities(new.particles.pos, params.particles.radius, scene.grid, scene.dtype, scene.map_kw)
    return weighted_divergence(new.gas.vel, eps_f, scene.grid) + (new.gas.eps - old.gas.eps) / params.fluid.dt
