"""Memory and time of reverse-mode gradients against the number of steps, with and without the
segmented recomputation of :mod:`fluidbed_jax.sensitivity`.

    python benchmarks/gradient_memory.py [--steps 100 1000 10000] [--case tg|bed] [--run-up-to 1000]

For each step count and each memory strategy (``store``: every step's state kept for the backward
pass; ``segments``: ``jax.checkpoint`` per segment of about sqrt(steps) steps; ``recursive``:
diffrax's ``RecursiveCheckpointAdjoint`` driving the same steps, its default number of
checkpoints) the gradient
function ``jax.jit(jax.value_and_grad(f))`` is compiled and XLA's buffer assignment is read
(``compiled.memory_analysis()``: temporary bytes = the peak working memory beyond arguments and
outputs); the forward-mode ``jvp`` (no stored states) beside it. Runs are timed (compile apart)
for step counts up to ``--run-up-to``. The cases: ``tg``, the decaying Taylor-Green vortex on
16 x 16 x 2 cells (float64); ``bed``, the one-sphere bed of tests/test_sensitivity.py.
Appends rows to benchmarks/results/gradient_memory.jsonl.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import fluidbed_jax as fb  # noqa: E402
from fluidbed_jax.sensitivity import make_objective  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, nargs="+", default=[100, 1000, 10000])
    ap.add_argument("--case", choices=("tg", "bed"), default="tg")
    ap.add_argument("--run-up-to", type=int, default=1000)
    ap.add_argument("--strategies", nargs="+", choices=("store", "segments", "recursive", "forward"),
                    default=["store", "segments", "recursive", "forward"])
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per point (median reported)")
    a = ap.parse_args(argv)
    from test_sensitivity import BED, TG

    base, objective, key = (TG, "kinetic_energy", "fluid.viscosity") if a.case == "tg" else (BED, "particle_mean_force_z", "particles.density")
    out = ROOT / "benchmarks" / "results" / "gradient_memory.jsonl"
    for n in a.steps:
        cfg = fb.load_config({**base, "run": {**base["run"], "steps": n, "chunk": n}})
        for strategy in a.strategies:
            segment = None if strategy == "segments" else 0
            f, theta = make_objective(cfg, objective, [key], segment=segment,
                                      checkpointing="recursive" if strategy == "recursive" else "segments")
            theta = {k: jnp.asarray(v, jnp.float64) for k, v in theta.items()}
            if strategy == "forward":
                fn = jax.jit(lambda th: jax.jvp(f, (th,), ({key: jnp.ones((), jnp.float64)},)))
            else:
                fn = jax.jit(jax.value_and_grad(f))
            t0 = time.perf_counter()
            compiled = fn.lower(theta).compile()
            compile_s = time.perf_counter() - t0
            mem = compiled.memory_analysis()
            row = {"case": a.case, "steps": n, "strategy": strategy, "compile_s": compile_s,
                   "temp_MB": mem.temp_size_in_bytes / 1e6 if mem is not None else None}
            if n <= a.run_up_to:
                jax.block_until_ready(compiled(theta))
                times = []
                for _ in range(a.repeats):
                    t0 = time.perf_counter()
                    jax.block_until_ready(compiled(theta))
                    times.append(time.perf_counter() - t0)
                row["run_s"] = float(np.median(times))
            print(json.dumps(row), flush=True)
            with open(out, "a") as fh:
                fh.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
