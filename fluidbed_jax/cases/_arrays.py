"""Shared driver of the fixed-sphere validation cases: a periodic box at a fixed superficial velocity.

The box-mean velocity is held at ``U`` along x (:func:`fluidbed_jax.fluid.step.make_fluid_stages`),
the spheres are fixed, and the run goes in chunks until the mean force on the spheres changes by less
than ``tol`` (relative) over a chunk — the steady state. The force on each sphere is the IB force
(total force, convention B: drag plus the mean-pressure-gradient part).
"""

from __future__ import annotations

import functools
import math
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..driver import final, rollout
from ..fluid.step import FluidParams, zero_state
from ..grid import INFLOW, OUTFLOW, PERIODIC, Grid
from ..ib import IBParams, IBScene, MarkerLayout, Spheres, auto_marker_count, init_ib_state, make_ib_step


@functools.lru_cache(maxsize=16)
def _chunk(grid, dtype_name, scene, viscous, n, axes=(0,)):
    dtype = jnp.dtype(dtype_name)
    poisson = "fft" if all(grid.periodic(a) for a in range(3)) else "dense"
    step = make_ib_step(grid, dtype, scene, viscous=viscous, poisson=poisson, mean_flow_axes=axes)
    run = rollout(step, n, lambda s: jnp.mean(s.force[:, 0]))

    def chunk(state, params):
        return run(state, params)

    return jax.jit(chunk)


def layout_for(radius, h, retraction, markers=0):
    n = markers if markers > 0 else auto_marker_count(radius, h, retraction)
    return MarkerLayout(count=n, retraction=retraction)


def steady_periodic(
    positions,
    radius,
    box,
    cells,
    *,
    density,
    viscosity,
    velocity,
    kernel="roma3",
    retraction=0.0,
    iterations=1,
    scheme="direct",
    markers=0,
    viscous="explicit",
    dtype="float64",
    cfl=0.3,
    u_dt_over_h=None,
    viscous_number=0.2,
    tol=1e-5,
    max_steps=200_000,
    chunk=None,
    body_force=None,
    inflow=False,
):
    """Run fixed spheres in a periodic box to steady state.

    The flow is driven by holding the box-mean x-velocity at ``velocity`` or, with ``body_force``
    (m/s^2 along x), by that uniform body force (no hold: the setting of a bed, where nothing
    changes the velocity after the forcing); ``velocity`` then only starts the flow and sets dt,
    and the result's ``velocity`` is the box-mean x-velocity reached. With ``inflow`` the box is
    open along x instead: a uniform inflow of ``velocity`` through the face x = 0, an outflow face at
    x = box[0], periodic in y and z, and no hold (an isolated sphere without its upstream image).

    Returns a dict with the mean x-force per sphere of the last chunk (N), the step count, ``dt``,
    the wall time to steady state (compile excluded) and the compile time.
    """
    if inflow and body_force:
        raise ValueError("inflow and body_force exclude each other: the inflow sets the flow rate")
    x_bc = (INFLOW, OUTFLOW) if inflow else (PERIODIC, PERIODIC)
    grid = Grid(tuple(cells), tuple(box), (x_bc, (PERIODIC, PERIODIC), (PERIODIC, PERIODIC)))
    h = grid.spacing[0]
    dt_dtype = jnp.dtype(dtype)
    scene = IBScene(n_spheres=len(positions), layout=layout_for(radius, h, retraction, markers), kernel=kernel,
                    iterations=iterations, scheme=scheme)
    nu = viscosity / density
    dt = _time_step(h, velocity, nu, cfl, u_dt_over_h, viscous, viscous_number)
    state = _start(grid, scene, positions, radius, velocity, dt_dtype)
    fp = FluidParams(
        density=jnp.asarray(density, dt_dtype),
        viscosity=jnp.asarray(viscosity, dt_dtype),
        dt=jnp.asarray(dt, dt_dtype),
        body_force=jnp.asarray([body_force or 0.0, 0.0, 0.0], dt_dtype),
        inflow_velocity=jnp.asarray(velocity if inflow else 0.0, dt_dtype),
        mean_velocity=jnp.asarray([velocity, 0.0, 0.0], dt_dtype),
    )
    params = IBParams(fluid=fp, radius=jnp.asarray(radius, dt_dtype))
    chunk = _default_chunk(box, velocity, nu, dt, inflow) if chunk is None else chunk
    fn = _chunk(grid, dt_dtype.name, scene, viscous, chunk, () if (body_force or inflow) else (0,))
    t0 = time.perf_counter()
    compiled = fn.lower(state, params).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, steps, history = _to_steady(compiled, state, params, chunk, tol, max_steps)
    wall = time.perf_counter() - t0
    return {
        "force": np.asarray(state.force[:, 0]),
        "force_mean": float(np.mean(np.asarray(state.force[:, 0]))),
        "velocity": float(jnp.mean(state.fluid.vel[0])),
        "steps": steps,
        "dt": dt,
        "wall_s": wall,
        "compile_s": t_compile,
        "converged": steps < max_steps,
        "time_step": {"u_dt_over_h": float(dt * abs(velocity) / h), "cfl": float(3.0 * dt * abs(velocity) / h),
                      # the run-time CFL number of the steady flow (numerics.max_cfl's measure)
                      "cfl_steady": float(dt * sum(float(jnp.max(jnp.abs(u))) for u in state.fluid.vel) / h),
                      "viscous_number": float(nu * dt / h**2), "viscous": viscous},
        "markers_per_sphere": scene.layout.count,
        "d_over_dx": 2 * radius / h,
        "history": history,
        "state": state,
        "params": params,
        "grid": grid,
        "scene": scene,
        "viscous": viscous,
        "chunk": chunk,
    }


