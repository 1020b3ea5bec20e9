"""Control of XLA fusion where recomputation costs more than a pass through memory."""

import jax
import jax.numpy as jnp
from jax import lax


def materialised(x, guard):
    """``x`` (an array or a pytree of arrays), computed once into memory before its consumers read it.

    XLA:CPU fuses cheap producers into their consumers and, where a consumer reads each element
    several times, recomputes the producer for every read: the spread's update tensor broadcasts each
    marker's slip over ``W^3`` window points, and the slip (with the whole interpolation behind it)
    was recomputed for each of them, and again for the sphere force and torque. ``lax.
    optimization_barrier`` does not stop it (XLA:CPU removes barriers before fusion); XLA never fuses
    across a conditional, so the values pass through one. ``guard`` must be true (here a window
    corner, never negative: corners are clipped or wrapped into the padded field); the other branch
    exists only so that the conditional is not simplified away. Measured with
    ``benchmarks/bed_step.py`` (the bed step against the same step without it, in one process).

    The fluid step passes its predicted velocity through it too: otherwise XLA recomputes the
    predictor (convection, pressure gradient and boundary selects) inside both the divergence and
    the projection's correction.
    """
    return lax.cond(guard, lambda v: v, lambda v: jax.tree_util.tree_map(jnp.zeros_like, v), x)
