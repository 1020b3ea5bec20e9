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

import jax
import jax.numpy as jnp
import numpy as np

from ..driver import rollout
from ..fluid.step import FluidParams, zero_state
from ..grid import PERIODIC, Grid
from ..ib import IBParams, IBScene, MarkerLayout, Spheres, auto_marker_count, init_ib_state, make_ib_step


@functools.lru_cache(maxsize=16)
def _chunk(grid, dtype_name, scene, viscous, n):
    dtype = jnp.dtype(dtype_name)
    step = make_ib_step(grid, dtype, scene, viscous=viscous, poisson="fft", mean_flow_axes=(0,))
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
    markers=0,
    viscous="explicit",
    dtype="float64",
    cfl=0.3,
    viscous_number=0.2,
    tol=1e-5,
    max_steps=200_000,
    chunk=None,
):
    """Run fixed spheres in a periodic box to steady state.

    Returns a dict with the mean x-force per sphere of the last chunk (N), the step count, ``dt``,
    the wall time to steady state (compile excluded) and the compile time.
    """
    grid = Grid(tuple(cells), tuple(box), ((PERIODIC, PERIODIC),) * 3)
    h = grid.spacing[0]
    dt_dtype = jnp.dtype(dtype)
    n = len(positions)
    scene = IBScene(n_spheres=n, layout=layout_for(radius, h, retraction, markers), kernel=kernel, iterations=iterations)
    nu = viscosity / density
    # velocity scale: pore velocity up to a few times U (the fluid squeezes past the spheres)
    umax = 3.0 * abs(velocity)
    dt = cfl * h / max(umax, 1e-300)
    if viscous == "explicit":
        dt = min(dt, viscous_number * h * h / (3.0 * nu))
    else:
        dt = min(dt, 10.0 * h * h / nu)
    fluid = zero_state(grid, dt_dtype)
    vel = (jnp.full(grid.component_shape(0), velocity, dt_dtype),) + fluid.vel[1:]
    fluid = type(fluid)(vel=vel, p=fluid.p, tendency=fluid.tendency, time=fluid.time, step=fluid.step)
    pos = jnp.asarray(np.asarray(positions), dt_dtype)
    z = jnp.zeros_like(pos)
    state = init_ib_state(fluid, Spheres(pos=pos, vel=z, omega=z), scene, grid, jnp.asarray(radius, dt_dtype))
    fp = FluidParams(
        density=jnp.asarray(density, dt_dtype),
        viscosity=jnp.asarray(viscosity, dt_dtype),
        dt=jnp.asarray(dt, dt_dtype),
        body_force=jnp.zeros(3, dt_dtype),
        inflow_velocity=jnp.asarray(0.0, dt_dtype),
        mean_velocity=jnp.asarray([velocity, 0.0, 0.0], dt_dtype),
    )
    params = IBParams(fluid=fp, radius=jnp.asarray(radius, dt_dtype))
    if chunk is None:
        # about a tenth of the slowest viscous relaxation time (L^2 / (4 pi^2 nu)) of the box
        t_relax = max(box) ** 2 / (4 * math.pi**2 * nu)
        chunk = int(min(2000, max(20, 0.1 * t_relax / dt)))
    fn = _chunk(grid, dt_dtype.name, scene, viscous, chunk)
    t0 = time.perf_counter()
    compiled = fn.lower(state, params).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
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
        if prev is not None and abs(f - prev) <= tol * abs(f) and abs(fmean - f) <= tol * abs(f) * 10:
            break
        prev = f
    wall = time.perf_counter() - t0
    return {
        "force": np.asarray(state.force[:, 0]),
        "force_mean": float(np.mean(np.asarray(state.force[:, 0]))),
        "steps": steps,
        "dt": dt,
        "wall_s": wall,
        "compile_s": t_compile,
        "converged": steps < max_steps,
        "markers_per_sphere": scene.layout.count,
        "d_over_dx": 2 * radius / h,
        "history": history,
        "state": state,
        "grid": grid,
        "scene": scene,
    }
