"""Differentiable elementary functions at their singular points: one home for the double-``where``.

``jnp.where(c, f(x), 0)`` alone is not enough under :func:`jax.grad`: the unselected branch's
derivative is still evaluated and multiplied by zero, and ``0 * inf = nan``. Each function here
feeds the singular branch a harmless argument first (the pattern of jax_md's ``util.safe_mask``),
so values *and* gradients are finite everywhere; away from the singular set they are the plain
functions, bit for bit.
"""

from __future__ import annotations

import numpy as np
import jax.numpy as jnp


def safe_sqrt(x):
    """``sqrt(x)`` for ``x > 0``, 0 elsewhere; gradient 0 (not inf/nan) at and below 0."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def safe_norm(x, axis=-1, keepdims=False):
    """Euclidean norm over ``axis``; gradient 0 (not nan) at ``x = 0``."""
    return safe_sqrt(jnp.sum(x * x, axis=axis, keepdims=keepdims))


def safe_hypot(a, b):
    """``sqrt(a^2 + b^2)``; gradient 0 at ``a = b = 0``."""
    return safe_sqrt(a * a + b * b)


def safe_divide(a, b):
    """``a / b`` where ``b != 0``, 0 where ``b == 0``; finite gradients there."""
    nz = b != 0
    return jnp.where(nz, a / jnp.where(nz, b, 1.0), 0.0)


def safe_ratio_positive(a, b):
    """``a / b`` where ``b > 0``, 0 elsewhere (weights and volumes: ``b`` is never negative)."""
    ok = b > 0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def safe_asin(x):
    """``arcsin`` clipped to [-1, 1] (``±pi/2`` beyond); finite gradient at and beyond ``|x| = 1``."""
    inner = jnp.abs(x) < 1.0
    return jnp.where(inner, jnp.arcsin(jnp.where(inner, x, 0.0)), jnp.sign(x) * (0.5 * np.pi))


def safe_acos(x):
    """``arccos`` clipped to [-1, 1] (0 at and beyond 1, ``pi`` at and below -1); finite gradient there."""
    inner = jnp.abs(x) < 1.0
    return jnp.where(inner, jnp.arccos(jnp.where(inner, x, 0.0)), jnp.where(x >= 1.0, 0.0, np.pi))
