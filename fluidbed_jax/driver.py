"""The one chunked-scan driver: ``n`` steps of any model as one compiled ``lax.scan``.

Runs (:mod:`fluidbed_jax.simulate`), the validation cases (:mod:`fluidbed_jax.cases`), ensembles and
the packing protocol all advance their states with :func:`rollout` or :func:`final`, so a change to
how steps are chained is made once. (The gradients of :mod:`fluidbed_jax.sensitivity` nest their own
scans, a ``jax.checkpoint`` per segment, with a running weighted sum instead of stacked outputs.)
"""

from __future__ import annotations

from typing import Callable

import jax


def rollout(step: Callable, n: int, observe: Callable | None = None):
    """``(state, params) -> (state, observations)`` advancing ``n`` steps (static) of ``step``.

    Args:
        step: pure ``(state, params) -> state``.
        n: steps per call (static: a different ``n`` is a different compiled function).
        observe: optional pure ``state -> pytree`` evaluated after every step; its results are
            stacked along a new leading axis of length ``n``. ``None``: observations are ``None``.

    Returns:
        The un-jitted function; wrap it in :func:`jax.jit` (or differentiate or vmap it first).
    """

    def run(state, params):
        def body(s, _):
            s = step(s, params)
            return s, None if observe is None else observe(s)

        return jax.lax.scan(body, state, None, length=n)

    return run


def final(step: Callable, n: int):
    """``(state, params) -> state`` after ``n`` steps: :func:`rollout` without observations."""
    run = rollout(step, n)
    return lambda state, params: run(state, params)[0]
