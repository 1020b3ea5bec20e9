"""Members per second: an ensemble vmapped in one compiled call against the same members one at a time.

    python benchmarks/ensemble.py [--config configs/cpu_bed_cfddem.toml] [--members 1 4 8] [--steps 200] [--repeats 3]

The members differ in ``boundary.inflow_velocity`` (0.45 ... 0.55 m/s, shapes equal). For each
member count M: the vmapped chunk of ``--steps`` steps over M stacked members
(:func:`fluidbed_jax.ensemble.ensemble_chunk`), and the single-member chunk called M times, both
compiled before timing; medians over ``--repeats``; member-steps per second of each and their ratio.
Appends rows to benchmarks/results/ensemble.jsonl.
"""

import argparse
import json
import statistics
import time
from pathlib import Path

import jax
import numpy as np

from fluidbed_jax.config import load_config
from fluidbed_jax.ensemble import ensemble_chunk, member_inputs

ROOT = Path(__file__).resolve().parent.parent


def _median_time(f, *args, repeats):
    jax.block_until_ready(f(*args))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/cpu_bed_cfddem.toml")
    ap.add_argument("--members", type=int, nargs="+", default=[1, 4, 8])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    cfg = load_config(a.config)
    out = ROOT / "benchmarks" / "results" / "ensemble.jsonl"
    for m in a.members:
        u0 = list(np.linspace(0.45, 0.55, m)) if m > 1 else [0.5]
        scene, states, params = member_inputs(cfg, {"boundary.inflow_velocity": u0})
        chunk = ensemble_chunk(scene, a.steps)
        t_vmap = _median_time(chunk, states, params, repeats=a.repeats)
        one = [jax.tree.map(lambda x: x[i:i + 1], (states, params)) for i in range(m)]

        def sequential():
            return [chunk(s, p) for s, p in one]

        t_seq = _median_time(sequential, repeats=a.repeats)
        row = {"config": a.config, "members": m, "steps": a.steps, "vmapped_s": t_vmap, "one_at_a_time_s": t_seq,
               "member_steps_per_s": {"vmapped": m * a.steps / t_vmap, "one_at_a_time": m * a.steps / t_seq},
               "speedup": t_seq / t_vmap}
        print(json.dumps(row), flush=True)
        with open(out, "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
