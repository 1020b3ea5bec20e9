"""The collision resolver's substep-loop buckets: step time from a run's checkpoint, side by side.

    python benchmarks/contact_buckets.py RUN.h5 [--steps 20] [--rounds 5] [--variants 4:2 2:3 2:4]

Each variant ``RATIO:BUCKETS`` compiles the run's step (its model: DNS or CFD-DEM) with the substep
loop at ``BUCKETS`` static sizes shrinking by ``RATIO`` (full, 1/RATIO, 1/RATIO^2, ...); each step
runs the smallest that holds its close pairs. All variants start from the run's checkpoint (its
contact count is printed), are compiled before timing, checked bitwise against the first, and
timed in interleaved rounds of ``--steps``-step scans; medians. Appends a row to
benchmarks/results/contact_buckets.jsonl.
"""

import argparse
import dataclasses
import json
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp

import fluidbed_jax.particles.resolver as resolver
from fluidbed_jax.simulate import checkpoint_state, compiled_chunk

OUT = Path(__file__).resolve().parent / "results" / "contact_buckets.jsonl"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="run file with a checkpoint")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--variants", nargs="+", default=["4:2", "2:3", "2:4"], help="RATIO:BUCKETS, the first is the reference")
    a = ap.parse_args(argv)
    cfg, scene, state, params = checkpoint_state(a.run, with_params=True)
    ps = scene.particles
    contacts = [int(x) for x in state.particles.contacts]
    print(f"{a.run}: capacities {ps.max_contacts} pairs, {ps.max_wall_contacts} wall; close now {contacts}", flush=True)
    default_ratio = resolver.BUCKET_RATIO
    built = {}
    try:
        for v in a.variants:
            ratio, buckets = float(v.split(":")[0]), int(v.split(":")[1])
            resolver.BUCKET_RATIO = ratio  # read when the step is traced, i.e. at the first call below
            sc = dataclasses.replace(scene, particles=dataclasses.replace(ps, loop_buckets=buckets))
            f = compiled_chunk(sc, a.steps)
            t0 = time.perf_counter()
            out = jax.block_until_ready(f(state, params))
            built[v] = (f, out, time.perf_counter() - t0)
    finally:
        resolver.BUCKET_RATIO = default_ratio
    ref = built[a.variants[0]][1]
    times = {v: [] for v in built}
    for _ in range(a.rounds):
        for v, (f, _, _) in built.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(state, params))
            times[v].append((time.perf_counter() - t0) / a.steps * 1e3)
    base = statistics.median(times[a.variants[0]])
    rows = {}
    for v, (f, out, first) in built.items():
        eq = all(bool(jnp.array_equal(x, y)) for x, y in zip(jax.tree.leaves(out), jax.tree.leaves(ref)))
        med = statistics.median(times[v])
        rows[v] = {"ms_per_step": med, "speedup": base / med, "bitwise_equal": eq, "first_call_s": first, "rounds_ms": times[v]}
        print(f"{v}: {med:.1f} ms/step, x{base / med:.2f}, bitwise equal {eq}, first call {first:.0f} s", flush=True)
    OUT.parent.mkdir(exist_ok=True)
    with OUT.open("a") as fh:
        fh.write(json.dumps({"run": a.run, "steps": a.steps, "rounds": a.rounds, "contacts": contacts,
                             "capacities": [ps.max_contacts, ps.max_wall_contacts], "variants": rows}) + "\n")


if __name__ == "__main__":
    main()
