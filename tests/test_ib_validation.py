"""Immersed-boundary spheres against published and exact results (coarse grids; fine grids in
benchmarks/ib_accuracy.py).

Expected errors (Breugem 2012): the regularised surface makes the sphere act slightly larger, an
O(h) error in the force without retraction; retraction r_d = 0.3 h with multidirect forcing removes
the leading term, leaving about O(h^2). The measured K converges from above.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.cases.random_array import random_array, random_array_positions
from fluidbed_jax.cases.sc_array import sc_array
from fluidbed_jax.fluid.step import FluidParams, zero_state
from fluidbed_jax.grid import Grid
from fluidbed_jax.ib import IBParams, IBScene, MarkerLayout, Spheres, auto_marker_count, init_ib_state, make_ib_step


def test_sc_array_matches_zick_homsy():
    """The default forcing (carried, one pass, the retraction calibrated on random arrays at
    Re = 33.3) on a state it was not calibrated on: Stokes flow through a simple cubic array,
    phi = 0.216, d/h = 8.2. The calibration holds the random arrays' drag to the converged value
    within 3 % at d/6.5–10; the same bound holds here (measured -1.7 %, docs/results/ib_accuracy.md)."""
    out = sc_array(phi=0.216, d_over_dx=8)
    assert out["params"]["converged"] and out["params"]["scheme"] == "carried"
    assert abs(out["error"]["K_relative"]) < 0.03, out


def test_sc_array_matches_zick_homsy_direct():
    """Uhlmann's direct forcing with three passes, r_d = 0.3 h, at the viscous time-step limit
    (the Stokes cases' dt): phi = 0.216, d/h = 15.6; the O(h^2) error measured at this resolution
    (docs/results/ib_accuracy.md) is ~2 %; 3 % bounds it."""
    out = sc_array(phi=0.216, d_over_dx=16, scheme="direct", retraction=0.3, mdf=3)
    assert out["params"]["converged"]
    assert 0.0 < out["error"]["K_relative"] < 0.03, out  # from above, as in the convergence runs below


@pytest.mark.parametrize(
    "retraction,mdf,expected",
    [(0.0, 1, 1.0), (0.3, 3, 2.0)],
    ids=["plain-first-order", "retracted-second-order"],
)
@pytest.mark.slow
def test_sc_array_convergence_order(retraction, mdf, expected):
    """Observed order of the K error at phi = 0.064 over d/h ~ 6, 8, 12, 16 (log-log fit) within 0.4
    of the scheme's order: first for the plain interface (the sphere's effective radius is off by
    O(h)), second with the retracted markers and three forcing passes (Breugem 2012). Measured
    (docs/results/ib_accuracy.md section 4): 1.26 and 2.35."""
    band = (expected - 0.4, expected + 0.4)
    runs = [sc_array(phi=0.064, d_over_dx=n, scheme="direct", retraction=retraction, mdf=mdf) for n in (6, 8, 12, 16)]
    err = [r["error"]["K_relative"] for r in runs]
    assert all(e > 0 for e in err), err  # the IB sphere acts larger: K from above
    dx = [r["params"]["d_over_dx"] for r in runs]
    order = np.polyfit(np.log(dx), -np.log(err), 1)[0]
    assert band[0] < order < band[1], (order, err)


@pytest.mark.slow
def test_random_array_within_beetstra_accuracy():
    """phi = 0.4, Re = 35, d/h = 12, 3 forcing passes, two packings of 32 spheres: the seed-mean
    drag lies within the +-10 % accuracy Beetstra et al. (2007) state for their correlation. (Single
    packings of 32 spheres scatter by about +-8 % about their mean: docs/results/ib_accuracy.md.)"""
    runs = [random_array(phi=0.4, re=35.0, d_over_dx=12, seed=s, spheres=32, mdf=3) for s in (0, 1)]
    F = np.mean([r["measured"]["F"] for r in runs])
    ref = runs[0]["reference"]["beetstra"]
    assert abs(F / ref - 1.0) < 0.10, (F, ref)


def test_random_packing_never_overlaps():
    x, L = random_array_positions(32, 0.4, 3)
    r = x[:, None] - x[None]
    r -= L * np.round(r / L)
    dist = np.linalg.norm(r, axis=-1) + 10 * np.eye(32)
    assert dist.min() >= 1.0
    assert 32 * math.pi / 6 / L**3 == pytest.approx(0.4, rel=1e-12)
    # the lattice has melted: FCC sites have every coordinate at (m + 1/2) a/2 (a = L/2), so the
    # start has all coordinates within 0.1 of that sublattice; uniform positions put 20 % there
    def on_lattice(y):
        frac = (y / (L / 4) - 0.5) % 1.0
        return np.mean(np.minimum(frac, 1.0 - frac) < 0.1)

    x0, _ = random_array_positions(32, 0.4, 3, sweeps=0)
    assert on_lattice(x0) == 1.0
    assert on_lattice(x) < 0.4


def _moving_vs_fixed(steps):
    """Sphere (d = 1, r_d = 0.3 h, 2 passes) in a periodic 4 d box at Re = 10, d/h = 6."""
    n, L, V, mu = 24, 4.0, 1.0, 0.1
    g = Grid((n, n, n), (L, L, L), (("periodic", "periodic"),) * 3)
    h = L / n
    out = {}
    for motion, U0, vp in (("fixed", -V, 0.0), ("prescribed", 0.0, V)):
        scene = IBScene(1, MarkerLayout(auto_marker_count(0.5, h, 0.3), 0.3), "roma3", 2, motion)
        step = make_ib_step(g, jnp.float64, scene, mean_flow_axes=(0,))
        fl = zero_state(g, jnp.float64)
        fl = type(fl)(vel=(jnp.full(g.component_shape(0), U0),) + fl.vel[1:], p=fl.p, tendency=fl.tendency, time=fl.time, step=fl.step)
        z = jnp.zeros((1, 3))
        st = init_ib_state(fl, Spheres(jnp.full((1, 3), L / 2), z.at[0, 0].set(vp), z), scene, g, jnp.asarray(0.5))
        fp = FluidParams(1.0, mu, 0.018, jnp.zeros(3), 0.0, jnp.array([U0, 0.0, 0.0]))
        params = IBParams(fp, 0.5)
        run = jax.jit(lambda s: jax.lax.scan(lambda s, _: (step(s, params), s.force[0, 0]), s, None, length=steps))
        final, fx = run(st)
        out[motion] = (np.asarray(fx), final)
    return out, h / V / 0.018


@pytest.mark.slow
def test_galilean_moving_sphere_equals_fixed_sphere_in_uniform_flow():
    """A sphere translating at V through fluid at rest (box mean 0) against the fixed sphere in the
    uniform flow -V: the same force once both are developed. The moving sphere crosses grid cells,
    which modulates its force (the kernel's residual translation variance); over four crossings its
    mean agrees with the fixed sphere's to 1 % (measured 0.3 %)."""
    out, per = _moving_vs_fixed(600)
    per = int(round(per))
    fa, fb = out["fixed"][0][-4 * per :], out["prescribed"][0][-4 * per :]
    assert fa.mean() < 0  # drag along the flow (-x) on the fixed sphere
    assert abs(fb.mean() / fa.mean() - 1.0) < 0.01, (fa.mean(), fb.mean())
    assert fb.std() / abs(fb.mean()) < 0.01
    final = out["prescribed"][1]
    np.testing.assert_allclose(np.asarray(final.spheres.pos[0, 0]), 2.0 + 600 * 0.018, rtol=1e-12)


@pytest.mark.slow
def test_gradient_of_sphere_force_matches_finite_differences():
    """d(force on a fixed sphere after 20 steps)/d(viscosity) by jax.grad through the IB step
    (stencils precomputed, forcing, projection) against a central difference: agreement to the
    O(delta^2) truncation of the difference (float64)."""
    n, L = 12, 2.0
    g = Grid((n, n, n), (L, L, L), (("periodic", "periodic"),) * 3)
    h = L / n
    scene = IBScene(1, MarkerLayout(auto_marker_count(0.5, h, 0.3), 0.3), "roma3", 2, "fixed")
    step = make_ib_step(g, jnp.float64, scene, mean_flow_axes=(0,))
    fl = zero_state(g, jnp.float64)
    fl = type(fl)(vel=(jnp.full(g.component_shape(0), 0.1),) + fl.vel[1:], p=fl.p, tendency=fl.tendency, time=fl.time, step=fl.step)
    z = jnp.zeros((1, 3))
    st = init_ib_state(fl, Spheres(jnp.full((1, 3), L / 2), z, z), scene, g, jnp.asarray(0.5))

    def force(mu):
        fp = FluidParams(1.0, mu, 0.004, jnp.zeros(3), 0.0, jnp.array([0.1, 0.0, 0.0]))
        s = jax.lax.fori_loop(0, 20, lambda i, s: step(s, IBParams(fp, 0.5)), st)
        return s.force[0, 0]

    mu0, d = 0.5, 1e-4
    ad = jax.grad(force)(mu0)
    fd = (force(mu0 + d) - force(mu0 - d)) / (2 * d)
    assert np.isfinite(float(ad)) and float(ad) != 0.0
    np.testing.assert_allclose(float(ad), float(fd), rtol=1e-6)