def _default_chunk(box, velocity, nu, dt, inflow):
    """Steps per chunk: about a tenth of the slowest transient, the viscous relaxation
    (L^2 / (4 pi^2 nu)) of a periodic box, a flow-through time of an open one."""
    t_relax = box[0] / abs(velocity) if inflow else max(box) ** 2 / (4 * math.pi**2 * nu)
    return int(min(2000, max(20, 0.1 * t_relax / dt)))


def _time_step(h, velocity, nu, cfl, u_dt_over_h, viscous, viscous_number):
    """The fixed-sphere runs' dt: from ``u_dt_over_h`` where given (refused where the explicit viscous
    step would be unstable), else the CFL number ``cfl`` on a pore velocity of 3 U and the viscous limit."""
    if viscous not in ("explicit", "crank-nicolson"):
        raise ValueError(f"--viscous {viscous!r}: must be explicit or crank-nicolson")
    if u_dt_over_h is None:
        # velocity scale: pore velocity up to a few times U (the fluid squeezes past the spheres)
        dt = cfl * h / max(3.0 * abs(velocity), 1e-300)
        if viscous == "explicit":
            return min(dt, viscous_number * h * h / (3.0 * nu))
        return min(dt, 10.0 * h * h / nu)
    if not 0.0 < u_dt_over_h <= 0.3:
        raise ValueError(f"--u-dt-over-h {u_dt_over_h}: must be in (0, 0.3] (CFL = 3 U dt/h up to 0.9)")
    dt = u_dt_over_h * h / abs(velocity)
    limit = viscous_number / 3.0
    if viscous == "explicit" and nu * dt / h**2 > limit * (1 + 1e-9):
        x_max = limit * h * abs(velocity) / nu
        raise ValueError(f"--u-dt-over-h {u_dt_over_h}: the explicit viscous step needs nu dt / h^2 <= {limit:.4g} "
                         f"(here {nu * dt / h**2:.4g}), i.e. U dt/h <= {x_max:.4g}; lower it or use --viscous crank-nicolson")
    return dt


def _start(grid, scene, positions, radius, velocity, dtype):
    """Fixed spheres at ``positions`` in a gas moving at ``velocity`` along x everywhere."""
    fluid = zero_state(grid, dtype)
    vel = (jnp.full(grid.component_shape(0), velocity, dtype),) + fluid.vel[1:]
    fluid = type(fluid)(vel=vel, p=fluid.p, tendency=fluid.tendency, time=fluid.time, step=fluid.step)
    pos = jnp.asarray(np.asarray(positions), dtype)
    z = jnp.zeros_like(pos)
    return init_ib_state(fluid, Spheres(pos=pos, vel=z, omega=z), scene, grid, jnp.asarray(radius, dtype))


def _to_steady(compiled, state, params, chunk, tol, max_steps):
    """Chunks of ``compiled`` until the force (and, under a body force, the box-mean velocity) changes
    by at most ``tol`` between chunks and within the last one, or ``max_steps``:
    ``(state, steps, last force of each chunk)``."""
    prev = None
    history = []
    steps = 0
    while steps < max_steps:
        state, fx = compiled(state, params)
        steps += chunk
        f = float(fx[-1])
        fmean = float(jnp.mean(fx))
        history.append(f)
        if not math.isfinite(f):
            raise RuntimeError(f"non-finite sphere force after step {steps}")
        u = float(jnp.mean(state.fluid.vel[0]))  # moves only under a body-force drive
        if (prev is not None and abs(f - prev[0]) <= tol * abs(f) and abs(fmean - f) <= tol * abs(f) * 10
                and abs(u - prev[1]) <= tol * abs(u)):
            break
        prev = (f, u)
    return state, steps, history


