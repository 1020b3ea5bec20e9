"""Vector helpers of the particle code: minimum image, explicit 3-component forms (structure of arrays)."""

from __future__ import annotations

import jax.numpy as jnp

from ..safemath import safe_divide, safe_norm, safe_sqrt  # noqa: F401  (re-exported for the particle modules)


def minimum_image(d, box, periodic):
    """Wrap displacement(s) ``d (..., 3)`` to the nearest image along the periodic axes.

    ``box`` is a length-3 tuple of floats, ``periodic`` a length-3 tuple of bools (both static).
    """
    if not any(periodic):
        return d
    shape = (1,) * (d.ndim - 1) + (3,)
    L = jnp.asarray(box, d.dtype).reshape(shape)
    mask = jnp.asarray(periodic).reshape(shape)
    wrapped = d - L * jnp.round(d / L)
    return jnp.where(mask, wrapped, d)


def row(v, ndim: int):
    """A length-3 static/array vector shaped to broadcast against ``(..., 3)`` arrays of rank ``ndim``."""
    return jnp.asarray(v).reshape((1,) * (ndim - 1) + (3,))


# Explicit 3-component forms. Kernels are vmapped over the LAST axis of (3, P) arrays
# (structure of arrays); written with jnp.cross / jnp.dot / jnp.sum(axis=-1) the same kernel runs
# 2-3x slower on CPU (measured, 2 000-8 000 contacts), because those lower to ops over a size-3 axis.


def dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross3(a, b):
    return jnp.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def norm3(a):
    """Safe Euclidean norm of a 3-vector (gradient 0 at 0)."""
    return safe_sqrt(dot3(a, a))


def gathered_distance2(pos, idx, box, periodic):
    """Squared minimum-image distances ``|x_i - x_idx[i, c]|^2``, shape ``idx.shape`` = (N, C).

    ``idx`` may hold ``N`` (an empty slot: distance to a zero row, mask it). Component by component
    (structure of arrays): gathering (N, C, 3) and reducing the size-3 axis is ~7x slower on CPU.
    """
    r2 = jnp.zeros(idx.shape, pos.dtype)
    for k in range(3):
        xk = pos[:, k]
        dk = jnp.concatenate([xk, jnp.zeros((1,), pos.dtype)])[idx] - xk[:, None]
        if periodic[k]:
            dk = dk - box[k] * jnp.round(dk / box[k])
        r2 = r2 + dk * dk
    return r2
