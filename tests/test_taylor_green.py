"""Taylor–Green vortex: spatial and temporal order, float32 vs float64, and the jax-cfd cross-check."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.cases.taylor_green import taylor_green


def _order(hs, errs):
    return np.polyfit(np.log(hs), np.log(errs), 1)[0]


def test_spatial_order_two():
    # dt follows CFL 0.25 and viscous number 0.1, so the O(dt^2) error also falls as h^2 (or faster).
    ns = [8, 16, 32]
    errs = [taylor_green(n=n)["error"]["relative_l2"] for n in ns]
    order = _order([1.0 / n for n in ns], errs)
    assert 1.8 < order < 2.2, (errs, order)
    assert errs[-1] < 1e-3


@pytest.mark.parametrize("viscous", ["explicit", pytest.param("crank-nicolson", marks=pytest.mark.slow)])
def test_temporal_order_two(viscous):
    """Same grid, dt halved: the difference to a dt/8 solution falls as dt^2 (AB2 + incremental projection)."""
    n = 12
    runs = {s: taylor_green(n=n, steps=s, t_end=0.5, viscous=viscous, return_state=True)[1] for s in (10, 20, 40, 160)}
    ref = np.asarray(runs[160].vel[0])
    diffs = [float(np.sqrt(np.mean((np.asarray(runs[s].vel[0]) - ref) ** 2))) for s in (10, 20, 40)]
    order = _order([1 / 10, 1 / 20, 1 / 40], diffs)
    assert 1.8 < order < 2.3, (diffs, order)


def test_float32_matches_float64_to_single_precision():
    """The fields themselves, not the error norms: each step adds a relative round-off of at most
    ~n eps (a dense transform sums n terms) and the errors of successive steps are uncorrelated, so
    after ``steps`` steps the float32 velocity lies within ~sqrt(steps) n eps_32 of the float64 one
    (4e-6 here, far below the 2.5e-3 truncation error); measured 7e-8."""
    n = 16
    e64, s64, _ = taylor_green(n=n, precision="float64", return_state=True)
    e32, s32, _ = taylor_green(n=n, precision="float32", return_state=True)
    assert e32["params"]["precision"] == "float32" and s32.vel[0].dtype == np.float32
    steps = int(s64.step)
    assert steps == int(s32.step) > 0
    tol = np.sqrt(steps) * n * np.finfo(np.float32).eps
    diff = np.sqrt(sum(np.sum((np.asarray(a, np.float64) - np.asarray(b)) ** 2) for a, b in zip(s32.vel, s64.vel)))
    size = np.sqrt(sum(np.sum(np.asarray(b) ** 2) for b in s64.vel))  # (w is zero: the vortex is 2-D)
    assert diff / size < tol, (diff / size, tol)


def test_cross_check_with_jax_cfd():
    """jax-cfd's periodic staggered solver (central advection, forward Euler) and ours share the spatial
    discretisation: their difference is first order in dt (Euler vs AB2) and far below the spatial error."""
    cfd = pytest.importorskip("jax_cfd.base")
    n, nu, T = 16, 0.1, 0.5
    diffs = []
    for steps in (50, 100):
        out, st, _ = taylor_green(n=n, steps=steps, t_end=T, return_state=True)
        dt = T / steps
        grid = cfd.grids.Grid((n, n, n), domain=((0, 2 * np.pi),) * 3)
        bc = cfd.boundaries.periodic_boundary_conditions(3)
        offs = [(1, 0.5, 0.5), (0.5, 1, 0.5), (0.5, 0.5, 1)]
        X = [np.asarray(a) for a in grid.mesh(offs[0])]
        Y = [np.asarray(a) for a in grid.mesh(offs[1])]
        fields = [np.sin(X[0]) * np.cos(X[1]), -np.cos(Y[0]) * np.sin(Y[1]), np.zeros((n, n, n))]
        v0 = tuple(cfd.grids.GridVariable(cfd.grids.GridArray(jnp.asarray(f), o, grid), bc) for f, o in zip(fields, offs))
        step = cfd.equations.semi_implicit_navier_stokes(
            density=1.0, viscosity=nu, dt=dt, grid=grid, convect=lambda v: tuple(cfd.advection.advect_linear(u, v, dt) for u in v)
        )
        vj = jax.jit(cfd.funcutils.repeated(step, steps))(v0)
        uj = np.asarray(vj[0].data)
        uo = np.roll(np.asarray(st.vel[0]), -1, axis=0)  # our face i is at i h, jax-cfd's index i at (i + 1) h
        exact = fields[0] * math.exp(-2 * nu * T)
        scale = np.sqrt(np.mean(exact**2))
        err_j = np.sqrt(np.mean((uj - exact) ** 2)) / scale
        diffs.append(np.sqrt(np.mean((uo - uj) ** 2)) / scale)
        assert abs(err_j - out["error"]["relative_l2"]) < 0.15 * err_j  # same spatial error (~1.2e-3)
    assert diffs[1] < 0.1 * err_j
    assert 1.7 < diffs[0] / diffs[1] < 2.3  # first order: jax-cfd's forward Euler
