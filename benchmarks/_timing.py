"""Timing helpers: compile time apart from steady-state time, medians over repeats."""

import statistics
import subprocess
import sys
import time
from pathlib import Path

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


def compiled(fn, *args):
    """``(compiled, args, compile_s)``: AOT-compiled ``fn`` for :func:`interleaved_marginal`, after one warm-up call."""
    t0 = time.perf_counter()
    c = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(c(*args))
    return c, args, compile_s


def interleaved_marginal(variants, rounds, short, long):
    """Per-step cost without the per-call cost. ``variants`` maps a name to ``make(n)``, which returns
    a :func:`compiled` ``n``-step scan; each round times the ``short`` and the ``long`` scan of every
    variant, one call each, interleaved; the per-step time of a round is
    ``(t_long - t_short) / (long - short)``, which removes what a call costs once (copying the carried
    state into the loop, allocating outputs, dispatch).

    Returns ``(median_step_s, ratios, median_call_s, compile_s)``: median per-step seconds of each
    variant; the median over rounds of the per-round ratios ``ratios[a][b] = step_a / step_b``; the
    median seconds of one ``long`` call (per-call cost included), for comparison; and the compile
    time of the ``long`` scan.
    """
    if long <= short:
        raise ValueError("interleaved_marginal: long must exceed short")
    made = {k: {n: make(n) for n in (short, long)} for k, make in variants.items()}
    step = {k: [] for k in variants}
    call = {k: [] for k in variants}
    for _ in range(rounds):
        for k, fns in made.items():
            t = {}
            for n, (c, args, _) in fns.items():
                t0 = time.perf_counter()
                jax.block_until_ready(c(*args))
                t[n] = time.perf_counter() - t0
            step[k].append((t[long] - t[short]) / (long - short))
            call[k].append(t[long])
    med = {k: statistics.median(v) for k, v in step.items()}
    ratios = {a: {b: statistics.median([x / y for x, y in zip(step[a], step[b])]) for b in variants} for a in variants}
    return med, ratios, {k: statistics.median(v) for k, v in call.items()}, {k: fns[long][2] for k, fns in made.items()}


ROOT = Path(__file__).resolve().parent.parent


def old_package(rev: str, where: Path) -> str:
    """Extract revision ``rev``'s ``fluidbed_jax`` into ``where`` and make it importable as ``fluidbed_old``."""
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "fluidbed_jax"], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(where)], input=tar, check=True)
    (where / "fluidbed_jax").rename(where / "fluidbed_old")
    sys.path.insert(0, str(where))
    return "fluidbed_old"
