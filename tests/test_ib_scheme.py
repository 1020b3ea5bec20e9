"""The carried immersed-boundary scheme: a steady force that does not depend on the time step.

At a steady state of the carried scheme the correcting passes add nothing, so the velocity a step
ends with meets the markers' velocity exactly and the force is what no-slip at the marker shell
needs, whatever ``dt``. With Uhlmann's direct forcing (no memory) the marker slip of a steady state
is ``dt`` times the explicit tendency at the markers, so the force changes with ``dt``.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.cases._arrays import steady_periodic
from fluidbed_jax.ib import IBParams, make_ib_step
from fluidbed_jax.ib.transfer import interpolate_all

# two spheres in a periodic box (not a symmetric lattice), Re = rho U d / mu = 10, d/h = 5
POS = [[0.9, 1.0, 1.0], [2.1, 1.6, 1.3]]
BOX, CELLS = (3.0, 2.4, 2.4), (15, 12, 12)


@pytest.fixture(scope="module", params=[("carried", "explicit"), ("carried", "crank-nicolson"), ("direct", "explicit")],
                ids=["carried", "carried-crank-nicolson", "direct"])
def steady(request):
    return _steady(*request.param)


@functools.lru_cache(maxsize=None)
def _steady(scheme, viscous):
    return steady_periodic(POS, 0.5, BOX, CELLS, density=1.0, viscosity=0.1, velocity=1.0, retraction=0.3,
                           iterations=1, scheme=scheme, viscous=viscous, dtype="float64", u_dt_over_h=0.08, tol=1e-9,
                           max_steps=40_000, chunk=200)


def one_step_force(r, dt):
    """The spheres' x-force after one step at ``dt`` from the steady state of ``r``."""
    step = jax.jit(make_ib_step(r["grid"], jnp.float64, r["scene"], viscous=r["viscous"], poisson="fft", mean_flow_axes=(0,)))
    params = r["params"]
    fp = eqx.tree_at(lambda f: f.dt, params.fluid, jnp.asarray(dt, jnp.float64))
    out = step(r["state"], IBParams(fluid=fp, radius=params.radius))
    return np.asarray(out.force[:, 0]), out


def test_one_step_at_another_dt_keeps_the_steady_force(steady):
    """From a converged steady state (dt = 0.08 h/U), one step at dt and one at dt/4 (and 1.5 dt)
    give forces that agree to 1e-6 (relative; the steady state is converged to 1e-9 per chunk)
    with the carried scheme, explicit or Crank–Nicolson (where the carried force must enter the
    implicit solve's right-hand side). The direct scheme's force changes by tens of percent: this
    is the test a dt-dependent scheme fails."""
    r = steady
    assert r["converged"]
    dt = r["dt"]
    f1, _ = one_step_force(r, dt)
    f4, _ = one_step_force(r, dt / 4)
    f15, _ = one_step_force(r, 1.5 * dt)
    scale = np.max(np.abs(f1))
    if r["scene"].scheme == "carried":
        assert np.max(np.abs(f4 - f1)) < 1e-6 * scale, (f1, f4)
        assert np.max(np.abs(f15 - f1)) < 1e-6 * scale, (f1, f15)
    else:
        assert np.max(np.abs(f4 - f1)) > 0.05 * scale, (f1, f4)


def test_explicit_and_crank_nicolson_reach_one_steady_force():
    """Both viscous schemes solve the same steady discrete equations, so the carried scheme's steady
    force is the same with either (to the 1e-9 convergence of the steady state)."""
    f = [_steady("carried", v)["force"] for v in ("explicit", "crank-nicolson")]
    np.testing.assert_allclose(f[1], f[0], rtol=1e-7)


def test_carried_steady_state_has_no_marker_slip(steady):
    """The carried scheme's steady velocity meets the markers' (zero) velocity: the slip left after
    the step is at round-off against U = 1; the direct scheme's is of order U dt / h."""
    r = steady
    state, scene, grid = r["state"], r["scene"], r["grid"]
    slip = np.max(np.abs(np.asarray(interpolate_all(state.fluid.vel, state.stencils, grid))))
    if scene.scheme == "carried":
        assert slip < 1e-6, slip
    else:
        assert slip > 1e-3, slip
