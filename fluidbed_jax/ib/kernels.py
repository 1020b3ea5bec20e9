"""Regularised delta functions of the immersed-boundary method.

Conventions: ``phi(r)`` is the 1-D factor with ``r`` in grid spacings; the 3-D kernel is
``delta_h(x) = phi(x/h) phi(y/h) phi(z/h) / h^3``. Every kernel here satisfies, at any shift,
``sum_j phi(r - j) = 1`` and ``sum_j (r - j) phi(r - j) = 0`` (so interpolation of a linear field is
exact and spreading conserves force and torque), and ``sum_j phi(r - j)^2 = C`` (translation
invariance of the interaction energy; C = 1/2 for Roma's 3-point kernel, 3/8 for Peskin's 4-point).

* ``roma3``: Roma, Peskin & Berger (1999), J. Comput. Phys. 153, 509; support 3 points (|r| <= 3/2).
  The kernel of Uhlmann (2005) and of the seed paper.
* ``peskin4``: Peskin (2002), Acta Numerica 11, 479, Eq. 6.27; support 4 points (|r| <= 2).

Each kernel is written once, in :data:`PIECES`, as its pieces in ``a = |r|``: expressions in ``a`` and
``sqrt``. The JAX functions below are built from them (``sqrt`` the clamped
:func:`~fluidbed_jax.safemath.safe_sqrt`, so values and gradients are finite everywhere, including the
support edges), and so is the source of the compiled host loops (:mod:`fluidbed_jax.ib.host`, ``sqrt``
of the argument clamped at 0).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..safemath import safe_sqrt as _safe_sqrt
from ..tables import KERNEL_SUPPORT

# name -> pieces ((upper bound of a = |r|, phi there), ...) in increasing a; phi = 0 beyond the last
PIECES = {
    "roma3": ((0.5, "(1.0 + sqrt(1.0 - 3.0 * a * a)) / 3.0"),
              (1.5, "(5.0 - 3.0 * a - sqrt(1.0 - 3.0 * (1.0 - a) ** 2)) / 6.0")),
    "peskin4": ((1.0, "(3.0 - 2.0 * a + sqrt(1.0 + 4.0 * a - 4.0 * a * a)) / 8.0"),
                (2.0, "(5.0 - 2.0 * a - sqrt(-7.0 + 12.0 * a - 4.0 * a * a)) / 8.0")),
}

# roma3's three weights of the window whose middle point is nearest the marker, at the offset
# r = s - middle in [-1/2, 1/2]: phi(r + 1), phi(r), phi(r - 1) of PIECES["roma3"] (the outer piece
# at a = 1 + r and 1 - r, the inner one at a = |r|), which share one square root q
ROMA3_CENTRED = ("sqrt(1.0 - 3.0 * r * r)", ("(2.0 - 3.0 * r - q) / 6.0", "(1.0 + q) / 3.0", "(2.0 + 3.0 * r - q) / 6.0"))


def _from_pieces(name: str, doc: str):
    codes = [(bound, compile(expr, f"<kernel {name}>", "eval")) for bound, expr in PIECES[name]]

    def phi(r):
        a = jnp.abs(r)
        values = [eval(code, {"sqrt": _safe_sqrt}, {"a": a}) for _, code in codes]
        inside = [a <= bound for bound, _ in codes]
        out = 0.0
        for cond, value in zip(reversed(inside), reversed(values)):
            out = jnp.where(cond, value, out)
        return out

    phi.__name__ = phi.__qualname__ = name
    phi.__doc__ = doc
    return phi


roma3 = _from_pieces("roma3", "Roma–Peskin–Berger 3-point kernel, ``r`` in grid spacings (any shape).")
peskin4 = _from_pieces("peskin4", "Peskin's 4-point kernel (cosine-free form), ``r`` in grid spacings (any shape).")

# name -> (1-D function, support width in points, sum of squares)
KERNELS = {"roma3": (roma3, KERNEL_SUPPORT["roma3"], 0.5), "peskin4": (peskin4, KERNEL_SUPPORT["peskin4"], 0.375)}
assert set(KERNELS) == set(KERNEL_SUPPORT)


def kernel(name: str):
    """``(phi, width, sum_of_squares)`` of a kernel by name."""
    if name not in KERNELS:
        raise ValueError(f"kernel {name!r}; allowed: {', '.join(KERNELS)}")
    return KERNELS[name]
