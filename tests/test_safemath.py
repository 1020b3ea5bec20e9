"""The safe elementary functions: the plain functions away from their singular points, finite
values and gradients at them."""

import jax
import jax.numpy as jnp
import numpy as np

from fluidbed_jax import safemath as sm


def test_plain_values_and_derivatives_away_from_singular_points():
    x = jnp.asarray([0.1, 0.5, 0.9, 2.0], jnp.float64)
    np.testing.assert_array_equal(sm.safe_sqrt(x), jnp.sqrt(x))
    np.testing.assert_array_equal(sm.safe_divide(1.0, x), 1.0 / x)
    y = x[:3]
    np.testing.assert_array_equal(sm.safe_asin(y), jnp.arcsin(y))
    np.testing.assert_array_equal(sm.safe_acos(y), jnp.arccos(y))
    np.testing.assert_allclose(jax.vmap(jax.grad(sm.safe_sqrt))(x), 0.5 / jnp.sqrt(x), rtol=1e-15)
    np.testing.assert_allclose(jax.vmap(jax.grad(sm.safe_asin))(y), 1.0 / jnp.sqrt(1 - y * y), rtol=1e-14)
    v = jnp.asarray([3.0, 4.0, 12.0])
    assert float(sm.safe_norm(v)) == 13.0
    np.testing.assert_allclose(jax.grad(sm.safe_norm)(v), v / 13.0, rtol=1e-15)
    assert float(sm.safe_hypot(3.0, 4.0)) == 5.0


def test_finite_at_singular_points():
    assert float(sm.safe_sqrt(0.0)) == 0.0 and float(sm.safe_sqrt(-1.0)) == 0.0
    assert float(sm.safe_divide(1.0, 0.0)) == 0.0
    assert float(sm.safe_asin(1.5)) == np.pi / 2 and float(sm.safe_asin(-1.0)) == -np.pi / 2
    assert float(sm.safe_acos(1.0)) == 0.0 and float(sm.safe_acos(-1.0)) == np.pi and float(sm.safe_acos(-1.5)) == np.pi
    grads = [
        jax.grad(sm.safe_sqrt)(0.0),
        jax.grad(sm.safe_divide, argnums=(0, 1))(1.0, 0.0),
        jax.grad(sm.safe_asin)(1.0),
        jax.grad(sm.safe_acos)(1.0),
        jax.grad(sm.safe_acos)(-1.0),
        jax.grad(sm.safe_norm)(jnp.zeros(3)),
        jax.grad(sm.safe_hypot, argnums=(0, 1))(0.0, 0.0),
        jax.grad(sm.safe_ratio_positive, argnums=(0, 1))(1.0, 0.0),
    ]
    for g in jax.tree.leaves(grads):
        assert np.all(np.asarray(g) == 0.0)
