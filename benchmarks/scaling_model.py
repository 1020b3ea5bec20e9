"""A scaling model, on paper, of the paper's bed x 50 (1e5 resolved spheres, d/10) on 8-64 GPUs.

``measure`` compiles (does not run) the step of the paper's bed at d/10 (``configs/paper_bed.toml``
with the converged default: carried scheme, one pass) on the CPU and records what the model needs:

* XLA's cost analysis of the one-device step (bytes accessed, flops), with the 2000 spheres and
  with none (gas only, same grid): the spheres' share is the difference;
* the marker count per sphere;
* the collectives of the step split over 2 and 4 devices (``benchmarks/sharding.py``'s count):
  their number and the bytes a device receives, split into the per-sphere reductions (all-reduces),
  the neighbours' table rows of carried marker forces and the rest (halos, transposes); the most
  spheres a device's table lists (:mod:`fluidbed_jax.ib.split`) and the table's capacity;
* the split step's bytes per device against the sphere count at a fixed table capacity (the work
  every device repeats for every sphere) and against the capacity (per sphere a device works on).

The step is compiled as a run's scan repeats it, on its carry (``benchmarks/sharding.py``'s
``compile_step``): the marker forces on the device tables, converted per marker once per chunk. A
single compiled step still returns the fields to the host's layout, so a staggered component whose
faces the devices do not divide is gathered whole at its exit; inside a run's chunk it stays split,
and the gather happens once per chunk: the model counts it so.

``model`` turns them into strong- and weak-scaling tables under the assumptions it prints
(HBM and link bandwidths, latencies, efficiency), for slabs along the bed's widened axis:

    python benchmarks/scaling_model.py measure --json benchmarks/results/scaling_model.json
    python benchmarks/scaling_model.py model --json benchmarks/results/scaling_model.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# --- assumptions (published figures; the model's inputs besides the measured counts) ---------
HBM_BYTES_PER_S = 3.35e12  # H100 SXM, HBM3
EFFICIENCY = 0.5  # fraction of the HBM bandwidth a memory-bound XLA step reaches
NVLINK_BYTES_PER_S = 450e9  # NVLink 4, per GPU and direction (8 GPUs of one node)
IB_BYTES_PER_S = 50e9  # InfiniBand NDR 400 Gb/s, one port per GPU (between nodes)
NVLINK_LATENCY_S = 10e-6  # one collective inside a node (NCCL, small messages)
IB_LATENCY_S = 25e-6  # one collective across nodes
GPUS_PER_NODE = 8
CAPACITY_FACTOR = 1.5  # fluidbed_jax.ib.split.auto_capacity: 1.5 x the most spheres a device holds, + 4
SCALE = 50  # the paper's bed x 50: 1e5 spheres, the box 50 times as wide along the split axis x


def _compile(c, scene=None):
    """The compiled step of config ``c`` (its scene unless ``scene`` is given) and its bytes accessed."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from sharding import compile_step

    from fluidbed_jax.scene import initial_state, params_from_config, scene_from_config

    scene = scene or scene_from_config(c)
    exe = compile_step(scene, initial_state(c, scene), params_from_config(c, scene))
    cost = exe.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return exe, cost


