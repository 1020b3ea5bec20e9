"""Communication of the step split over devices (``run.devices``): the collectives of the compiled
step and the bytes each device receives per step.

The step is compiled (not run) for P virtual CPU devices; XLA's partitioner inserts the same
collectives on GPUs, so the byte counts carry over (their cost does not). Per collective, the bytes
a device receives: all-gather and all-to-all (P-1)/P of the result, all-reduce 2 (P-1)/P of it (ring),
reduce-scatter (P-1) times the result, collective-permute the result. Collectives inside a loop are
counted per iteration times the loop's trip count when XLA records it.

    python benchmarks/sharding.py --devices 2 4 --json benchmarks/results/sharding_d6.5.json
    python benchmarks/sharding.py --config configs/paper_bed.toml --devices 2 4   # the paper's d/10 bed
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time


def _parse_args():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/paper_bed_d6.5.toml")
    ap.add_argument("--devices", type=int, nargs="+", default=[2, 4])
    ap.add_argument("--axis", default="x", choices=["x", "y"])
    ap.add_argument("--cells", type=int, nargs=3, default=None, help="override domain.cells (e.g. the d/10 grid)")
    ap.add_argument("--json", default=None)
    return ap.parse_args()


ARGS = _parse_args() if __name__ == "__main__" else None
if ARGS is not None:
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={max(ARGS.devices)} " + os.environ.get("XLA_FLAGS", "")

import jax  # noqa: E402
import numpy as np  # noqa: E402

_DT_BYTES = {"f64": 8, "f32": 4, "s32": 4, "u32": 4, "pred": 1, "f16": 2, "bf16": 2, "s64": 8, "u8": 1, "s8": 1}
_KINDS = ("all-to-all", "all-gather", "all-reduce", "reduce-scatter", "collective-permute")
_INSTR = re.compile(r"^\s*(?:ROOT\s+)?%(\S+)\s*=\s*(.+?)\s+(" + "|".join(_KINDS) + r")(?:-start)?\(")
_SHAPE = re.compile(r"(\w+)\[([\d,]*)\]")


def _bytes(shape_text: str) -> int:
    total = 0
    for dt, dims in _SHAPE.findall(shape_text):
        n = int(np.prod([int(d) for d in dims.split(",") if d])) if dims else 1
        total += n * _DT_BYTES.get(dt, 4)
    return total


def collectives(hlo: str, P: int) -> dict:
    """Per collective kind: count, bytes received per device per step (loops times trip count) and
    each collective's result size in bytes (``sizes``)."""
    comp = None
    per_comp: dict[str, list] = {}
    trips: dict[str, int] = {}
    for line in hlo.splitlines():
        head = re.match(r"^(?:ENTRY\s+)?%(\S+)\s*\(.*\{\s*$", line)
        if head:
            comp = head.group(1)
            continue
        m = _INSTR.match(line)
        if m and comp is not None:
            per_comp.setdefault(comp, []).append((m.group(3), _bytes(m.group(2))))
        w = re.search(r"while\(.*body=%(\S+?)[,\s]", line)
        if w:
            t = re.search(r'"known_trip_count":\{"n":"(\d+)"\}', line)
            trips[w.group(1)] = int(t.group(1)) if t else 1
    factor = {"all-gather": (P - 1) / P, "all-to-all": (P - 1) / P, "all-reduce": 2 * (P - 1) / P,
              "reduce-scatter": P - 1, "collective-permute": 1.0}
    out = {k: {"count": 0, "bytes": 0.0, "sizes": []} for k in _KINDS}
    in_loops = 0
    for name, items in per_comp.items():
        mult = trips.get(name, 1)
        for kind, b in items:
            out[kind]["count"] += mult
            out[kind]["bytes"] += mult * factor[kind] * b
            out[kind]["sizes"] += [b] * mult
            in_loops += mult if name in trips else 0
    out["in_loops"] = in_loops
    return out


def compile_step(scene, state, params):
    """The compiled step of ``scene`` as a run's scan repeats it: on the carry of the step's
    conversions (:func:`fluidbed_jax.driver.carried_state`; the bed on a device split keeps its marker
    forces on the device tables inside a chunk), so that the once-per-chunk conversions are not
    counted as a step's."""
    from fluidbed_jax.driver import carry_conversions
    from fluidbed_jax.scene import make_step

    step = make_step(scene)
    enter, _ = carry_conversions(step)
    carry = jax.jit(enter)(state, params)
    return jax.jit(step).lower(carry, params).compile()


def main() -> int:
    from fluidbed_jax.config import load_config
    from fluidbed_jax.scene import initial_state, params_from_config, scene_from_config

    args = ARGS
    cfg = load_config(args.config)
    changes = {"particles.init": "lattice", "particles.positions_file": "", "particles.region": [0.0] * 6, "particles.lattice_spacing": 1.02}  # shapes only
    if args.cells:
        changes["domain.cells"] = list(args.cells)
    cfg = cfg.replace(changes)
    n_cells = int(np.prod(cfg.domain.cells))
    bytes_per_field = n_cells * (8 if cfg.run.precision == "float64" else 4)
    rows = []
    for P in args.devices:
        c = cfg.replace({"run.devices": P, "run.shard_axis": args.axis})
        scene = scene_from_config(c)
        state = initial_state(c, scene)
        params = params_from_config(c, scene)
        t0 = time.perf_counter()
        hlo = compile_step(scene, state, params).as_text()
        compile_s = time.perf_counter() - t0
        col = collectives(hlo, P)
        total = sum(v["bytes"] for k, v in col.items() if k in _KINDS)
        row = {"devices": P, "axis": args.axis, "cells": list(cfg.domain.cells), "spheres": cfg.particles.count,
               "precision": cfg.run.precision, "compile_s": round(compile_s, 1),
               "received_bytes_per_device_per_step": total, "in_fields_of_one_device": total / (bytes_per_field / P),
               "collectives": col}
        rows.append(row)
        print(f"P = {P}: {total / 1e6:.2f} MB received per device per step "
              f"({row['in_fields_of_one_device']:.2f} x one device's share of a scalar field); compile {compile_s:.1f} s")
        for k in _KINDS:
            if col[k]["count"]:
                print(f"   {k:20s} {col[k]['count']:4d}  {col[k]['bytes'] / 1e6:8.2f} MB")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"config": args.config, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
