"""The fluid time step: a pure function ``(FluidState, FluidParams) -> FluidState``.

Scheme (incremental pressure projection, Kim & Moin 1985 / van Kan 1986):

1. explicit tendency ``H = -div(u u) + f`` (+ ``nu lap u`` for the explicit viscous scheme),
   second-order Adams–Bashforth in time (forward Euler on the very first step);
2. predictor ``u* = u^n + dt (AB2(H) - grad p^n / rho)`` (explicit), or, for ``"crank-nicolson"``,
   ``(I - nu dt/2 L) du = dt (AB2(H) + nu L u^n - grad p^n / rho)``, ``u* = u^n + du`` (delta form:
   steady boundary values make the increment homogeneous, so the direct solver applies);
3. boundary faces set (wall 0, inflow U0, outflow zero-gradient); the immersed-boundary forcing acts
   on this predicted velocity (:func:`make_fluid_stages` splits the step there, ``fluidbed_jax.ib``);
4. projection: ``L phi = rho div(u*) / dt``, ``u = u* - dt grad(phi) / rho``, ``p = p + phi``.
   Divergence after projection is at round-off because the solver inverts exactly ``div grad``.

Velocity is second order in space and time (measured in ``tests/test_taylor_green.py``); the
pressure of the incremental scheme without rotational correction is first order in time near
boundaries (Guermond, Minev & Shen 2006).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..grid import Grid
from . import operators as ops
from .._fusion import materialised
from .poisson import FastDiagSolver, PressureSolver, velocity_line_matrices

VISCOUS_SCHEMES = ("explicit", "crank-nicolson")


class FluidState(eqx.Module):
    """Arrays only. ``vel`` and ``tendency`` are ``(u, v, w)`` on their faces (``Grid.component_shape``)."""

    vel: tuple
    p: jnp.ndarray  # Pa, cell centres
    tendency: tuple  # previous explicit tendency H^{n-1} for Adams–Bashforth, m/s^2
    time: jnp.ndarray  # s
    step: jnp.ndarray  # int32


class FluidParams(eqx.Module):
    """Differentiable physical parameters (array leaves: changing them never recompiles)."""

    density: jnp.ndarray = eqx.field(converter=jnp.asarray)  # kg/m^3
    viscosity: jnp.ndarray = eqx.field(converter=jnp.asarray)  # dynamic, Pa s
    dt: jnp.ndarray = eqx.field(converter=jnp.asarray)  # s
    body_force: jnp.ndarray = eqx.field(converter=jnp.asarray)  # (3,), acceleration m/s^2 (= -dp/dx / rho)
    inflow_velocity: jnp.ndarray = eqx.field(converter=jnp.asarray)  # m/s, into the domain
    # (3,) box-mean velocity held along the scene's mean-flow axes (fixed superficial velocity), m/s
    mean_velocity: jnp.ndarray = eqx.field(converter=jnp.asarray, default=(0.0, 0.0, 0.0))
    # s: the inflow velocity ramps linearly from 0 to inflow_velocity over this time (0: impulsive start)
    inflow_ramp_time: jnp.ndarray = eqx.field(converter=jnp.asarray, default=0.0)
    # s: the clock reads time_origin + step * dt; nonzero only for a run continued with another run.dt
    # (the driver sets it so that the clock goes on from the checkpoint's time)
    time_origin: jnp.ndarray = eqx.field(converter=jnp.asarray, default=0.0)

    def inflow_at(self, t):
        """Inflow velocity at time ``t`` (the linear start-up ramp, if any)."""
        T = jnp.asarray(self.inflow_ramp_time, jnp.result_type(t))
        ramp = jnp.where(T > 0, jnp.clip(t / jnp.where(T > 0, T, 1.0), 0.0, 1.0), 1.0)
        return self.inflow_velocity * ramp.astype(jnp.result_type(self.inflow_velocity))


def zero_state(grid: Grid, dtype) -> FluidState:
    vel = tuple(jnp.zeros(grid.component_shape(c), dtype) for c in range(3))
    return FluidState(
        vel=vel,
        p=jnp.zeros(grid.shape, dtype),
        tendency=tuple(jnp.zeros_like(u) for u in vel),
        time=jnp.zeros((), dtype),
        step=jnp.zeros((), jnp.int32),
    )


def explicit_tendency(vel, params: FluidParams, grid: Grid, include_viscous: bool):
    """``-div(u u) + f`` (+ ``nu lap u``) for each component, and the padded velocities."""
    padded = tuple(ops.pad_velocity(vel[c], c, grid) for c in range(3))
    nu = params.viscosity / params.density
    conv = ops.convection_all(padded, grid)
    H, lap = [], []
    for c in range(3):
        L = ops.laplacian(padded[c], grid)
        h = -conv[c] + params.body_force[c]
        if include_viscous:
            h = h + nu * L
        H.append(h)
        lap.append(L)
    return tuple(H), tuple(lap)


def project(vel, params: FluidParams, grid: Grid, solver: PressureSolver):
    """Make ``vel`` discretely divergence-free. Returns the new velocity and the pressure increment."""
    div = ops.divergence(vel, grid)
    phi = solver(div * (params.density / params.dt))
    scale = params.dt / params.density
    vel = tuple(vel[c] - scale * ops.gradient(phi, c, grid) for c in range(3))
    return vel, phi


def hold_mean_flow(vel, params: FluidParams, mean_flow_axes=()):
    """For each axis in ``mean_flow_axes`` (periodic), a uniform shift of that component that sets
    its box mean to ``params.mean_velocity``: a fixed superficial velocity, equivalent to a uniform
    body force ``(U_target - <u>) / dt`` adjusted every step."""
    if not mean_flow_axes:
        return vel
    vel = list(vel)
    for a in mean_flow_axes:
        vel[a] = vel[a] + (params.mean_velocity[a].astype(vel[a].dtype) - jnp.mean(vel[a]))
    return tuple(vel)


def make_fluid_stages(grid: Grid, dtype, *, viscous: str = "explicit", poisson: str = "dense", mean_flow_axes=()):
    """The step split in two, so that forcing (the immersed boundary) can act in between.

    Returns ``(predict, correct)``:

    * ``predict(state, params, forcing=None) -> (vel_star, H)``: the predicted velocity (boundary
      faces set) and the explicit tendency to keep for Adams–Bashforth. ``forcing`` (a MAC tuple,
      m/s^2, or ``None``) is added to the right-hand side as it is at this step (not extrapolated,
      not kept in ``H``), inside the Crank–Nicolson solve, so that a steady state satisfies
      ``H + nu L u - grad p / rho + forcing = 0`` whatever ``dt`` (the carried IB force);
    * ``correct(vel_star, H, state, params, hold=True) -> FluidState``: projection, pressure update
      and, with ``hold``, the mean-flow hold :func:`hold_mean_flow` after the projection.
      A forcing that needs the hold to act before it (the carried immersed-boundary scheme, whose
      steady state would otherwise see the hold's shift as a marker slip of ``g dt``) calls
      ``hold_mean_flow`` itself and passes ``hold=False``; the projection of a periodic field keeps
      its mean, so both orders drive the same box-mean velocity.
    """
    if viscous not in VISCOUS_SCHEMES:
        raise ValueError(f"viscous scheme {viscous!r}; allowed: {VISCOUS_SCHEMES}")
    for a in mean_flow_axes:
        if not grid.periodic(a):
            raise ValueError(f"mean-flow control along axis {a} needs a periodic axis")
    solver = PressureSolver(grid, poisson, dtype)
    helmholtz = None
    if viscous == "crank-nicolson":
        helmholtz = tuple(FastDiagSolver.from_matrices(velocity_line_matrices(grid, c), dtype) for c in range(3))

    def predict(state: FluidState, params: FluidParams, forcing=None):
        dt = params.dt
        H, lap = explicit_tendency(state.vel, params, grid, include_viscous=helmholtz is None)
        first = state.step == 0
        a1 = jnp.where(first, 1.0, 1.5).astype(dtype)
        a0 = jnp.where(first, 0.0, -0.5).astype(dtype)
        nu = params.viscosity / params.density
        u_in = params.inflow_at(params.time_origin.astype(dtype) + (state.step + 1).astype(dtype) * dt)
        def explicit_rhs(h1, h0, grad_p, f=None):  # AB2 of the explicit terms minus the old pressure gradient
            r = a1 * h1 + a0 * h0 - grad_p / params.density
            return r if f is None else r + f

        vel = []
        for c in range(3):
            f_c = None if forcing is None else forcing[c]
            rhs = explicit_rhs(H[c], state.tendency[c], ops.gradient(state.p, c, grid), f_c)
            if helmholtz is not None:
                u = state.vel[c] + helmholtz[c].solve(dt * (rhs + nu * lap[c]), 1.0, -0.5 * nu * dt)
                vel.append(ops.apply_velocity_bc(u, c, grid, u_in))
                continue
            # Outflow faces copy the face below; that plane is computed from its own slices and
            # written in place, so that the full predictor is one pass with the pressure gradient
            # fused in (same values; x1.02-1.04 on the float64 paper grid, docs/results/speed.md).
            u = ops.apply_velocity_bc(state.vel[c] + dt * rhs, c, grid, u_in, outflow=False)
            for face, src in ops.outflow_faces(grid, c):
                u0, h1, h0 = (ops.take(x, c, src, src + 1) for x in (state.vel[c], H[c], state.tendency[c]))
                f1 = None if f_c is None else ops.take(f_c, c, src, src + 1)
                plane = u0 + dt * explicit_rhs(h1, h0, ops.gradient_at(state.p, c, grid, src), f1)
                start = [0, 0, 0]
                start[c] = face
                u = jax.lax.dynamic_update_slice(u, plane, tuple(start))
            vel.append(u)
        # computed once into memory (the guard, step >= 0, is always true): fluidbed_jax._fusion
        return materialised(tuple(vel), state.step >= 0), H

    def correct(vel, H, state: FluidState, params: FluidParams, hold: bool = True) -> FluidState:
        vel, phi = project(vel, params, grid, solver)
        if hold:
            vel = hold_mean_flow(vel, params, mean_flow_axes)
        # time = origin + step * dt (not a running sum, which drifts by ~1e-5 over 1e4 float32 steps).
        step_next = state.step + 1
        time = params.time_origin.astype(dtype) + step_next.astype(dtype) * params.dt
        return FluidState(vel=vel, p=state.p + phi, tendency=H, time=time, step=step_next)

    return predict, correct


def make_fluid_step(
    grid: Grid,
    dtype,
    *,
    viscous: str = "explicit",
    poisson: str = "dense",
    mean_flow_axes=(),
):
    """Build the fluid-only step. ``grid``, ``dtype``, ``viscous``, ``poisson``, ``mean_flow_axes`` are static.

    Returns:
        ``step(state, params) -> state``, pure and jit-able.
    """
    predict, correct = make_fluid_stages(grid, dtype, viscous=viscous, poisson=poisson, mean_flow_axes=mean_flow_axes)

    def step(state: FluidState, params: FluidParams) -> FluidState:
        vel, H = predict(state, params)
        return correct(vel, H, state, params)

    return step
