"""Regularised delta functions of the immersed-boundary method.

Conventions: ``phi(r)`` is the 1-D factor with ``r`` in grid spacings; the 3-D kernel is
``delta_h(x) = phi(x/h) phi(y/h) phi(z/h) / h^3``. Every kernel here satisfies, at any shift,
``sum_j phi(r - j) = 1`` and ``sum_j (r - j) phi(r - j) = 0`` (so interpolation of a linear field is
exact and spreading conserves force and torque), and ``sum_j phi(r - j)^2 = C`` (translation
invariance of the interaction energy; C = 1/2 for Roma's 3-point kernel, 3/8 for Peskin's 4-point).

* ``roma3``: Roma, Peskin & Berger (1999), J. Comput. Phys. 153, 509; support 3 points (|r| <= 3/2).
  The kernel of Uhlmann (2005) and of the seed paper.
* ``peskin4``: Peskin (2002), Acta Numerica 11, 479, Eq. 6.27; support 4 points (|r| <= 2).

The square roots are evaluated on clamped arguments (double-``where``), so values and gradients are
finite everywhere, including the support edges.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..safemath import safe_sqrt as _safe_sqrt




def roma3(r):
    """Roma–Peskin–Berger 3-point kernel, ``r`` in grid spacings (any shape)."""
    a = jnp.abs(r)
    inner = (1.0 + _safe_sqrt(1.0 - 3.0 * a * a)) / 3.0
    outer = (5.0 - 3.0 * a - _safe_sqrt(1.0 - 3.0 * (1.0 - a) ** 2)) / 6.0
    return jnp.where(a <= 0.5, inner, jnp.where(a <= 1.5, outer, 0.0))


def peskin4(r):
    """Peskin's 4-point kernel (cosine-free form), ``r`` in grid spacings (any shape)."""
    a = jnp.abs(r)
    inner = (3.0 - 2.0 * a + _safe_sqrt(1.0 + 4.0 * a - 4.0 * a * a)) / 8.0
    outer = (5.0 - 2.0 * a - _safe_sqrt(-7.0 + 12.0 * a - 4.0 * a * a)) / 8.0
    return jnp.where(a <= 1.0, inner, jnp.where(a <= 2.0, outer, 0.0))


# name -> (1-D function, support width in points, sum of squares)
KERNELS = {"roma3": (roma3, 3, 0.5), "peskin4": (peskin4, 4, 0.375)}


def kernel(name: str):
    """``(phi, width, sum_of_squares)`` of a kernel by name."""
    if name not in KERNELS:
        raise ValueError(f"kernel {name!r}; allowed: {', '.join(KERNELS)}")
    return KERNELS[name]
