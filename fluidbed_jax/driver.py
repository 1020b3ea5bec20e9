"""The one chunked-scan driver: ``n`` steps of any model as one compiled ``lax.scan``.

Runs (:mod:`fluidbed_jax.simulate`), the validation cases (:mod:`fluidbed_jax.cases`), ensembles and
the packing protocol all advance their states with :func:`rollout` or :func:`final`, so a change to
how steps are chained is made once. (The gradients of :mod:`fluidbed_jax.sensitivity` nest their own
scans, a ``jax.checkpoint`` per segment, with a running weighted sum instead of stacked outputs.)

A step may carry another form of its state through the scan than the one it is given and returns
(:func:`carried_state`): the bed on a device split keeps its marker forces on the device table inside
a chunk, and per marker between chunks (:mod:`fluidbed_jax.ib.split`).
"""

from __future__ import annotations

from typing import Callable

import jax


def carried_state(step: Callable, enter: Callable, leave: Callable) -> Callable:
    """``step`` marked with the conversions of its scan carry: ``enter(state, params) -> carry``
    before the first step, ``leave(carry, params) -> state`` after the last. ``step`` takes and
    returns the carry, and given a state it converts on its own (one step by itself)."""
    step.enter, step.leave = enter, leave
    return step


def carry_conversions(step: Callable):
    """``(enter, leave)`` of a step marked by :func:`carried_state`, else identities."""
    same = lambda state, params: state  # noqa: E731
    return getattr(step, "enter", same), getattr(step, "leave", same)


def rollout(step: Callable, n: int, observe: Callable | None = None):
    """``(state, params) -> (state, observations)`` advancing ``n`` steps (static) of ``step``.

    Args:
        step: pure ``(state, params) -> state``.
        n: steps per call (static: a different ``n`` is a different compiled function).
        observe: optional pure ``state -> pytree`` evaluated after every step (on the scan's
            carry: for a step of :func:`carried_state`, the converted state); its results are
            stacked along a new leading axis of length ``n``. ``None``: observations are ``None``.

    Returns:
        The un-jitted function; wrap it in :func:`jax.jit` (or differentiate or vmap it first).
    """

    enter, leave = carry_conversions(step)

    def run(state, params):
        def body(s, _):
            s = step(s, params)
            return s, None if observe is None else observe(s)

        carry, obs = jax.lax.scan(body, enter(state, params), None, length=n)
        return leave(carry, params), obs

    return run


def final(step: Callable, n: int):
    """``(state, params) -> state`` after ``n`` steps: :func:`rollout` without observations."""
    run = rollout(step, n)
    return lambda state, params: run(state, params)[0]
