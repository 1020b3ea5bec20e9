"""The inner-fluid integral of free spheres (Kempe & Fröhlich 2012) against a rigid-body field.

For ``u = U + Omega x (x - x_p)`` the exact integrals over a sphere of radius R are ``V U`` and
``(8 pi / 15) R^5 Omega``. The smoothed indicator (a linear ramp one spacing wide) integrates the
sphere to second order in h / R, so the relative errors must scale as (h / R)^2.
"""

import math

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
    inner = make_inner_integral(grid, R)
    pos = 0.5 + np.random.default_rng(seed).uniform(-h, h, (n_pos, 3))
    em, ea = [], []
    for p in pos:
        vel = []
        for c in range(3):
            X = np.meshgrid(*grid.component_coords(c), indexing="ij")
            r = np.stack([X[a] - p[a] for a in range(3)], -1)
            vel.append(jnp.asarray(np.cross(OMEGA, r)[..., c] + U[c]))
        m, ang = inner(tuple(vel), jnp.asarray(p[None]), jnp.asarray(R))
        V, I = 4.0 / 3.0 * math.pi * R**3, 8.0 * math.pi / 15.0 * R**5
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
