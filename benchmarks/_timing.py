"""Timing helpers: compile time apart from steady-state time, medians over repeats."""

import statistics
import time

import jax


def time_jitted(fn, *args, repeats=5):
    """Return (compile_s, median_run_s, all_runs) of a jitted function; compile via AOT lower/compile."""
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))  # warm-up
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    return compile_s, statistics.median(runs), runs


def copy_bandwidth(shape, dtype, repeats=9):
    """Measured bytes/s of reading and writing one field (x -> x * 1.0001)."""
    import jax.numpy as jnp

    x = jnp.ones(shape, dtype)
    f = jax.jit(lambda a: a * jnp.asarray(1.0001, dtype))
    _, t, _ = time_jitted(f, x, repeats=repeats)
    return 2 * x.size * x.dtype.itemsize / t
