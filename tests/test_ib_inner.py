"""The inner-fluid integral of free spheres (Kempe & Fröhlich 2012) against a rigid-body field.

For ``u = U + Omega x (x - x_p)`` the exact integrals over a sphere of radius R are ``V U`` and
``(8 pi / 15) R^5 Omega``. The smoothed indicator (a linear ramp one spacing wide) integrates the
sphere to second order in h / R, so the relative errors must scale as (h / R)^2.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.grid import Grid
from fluidbed_jax.ib.inner import make_inner_integral

U = np.array([1.0, 2.0, -0.5])
OMEGA = np.array([0.3, -0.2, 0.5])


def _errors(r_over_h: float, n_pos: int = 6, seed: int = 1):
    n = int(4 * r_over_h) + 8
    grid = Grid((n, n, n), (1.0, 1.0, 1.0), (("periodic", "periodic"),) * 3)
    h = 1.0 / n
    R = r_over_h * h
    inner = jax.jit(make_inner_integral(grid, R))
    pos = 0.5 + np.random.default_rng(seed).uniform(-h, h, (n_pos, 3))
    X = [np.meshgrid(*grid.component_coords(c), indexing="ij") for c in range(3)]
    V, I = 4.0 / 3.0 * math.pi * R**3, 8.0 * math.pi / 15.0 * R**5
    em, ea = [], []
    for p in pos:
        vel = tuple(jnp.asarray(np.cross(OMEGA, np.stack([X[c][a] - p[a] for a in range(3)], -1))[..., c] + U[c])
                    for c in range(3))
        m, ang = inner(vel, jnp.asarray(p[None]), jnp.asarray(R))
        em.append(np.linalg.norm(np.asarray(m[0]) - V * U) / np.linalg.norm(V * U))
        ea.append(np.linalg.norm(np.asarray(ang[0]) - I * OMEGA) / np.linalg.norm(I * OMEGA))
    return np.array(em), np.array(ea)


@pytest.fixture(scope="module")
def errors():
    return {roh: _errors(roh) for roh in (3.25, 6.5)}  # d/6.5 and d/13


def test_inner_integral_second_order(errors):
    """Momentum within 0.35 (h/R)^2 and angular momentum within 4 (h/R)^2 at every sampled centre
    (measured 0.26 and 1.2-3.2), and the mean momentum error falls by >= 3 (2nd order: 4) as h halves."""
    for roh, (em, ea) in errors.items():
        assert em.max() < 0.35 / roh**2, (roh, em)
        assert ea.max() < 4.0 / roh**2, (roh, ea)
    ratio = errors[3.25][0].mean() / errors[6.5][0].mean()
    assert ratio > 3.0, ratio


def test_inner_momentum_of_a_steadily_translating_sphere_follows_it():
    """A sphere translating at -U through gas at rest (periodic 3 d cube, d/4, Re 32, the carried
    scheme, prescribed motion), started from the static steady state shifted into its frame: its flow
    moves with it, so the change of the fluid momentum inside it, followed over whole cells of travel,
    vanishes (measured 0.10 % of the drag here, 0.12 % in a 4 d cube, 0.007 % at d/6). Taken over one
    fixed volume instead, the same change holds the flux of the smeared interface's momentum, a thrust
    along the motion of 14 % of the drag here (15 % in a 4 d cube, 6 % at d/6), which made a settling
    sphere 9 % too fast (ten Cate's E4 at d/6: docs/results/ib_accuracy.md)."""
    import dataclasses

    from fluidbed_jax.cases._arrays import layout_for, steady_periodic
    from fluidbed_jax.coupled import inner_momentum_change
    from fluidbed_jax.ib.retraction import calibrated_retraction
    from fluidbed_jax.ib.step import IBParams, IBScene, Spheres, init_ib_state, make_ib_step

    box, n, R, U, x = 3.0, 12, 0.5, 1.0, 0.1  # x = U dt / h: 10 steps per cell of travel
    r_d = calibrated_retraction(4.0)
    st = steady_periodic([[1.5, 1.5, 1.5]], R, (box,) * 3, (n,) * 3, density=1.0, viscosity=1.0 / 32, velocity=U,
                         retraction=r_d, scheme="carried", dtype="float32", tol=1e-3, u_dt_over_h=x)
    grid, f32 = st["grid"], jnp.float32
    scene = IBScene(n_spheres=1, layout=layout_for(R, grid.spacing[0], r_d), kernel="roma3", iterations=1,
                    scheme="carried", motion="prescribed")
    fl = st["state"].fluid
    fluid = dataclasses.replace(fl, vel=(fl.vel[0] - U,) + tuple(fl.vel[1:]))
    pos = jnp.asarray([[1.5, 1.5, 1.5]], f32)
    state = init_ib_state(fluid, Spheres(pos=pos, vel=jnp.asarray([[-U, 0.0, 0.0]], f32), omega=jnp.zeros_like(pos)),
                          scene, grid, jnp.asarray(R, f32))
    state = dataclasses.replace(state, marker_force=st["state"].marker_force)
    params = IBParams(fluid=dataclasses.replace(st["params"].fluid, mean_velocity=jnp.zeros(3, f32)), radius=jnp.asarray(R, f32))
    step = make_ib_step(grid, f32, scene, viscous="explicit", poisson="fft", mean_flow_axes=(0,))
    inner = make_inner_integral(grid, R)
    dt = params.fluid.dt

    @jax.jit
    def one(s):
        new = step(s, params)
        dm, _ = inner_momentum_change(inner, new.fluid.vel, s.fluid.vel, s.spheres.pos, s.spheres.vel, R, dt)
        fixed = inner(new.fluid.vel, s.spheres.pos, R)[0] - inner(s.fluid.vel, s.spheres.pos, R)[0]  # one volume
        return new, (dm[0, 0] / dt, fixed[0, 0] / dt, new.force[0, 0])

    _, (rate, rate_fixed, drag) = jax.lax.scan(lambda s, _: one(s), state, None, length=40)
    rate, rate_fixed, drag = (np.asarray(a[10:]) for a in (rate, rate_fixed, drag))  # the last three cells of travel
    assert abs(rate.mean()) < 0.005 * drag.mean(), (rate.mean(), drag.mean())
    assert abs(rate_fixed.mean()) > 0.05 * drag.mean(), (rate_fixed.mean(), drag.mean())  # what the test tells apart
