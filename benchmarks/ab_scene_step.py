"""The step of a config's scene at two revisions of the code, side by side in one process.

    python benchmarks/ab_scene_step.py --old-rev REV [--config configs/demo.toml ...] [--steps 5] [--rounds 7]
        [--rename OLD=NEW ...]

For each config, the old revision's ``fluidbed_jax`` (extracted by ``git archive`` and imported
under another name) and the working tree's build the scene, initial state, parameters and step
from the same config; both steps are traced (their jaxprs compared as text: equal text means the
same computation, so a refactor that leaves it equal cannot change speed or results), compiled as a
``lax.scan`` of ``--steps`` steps, run from the same state and timed interleaved, one call of each
per round. The final states are compared field by field, matched through the checkpoint name map
(:attr:`fluidbed_jax.models.AbstractModel.checkpoint_fields`): a revision with the map names its
fields by it; an older one names them by key path, which the working tree's map translates as a
restart of its checkpoint would (:func:`fluidbed_jax.models.key_path_names`). Leaves outside the
map (a model's derived fields) are matched by key path, prefixed ``derived:``; ``--rename
OLD=NEW`` matches any other pair, the names as printed. Every field must be matched, of the same
shape and dtype, and bitwise equal. Prints per
config the compile times, the median ms/step of each, the median and the quartiles of the
per-round ratios old / new, and the comparison; appends them to
``benchmarks/results/ab_scene_step.jsonl``. Exit status 1 when a field is unmatched or differs.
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


def named_fields(state, pkg: str = "fluidbed_jax") -> dict:
    """Every leaf of a state by its checkpoint name (see the module's docstring), as numpy arrays."""
    from fluidbed_jax import models as new_models

    leaves = jax.tree_util.tree_flatten_with_path(state)[0]
    by_path = {jax.tree_util.keystr(k, simple=True, separator="_"): np.asarray(v) for k, v in leaves}
    try:
        models = importlib.import_module(pkg + ".models")
    except ModuleNotFoundError:
        models = None
    if _kind_of(state) is None:  # a plain pytree: its key paths
        return by_path
    if models is not None and hasattr(models, "checkpoint_arrays"):
        model = models.model_of_state(state)
        named = {k: np.asarray(v) for k, v in models.checkpoint_arrays(model, state).items()}
        # the leaves the map does not store, found by position (their key paths may have moved)
        numbered = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(state), list(range(len(leaves))))
        stored = {get(numbered) for get in model.checkpoint_fields.values()}
        paths = list(by_path)
        named.update({"derived:" + paths[i]: by_path[paths[i]] for i in range(len(paths)) if i not in stored})
        return named
    legacy = new_models.key_path_names(new_models.MODELS[_kind_of(state)])  # key paths, translated by today's map
    named = {legacy[k]: v for k, v in by_path.items() if k in legacy}
    named.update({"derived:" + k: v for k, v in by_path.items() if k not in legacy})
    return named


def _kind_of(state) -> str | None:
    """The working tree's model name for a state of either revision (by its class name), or ``None``."""
    from fluidbed_jax import models as new_models

    for m in new_models.MODELS.values():
        if m.state_type.__name__ == type(state).__name__:
            return m.name
    return None


def compare_states(new, old, rename: dict, old_pkg: str = "fluidbed_jax") -> dict:
    """Field-by-field comparison of two final states: ``unmatched`` (names of either state without a
    partner, after ``rename`` maps old names to new ones), ``mismatched`` (shape or dtype), and per
    matched field whether it is bitwise equal and its largest absolute difference."""
    named = [named_fields(new), named_fields(old, old_pkg)]
    unknown = sorted(set(rename) - set(named[1]))
    if unknown:
        raise ValueError(f"--rename {unknown}: not field names of the old state (they are {sorted(named[1])})")
    old_named = {rename.get(k, k): v for k, v in named[1].items()}
    # two old fields renamed onto one path: neither is matched
    clash = {k for k in old_named if sum(rename.get(o, o) == k for o in named[1]) > 1}
    unmatched = sorted((set(named[0]) ^ set(old_named)) | clash)
    mismatched, differ, diff = [], [], 0.0
    for k in sorted((set(named[0]) & set(old_named)) - clash):
        a, b = named[0][k], old_named[k]
        if a.shape != b.shape or a.dtype != b.dtype:
            mismatched.append(f"{k}: {a.dtype}{list(a.shape)} against {b.dtype}{list(b.shape)}")
            continue
        if not np.array_equal(a, b, equal_nan=True):
            differ.append(k)
            if a.size and np.issubdtype(a.dtype, np.number):
                d = np.abs(a.astype(float) - b.astype(float))
                diff = max(diff, float(np.max(np.where(a == b, 0.0, np.where(np.isnan(d), np.inf, d)))))
    return {"compared": len((set(named[0]) & set(old_named)) - clash) - len(mismatched), "unmatched": unmatched,
            "mismatched": mismatched, "not_bitwise_equal": differ, "max_state_difference": diff,
            "ok": not (unmatched or mismatched or differ)}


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
    ap.add_argument("--rename", nargs="+", default=[], metavar="OLD=NEW",
                    help="a state field's name at the old revision and at the new one")
    a = ap.parse_args(argv)
    try:
        rename = dict(item.split("=", 1) for item in a.rename)
    except ValueError:
        ap.error(f"--rename {a.rename}: each item is OLD=NEW")
    if len(set(rename.values())) != len(rename):
        ap.error(f"--rename {a.rename}: two old paths renamed onto one new path")
    ok = True
    out_path = ROOT / "benchmarks" / "results" / "ab_scene_step.jsonl"
    with tempfile.TemporaryDirectory() as tmp:
        old = old_package(a.old_rev, Path(tmp))
        for config in a.config:
            new_c, st, pa, new_jx, new_compile = build("fluidbed_jax", config, a.steps)
            old_c, st_o, pa_o, old_jx, old_compile = build(old, config, a.steps)
            s_new, _ = _timed(new_c, st, pa)
            s_old, _ = _timed(old_c, st_o, pa_o)
            cmp = compare_states(s_new, s_old, rename, old)
            ok &= cmp["ok"]
            t_new, t_old, ratio = [], [], []
            for _ in range(a.rounds):
                _, tn = _timed(new_c, st, pa)
                _, to = _timed(old_c, st_o, pa_o)
                t_new.append(tn)
                t_old.append(to)
                ratio.append(to / tn)
            row = {
                "config": config, "old_rev": a.old_rev, "steps": a.steps, "rounds": a.rounds,
                "jaxpr_equal": new_jx == old_jx, "states": cmp,
                "compile_s": {"new": new_compile, "old": old_compile},
                "ms_per_step": {"new": 1e3 * statistics.median(t_new) / a.steps, "old": 1e3 * statistics.median(t_old) / a.steps},
                "ratio_old_over_new": statistics.median(ratio),
                "ratio_quartiles": [float(q) for q in np.percentile(ratio, [25, 75])],
            }
            print(json.dumps(row))
            with open(out_path, "a") as f:
                f.write(json.dumps(row) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