@functools.lru_cache(maxsize=8)
def _tangent_chunk(grid, dtype_name, scene, viscous, n):
    """``(primals, tangents) -> (fluid tangent, force tangent)`` of ``n`` steps of fixed spheres,
    batched over the leading axis of the tangents; the primals stay at the steady state."""
    dtype = jnp.dtype(dtype_name)
    step = make_ib_step(grid, dtype, scene, viscous=viscous, poisson="fft", mean_flow_axes=(0,))
    run = final(step, n)

    def advance(pos, radius, viscosity, fluid_dyn, marker_force, fluid_static, params, spheres):
        fluid = eqx.combine(fluid_dyn, fluid_static)
        fp = eqx.tree_at(lambda f: f.viscosity, params.fluid, viscosity)
        sph = Spheres(pos=pos, vel=spheres.vel, omega=spheres.omega)
        state = init_ib_state(fluid, sph, scene, grid, radius)
        state = eqx.tree_at(lambda s: s.marker_force, state, marker_force)
        state = run(state, IBParams(fluid=fp, radius=radius))
        return eqx.partition(state.fluid, eqx.is_inexact_array)[0], state.marker_force, state.force

    def chunk(primals, tangents):
        def one(t):
            return jax.jvp(lambda *x: advance(*x, *primals[5:]), primals[:5], t)[1]

        return jax.vmap(one)(tangents)

    return jax.jit(chunk)


def steady_force_jvp(r, d_positions=None, d_radius=None, d_viscosity=None, *, tol=1e-6, max_steps=200_000):
    """Derivatives of the steady force on each sphere of a :func:`steady_periodic` result, forward mode.

    The tangent of the state is carried through chunks of steps from zero, with the primal held at
    the steady state, until the force tangent changes by less than ``tol`` (relative to its largest
    component) over a chunk: the tangent of a contracting step converges to the derivative of its
    fixed point (the steady state) at the rate the flow itself relaxed. ``dt`` is held fixed.

    Args:
        r: the dict returned by :func:`steady_periodic`.
        d_positions: ``(K, N, 3)`` tangent directions of the sphere centres (m), or ``None``.
        d_radius, d_viscosity: ``(K,)`` tangents of the radius (m) and viscosity (Pa s), or ``None``.
            ``K`` directions are advanced together (``vmap``).

    Returns:
        dict: ``force`` ``(K, N, 3)`` the derivative of each sphere's steady force (N per unit of
        the direction), ``steps``, ``converged``, ``wall_s``, ``compile_s``.
    """
    state, params, grid, scene = r["state"], r["params"], r["grid"], r["scene"]
    dtype = state.fluid.vel[0].dtype
    K = next(len(t) for t in (d_positions, d_radius, d_viscosity) if t is not None)
    pos = state.spheres.pos
    tz = lambda t, shape: jnp.zeros((K,) + shape, dtype) if t is None else jnp.asarray(t, dtype)  # noqa: E731
    fluid_dyn, fluid_static = eqx.partition(state.fluid, eqx.is_inexact_array)
    primals = (pos, params.radius, params.fluid.viscosity, fluid_dyn, state.marker_force, fluid_static, params, state.spheres)
    t_fluid = jax.tree_util.tree_map(lambda x: jnp.zeros((K,) + x.shape, x.dtype), fluid_dyn)
    t_mf = jnp.zeros((K,) + state.marker_force.shape, dtype)
    tangents = [tz(d_positions, pos.shape), tz(d_radius, ()), tz(d_viscosity, ()), t_fluid, t_mf]
    fn = _tangent_chunk(grid, jnp.dtype(dtype).name, scene, r["viscous"], r["chunk"])
    t0 = time.perf_counter()
    compiled = fn.lower(primals, tuple(tangents)).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    prev, steps, converged = None, 0, False
    while steps < max_steps:
        t_fluid, t_mf, dF = compiled(primals, tuple(tangents))
        tangents[3], tangents[4] = t_fluid, t_mf
        steps += r["chunk"]
        dF = np.asarray(dF)
        if not np.all(np.isfinite(dF)):
            raise RuntimeError(f"non-finite force tangent after {steps} steps")
        if prev is not None and np.max(np.abs(dF - prev)) <= tol * max(np.max(np.abs(dF)), 1e-300):
            converged = True
            break
        prev = dF
    return {"force": dF, "steps": steps, "converged": converged, "wall_s": time.perf_counter() - t0, "compile_s": t_compile}
