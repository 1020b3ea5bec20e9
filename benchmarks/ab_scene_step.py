"""The step of a config's scene at two revisions of the code, side by side in one process.

    python benchmarks/ab_scene_step.py --old-rev REV [--config configs/demo.toml ...] [--steps 5] [--rounds 7]

For each config, the old revision's ``fluidbed_jax`` (extracted by ``git archive`` and imported
under another name) and the working tree's build the scene, initial state, parameters and step
from the same config; both steps are traced (their jaxprs compared as text: equal text means the
same computation, so a refactor that leaves it equal cannot change speed or results), compiled as a
``lax.scan`` of ``--steps`` steps, run from the same state (the largest difference of the final
states is printed) and timed interleaved, one call of each per round. Prints per config the
compile times, the median ms/step of each and the median of the per-round ratios old / new;
appends them to ``benchmarks/results/ab_scene_step.jsonl``.
"""

import argparse
import importlib
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
from _timing import old_package  # noqa: E402


def build(pkg: str, config: str, steps: int):
    cfgmod = importlib.import_module(pkg + ".config")
    sc = importlib.import_module(pkg + ".scene")
    cfg = cfgmod.load_config(config)
    scene = sc.scene_from_config(cfg)
    state = sc.initial_state(cfg, scene)
    params = sc.params_from_config(cfg, scene)
    step = sc.make_step(scene)
    jaxpr = str(jax.make_jaxpr(step)(state, params))
    run = jax.jit(lambda s, p: jax.lax.scan(lambda s, _: (step(s, p), None), s, None, length=steps)[0])
    t0 = time.perf_counter()
    compiled = run.lower(state, params).compile()
    return compiled, state, params, jaxpr, time.perf_counter() - t0


def _timed(f, *args):
    t0 = time.perf_counter()
    out = f(*args)
    jax.block_until_ready(out)
    return out, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old-rev", required=True)
    ap.add_argument("--config", nargs="+", default=["configs/demo.toml"])
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=7)
    a = ap.parse_args(argv)
    out_path = ROOT / "benchmarks" / "results" / "ab_scene_step.jsonl"
    with tempfile.TemporaryDirectory() as tmp:
        old = old_package(a.old_rev, Path(tmp))
        for config in a.config:
            new_c, st, pa, new_jx, new_compile = build("fluidbed_jax", config, a.steps)
            old_c, st_o, pa_o, old_jx, old_compile = build(old, config, a.steps)
            s_new, _ = _timed(new_c, st, pa)
            s_old, _ = _timed(old_c, st_o, pa_o)
            # leaves matched by their path (a field added to a state between the revisions is left out)
            named = [{jax.tree_util.keystr(k): v for k, v in jax.tree_util.tree_flatten_with_path(s)[0]} for s in (s_new, s_old)]
            common = [k for k in named[0] if k in named[1] and np.shape(named[0][k]) == np.shape(named[1][k])]
            diff = max((float(np.max(np.abs(np.asarray(named[0][k], float) - np.asarray(named[1][k], float))))
                        if np.size(named[0][k]) else 0.0) for k in common)
            only_new = sorted(set(named[0]) - set(common))
            t_new, t_old, ratio = [], [], []
            for _ in range(a.rounds):
                _, tn = _timed(new_c, st, pa)
                _, to = _timed(old_c, st_o, pa_o)
                t_new.append(tn)
                t_old.append(to)
                ratio.append(to / tn)
            row = {
                "config": config, "old_rev": a.old_rev, "steps": a.steps, "rounds": a.rounds,
                "jaxpr_equal": new_jx == old_jx, "max_state_difference": diff, "fields_not_compared": only_new,
                "compile_s": {"new": new_compile, "old": old_compile},
                "ms_per_step": {"new": 1e3 * statistics.median(t_new) / a.steps, "old": 1e3 * statistics.median(t_old) / a.steps},
                "ratio_old_over_new": statistics.median(ratio),
            }
            print(json.dumps(row))
            with open(out_path, "a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
