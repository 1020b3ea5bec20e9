"""Side-by-side speed of the fluid step at two revisions of the code, in one process.

    python benchmarks/ab_fluid_step.py --old-rev 5a1b0d3 [--grid 96,36,272] [--precision float64] [--rounds 15]
                                       [--new-poisson auto|dense|dct-fft]

The old revision's ``fluidbed_jax`` is extracted by ``git archive`` into a temporary directory and
imported under another package name; both steps (the paper's boundaries, explicit AB2, dense
pressure solve unless ``--new-poisson`` names another for the working tree, random initial velocity) are compiled as ``lax.scan`` of ``--steps`` steps and timed
interleaved, one call of each per round, so that the machine's load drifts over both alike. Prints the
largest field difference after the scan (the changes are meant to be round-off only), the medians,
and the median of the per-round ratios old / new.
"""

import argparse
import importlib
import statistics
import sys
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
from _timing import old_package  # noqa: E402


BED_BC = (("wall", "wall"), ("wall", "wall"), ("inflow", "outflow"))


def build(pkg, shape, dtype, steps, poisson=None):
    S = importlib.import_module(pkg + ".fluid.step")
    G = importlib.import_module(pkg + ".grid")
    h = 1.0 / 6500
    g = G.Grid(shape, tuple(k * h for k in shape), BED_BC)
    params = S.FluidParams(*(jnp.asarray(x, dtype) for x in (1.2, 1.8e-5, 1e-5, np.zeros(3), 0.5)))
    rng = np.random.default_rng(0)
    st = S.zero_state(g, dtype)
    st = type(st)(vel=tuple(jnp.asarray(0.1 * rng.standard_normal(u.shape), dtype) for u in st.vel), p=st.p,
                  tendency=st.tendency, time=st.time, step=st.step)
    step = S.make_fluid_step(g, dtype) if poisson is None else S.make_fluid_step(g, dtype, poisson=poisson)
    f = jax.jit(lambda s, p: jax.lax.scan(lambda s, _: (step(s, p), None), s, None, length=steps)[0])
    return f.lower(st, params).compile(), (st, params)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old-rev", required=True, help="git revision of the reference code")
    ap.add_argument("--grid", default="96,36,272")
    ap.add_argument("--precision", choices=("float32", "float64"), default="float64")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--new-poisson", default=None,
                    help="pressure method of the working tree's step (default: make_fluid_step's default, 'dense'); "
                         "'auto' = what numerics.poisson = 'auto' picks for the grid")
    a = ap.parse_args(argv)
    shape = tuple(int(s) for s in a.grid.split(","))
    dtype = jnp.float64 if a.precision == "float64" else jnp.float32
    with tempfile.TemporaryDirectory() as tmp:
        old_pkg = old_package(a.old_rev, Path(tmp))
        poisson = a.new_poisson
        if poisson == "auto":
            from fluidbed_jax.fluid.poisson import default_poisson_method
            from fluidbed_jax.grid import Grid

            poisson = default_poisson_method(Grid(shape, tuple(float(k) for k in shape), BED_BC))
        variants = {"new": build("fluidbed_jax", shape, dtype, a.steps, poisson), "old": build(old_pkg, shape, dtype, a.steps)}
    out = {k: c(*args) for k, (c, args) in variants.items()}
    diff = max(float(np.abs(np.asarray(x) - np.asarray(y)).max())
               for x, y in zip(out["new"].vel + (out["new"].p,), out["old"].vel + (out["old"].p,)))
    runs = {k: [] for k in variants}
    for _ in range(a.rounds):
        for k, (c, args) in variants.items():
            t0 = time.perf_counter()
            jax.block_until_ready(c(*args))
            runs[k].append((time.perf_counter() - t0) / a.steps * 1e3)
    print(f"{a.grid} {a.precision}, new pressure method {poisson or 'dense'}, {a.steps}-step scans, {a.rounds} interleaved rounds; max field difference {diff:.3g}")
    for k, v in runs.items():
        print(f"  {k} ({'working tree' if k == 'new' else a.old_rev}): median {statistics.median(v):.1f} ms/step, min {min(v):.1f}")
    ratio = statistics.median([o / n for o, n in zip(runs["old"], runs["new"])])
    print(f"  old / new: median of per-round ratios x{ratio:.3f}, ratio of medians x{statistics.median(runs['old']) / statistics.median(runs['new']):.3f}")


if __name__ == "__main__":
    main()