def measure(out: Path, parts=("cost", "split", "slopes")) -> None:
    os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from sharding import collectives

    from fluidbed_jax.config import load_config
    from fluidbed_jax.ib.markers import auto_marker_count
    from fluidbed_jax.scene import initial_state, scene_from_config

    cfg = load_config(ROOT / "configs" / "paper_bed.toml").replace({
        "particles.init": "lattice", "particles.positions_file": "", "particles.region": [0.0] * 6,
        "particles.lattice_spacing": 1.02, "ib.iterations": 1, "ib.scheme": "carried"})
    rec = {"config": "configs/paper_bed.toml", "cells": list(cfg.domain.cells), "spheres": cfg.particles.count,
           "precision": cfg.run.precision, "markers_per_sphere": int(cfg.ib.markers or auto_marker_count(
               cfg.particles.diameter / 2, cfg.domain.size[0] / cfg.domain.cells[0], cfg.ib.retraction))}

    if out.exists():  # the parts measured before are kept
        rec = {**json.loads(out.read_text()), **rec}
    # the spheres' bytes from two sphere counts: the slope is per sphere, the rest (spreading into
    # whole force fields, the window sums' fields) scales with the cells
    variants = (("bed", cfg), ("gas", cfg.replace({"particles.count": 0})),
                ("bed_half", cfg.replace({"particles.count": cfg.particles.count // 2})))
    for name, c in variants if "cost" in parts else ():
        if name in rec:
            continue
        cost = _compile(c)[1]
        rec[name] = {"bytes_accessed": float(cost.get("bytes accessed", float("nan"))), "flops": float(cost.get("flops", float("nan"))),
                     "spheres": c.particles.count}
        print(name, rec[name], flush=True)
        out.write_text(json.dumps(rec, indent=1))
    if "slopes" in parts:
        _slopes(cfg, rec, out)
    if "split" not in parts:
        return
    from fluidbed_jax.ib.split import device_table
    from fluidbed_jax.scene import particles_of

    rec["split"] = []
    for P in (2, 4):
        c = cfg.replace({"run.devices": P})
        scene = scene_from_config(c)
        exe, cost = _compile(c, scene)
        col = collectives(exe.as_text(), P)
        # the spheres each device works on (fluidbed_jax.ib.split) at the start
        pos = particles_of(initial_state(c, scene))[0]
        table = device_table(pos, scene.grid, scene.shard_axis, P, scene.ib.kernel, scene.particles.radius_max, scene.particles.n)
        rec["split"].append({"devices": P, "collectives": col, "bytes_accessed": float(cost.get("bytes accessed", float("nan"))),
                             "device_spheres_max": int(max(table.count)), "capacity": scene.particles.device_spheres})
        print(P, {k: v for k, v in col.items() if isinstance(v, dict) and v["count"]}, rec["split"][-1]["bytes_accessed"],
              rec["split"][-1]["device_spheres_max"], flush=True)
    out.write_text(json.dumps(rec, indent=1))


def _slopes(cfg, rec, out: Path) -> None:
    """The split step's per-device bytes against the sphere count at a fixed table capacity (what
    every device does per sphere) and against the capacity at a fixed count (per table slot), at
    P = 2: ``split_slopes`` of the record."""
    import dataclasses

    from fluidbed_jax.scene import scene_from_config

    n = cfg.particles.count
    points = {}
    for count, cap in ((n, n // 2), (n // 2, n // 2), (n, n)):
        c = cfg.replace({"run.devices": 2, "particles.count": count})
        scene = scene_from_config(c)
        scene = dataclasses.replace(scene, particles=dataclasses.replace(scene.particles, device_spheres=cap))
        cost = _compile(c, scene)[1]
        points[f"{count}/{cap}"] = float(cost.get("bytes accessed", float("nan")))
        print("slopes", count, cap, points[f"{count}/{cap}"], flush=True)
    rec["split_slopes"] = {"devices": 2, "bytes_accessed": points,
                           "per_sphere": (points[f"{n}/{n // 2}"] - points[f"{n // 2}/{n // 2}"]) / (n - n // 2),
                           "per_slot": (points[f"{n}/{n}"] - points[f"{n}/{n // 2}"]) / (n - n // 2)}
    out.write_text(json.dumps(rec, indent=1))


def _config(rec) -> dict:
    return tomllib.loads((ROOT / rec["config"]).read_text())


def _width(rec) -> float:
    """The measured bed's extent (m) along the split axis x."""
    return float(_config(rec)["domain"]["size"][0])


def _sphere_bytes(rec):
    """Per-device sphere bytes per step as ``(replicated, slot)``, and the effective reach (m) beyond
    a slab of the spheres a device works on.

    ``replicated``: what every device does for every sphere in the box (the sphere state,
    collisions, marker positions, the per-marker sums over devices), the slope of the split step's
    bytes against the sphere count at a fixed table capacity; ``slot``: what it does per slot of its
    sphere table (marker windows, inner integral), the slope against the capacity at a fixed count
    (:func:`_slopes`). The reach follows from the most spheres a device's table lists at P = 4."""
    sl = rec["split_slopes"]
    n = rec["spheres"]
    s4 = {r["devices"]: r for r in rec["split"]}[4]
    reach = max(0.0, (s4["device_spheres_max"] / n - 0.25) * _width(rec) / 2)
    return sl["per_sphere"], sl["per_slot"], reach


def _row_permutes(rec, split4):
    """The collective permutes of the neighbours' table rows at P = 4 (:func:`fluidbed_jax.ib.split.regather`):
    their bytes a device receives per step, and that per slot of its table. Found by their sizes: a
    row of ``capacity x L x 3`` marker forces (the run's precision), ``capacity`` int32 sphere
    indices and ``capacity`` valid flags."""
    cap, L = {r["devices"]: r for r in rec["split"]}[4]["capacity"], rec["markers_per_sphere"]
    real = 8 if rec["precision"] == "float64" else 4
    sizes = (cap * L * 3 * real, cap * 4, cap)
    found = [b for b in split4["collective-permute"]["sizes"] if b in sizes]
    if sizes[0] not in found:
        raise SystemExit(f"no collective permute of a table row ({sizes[0]} bytes) in the measured step: rerun measure")
    return float(sum(found)), float(sum(found)) / cap


def model(path: Path) -> str:
    rec = json.loads(path.read_text())
    n_sph = rec["spheres"] * SCALE
    markers = rec["markers_per_sphere"] * n_sph
    full, half = rec["bed"], rec["bed_half"]
    n_full = full.get("spheres", rec["spheres"])
    per_sphere = (full["bytes_accessed"] - half["bytes_accessed"]) / (n_full - half["spheres"])
    field_ib = full["bytes_accessed"] - rec["gas"]["bytes_accessed"] - per_sphere * n_full  # IB work on whole fields
    b_gas = (rec["gas"]["bytes_accessed"] + field_ib) * SCALE  # split with the cells over the x 50 grid
    r_sph, s_sph, reach = _sphere_bytes(rec)
    width = SCALE * _width(rec)
    split = {r["devices"]: r["collectives"] for r in rec["split"]}
    # all-reduces of per-marker and per-sphere sums (x 50 with the spheres) and of whole fields
    # (XLA's partitioning of a sum over the split axis; x 50 with the cells, not / P)
    field = 4 * rec["cells"][0] * rec["cells"][1] * rec["cells"][2]
    sizes = split[2]["all-reduce"]["sizes"]
    ar = {"count": len(sizes)}
    ar_raw = sum(b for b in sizes if b < field / 2) * SCALE
    ar_field = sum(b for b in sizes if b >= field / 2) * SCALE
    # the whole-field all-gathers: a staggered component with one face more than the devices divide
    # is held whole between chunks (the jitted chunk's input and output), gathered once per chunk
    # of run.chunk steps, not per step (inside the chunk's scan it stays split, padded by XLA)
    chunk = _config(rec)["run"]["chunk"]
    ag4 = split[4]["all-gather"]["sizes"]
    at_chunk = sum(b for b in ag4 if b >= field / 2) * SCALE  # the face fields, x 50 with the cells
    # the rest: halos of slabs whose cross-section is the paper bed's (the box widened along x) and
    # the transposes and re-blocking, which carry a device's share of the fields (x 50 / P)
    rest4 = {k: v for k, v in split[4].items() if isinstance(v, dict) and k != "all-reduce"}
    # the carried marker forces regathered from the two neighbours' table rows (fluidbed_jax.ib.split):
    # values, sphere indices and valid flags of a whole row, which grow with the table's capacity
    rows4, per_slot_rows = _row_permutes(rec, split[4])
    halo = rest4["collective-permute"]["bytes"] - rows4  # field halos, two neighbours: independent of P beyond 4
    # at P = 4 of the paper bed, less the once-per-chunk gathers
    share_bytes_4 = sum(v["bytes"] for k, v in rest4.items() if k != "collective-permute") - 0.75 * at_chunk / SCALE
    count4 = sum(v["count"] for v in split[4].values() if isinstance(v, dict)) - sum(b >= field / 2 for b in ag4)
    bw = EFFICIENCY * HBM_BYTES_PER_S

    def sphere_time(n_total, P, box_width):
        own = min(1.0, 1.0 / P + 2.0 * reach / box_width)  # the share of the spheres a device works on
        slots = min(n_total, CAPACITY_FACTOR * n_total * own + 4)  # its table's static capacity
        return (r_sph * n_total + s_sph * slots) / bw, own, slots

    t_gas1 = b_gas / bw
    rows = ["| GPUs | gas compute | spheres (each device its own) | all-reduces (per sphere) | other collectives | step | speed-up over 8 (efficiency) |",
            "|---|---|---|---|---|---|---|"]
    ref = None
    for P in (8, 16, 32, 64):
        link, lat = (NVLINK_BYTES_PER_S, NVLINK_LATENCY_S) if P <= GPUS_PER_NODE else (IB_BYTES_PER_S, IB_LATENCY_S)
        t_ar = 2 * (P - 1) / P * (ar_raw + ar_field) / link + ar["count"] * lat
        share = share_bytes_4 * 4 * SCALE / P  # the fields' share a device sends through transposes
        t_sph, own, slots = sphere_time(n_sph, P, width)
        t_rest = (halo + per_slot_rows * slots + share + (P - 1) / P * at_chunk / chunk) / link + (count4 - ar["count"]) * lat
        t = t_gas1 / P + t_sph + t_ar + t_rest
        ref = ref or t
        rows.append(f"| {P} | {1e3 * t_gas1 / P:.1f} ms | {1e3 * t_sph:.1f} ms ({100 * own:.1f} % of them) | {1e3 * t_ar:.1f} ms | "
                    f"{1e3 * t_rest:.1f} ms | {1e3 * t:.1f} ms | {ref / t:.2f} ({ref / t / (P / 8):.2f}) |")
    weak = ["| GPUs | spheres | step | efficiency against 8 |", "|---|---|---|---|"]
    base = None
    for P in (8, 16, 32, 64):  # each GPU the bed x 50 / 64 of cells and spheres: the box widens with P
        link, lat = (NVLINK_BYTES_PER_S, NVLINK_LATENCY_S) if P <= GPUS_PER_NODE else (IB_BYTES_PER_S, IB_LATENCY_S)
        f = P / 64
        t_sph, _, slots = sphere_time(n_sph * f, P, width * f)
        t = (t_gas1 / 64 + t_sph + (2 * (P - 1) / P * (ar_raw + ar_field) * f / link + ar["count"] * lat)
             + (halo + per_slot_rows * slots + share_bytes_4 * 4 * SCALE / 64 + (P - 1) / P * at_chunk * f / chunk) / link
             + (count4 - ar["count"]) * lat)
        base = base or t
        weak.append(f"| {P} | {int(n_sph * f):,} | {1e3 * t:.1f} ms | {base / t:.2f} |")
    head = (f"paper bed x {SCALE}: {n_sph:,} spheres, {rec['markers_per_sphere']} markers each ({markers:.2e}), "
            f"{SCALE * rec['cells'][0]} x {rec['cells'][1]} x {rec['cells'][2]} cells; measured per step on one device: "
            f"gas {rec['gas']['bytes_accessed'] / 1e9:.2f} GB accessed, bed {full['bytes_accessed'] / 1e9:.2f} GB "
            f"(paper bed; {per_sphere / 1e6:.3f} MB per sphere, {field_ib / 1e9:.2f} GB of IB work on whole fields); "
            f"split over devices {r_sph / 1e6:.3f} MB per sphere on every device and {s_sph / 1e6:.3f} MB per slot of its sphere table "
            f"(capacity {CAPACITY_FACTOR} x its spheres), "
            f"a device's spheres reaching {1e3 * reach:.2f} mm beyond its slab; "
            f"all-reduces {ar['count']}: {ar_raw / SCALE / 1e6:.1f} MB of per-sphere sums and {ar_field / SCALE / 1e6:.1f} MB of whole fields; "
            f"the neighbours' table rows of carried marker forces {rows4 / 1e6:.2f} MB at P = 4 ({per_slot_rows / 1e3:.1f} kB per slot); "
            f"{at_chunk / SCALE / 1e6:.1f} MB of face fields gathered once per chunk of {chunk} steps")
    return "\n".join([head, "", *rows, "", *weak])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cmd", choices=("measure", "model"))
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "scaling_model.json")
    ap.add_argument("--parts", nargs="+", default=["cost", "split", "slopes"], choices=("cost", "split", "slopes"))
    args = ap.parse_args(argv)
    if args.cmd == "measure":
        measure(args.json, tuple(args.parts))
    else:
        print(model(args.json))
    return 0


if __name__ == "__main__":
    sys.exit(main())
