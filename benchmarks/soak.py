"""Soak run: a small fluidized bed for many steps, continued by ``--restart`` in legs, watching for
drift and leaks.

    python benchmarks/soak.py [--steps 100000] [--legs 10] [--out runs/soak.h5]

The bed: 24 x 18 x 48 cells (d/6), 12 spheres of 1 mm fluidized at 0.5 m/s, float32, one process.
After each leg (one ``fluidbed_jax.run`` restarted from the previous leg's file) the resident memory
of the process is recorded. At the end, from the run file's diagnostics after every chunk: the mass
balance |outflow - inflow| / inflow, the divergence after projection (max |div u| h / max |u|), the
largest sphere overlap and speed, and the gas kinetic energy (bounded, not drifting). Writes
benchmarks/results/soak.json.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

import fluidbed_jax as fb

ROOT = Path(__file__).resolve().parent.parent
BED = {
    "run": {"name": "soak", "steps": 0, "dt": 1e-5, "chunk": 500, "snapshot_every": 40, "precision": "float32"},
    "domain": {"size": [0.004, 0.003, 0.008], "cells": [24, 18, 48]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow",
                 "inflow_velocity": 0.5, "inflow_ramp_time": 0.002},
    "particles": {"count": 12, "region": [0, 0, 0, 0.004, 0.003, 0.004], "top_sieve": True},
}


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100000)
    ap.add_argument("--legs", type=int, default=10)
    ap.add_argument("--out", default=str(ROOT / "runs" / "soak.h5"))
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    legs = []
    for leg in range(1, a.legs + 1):
        cfg = fb.load_config({**BED, "run": {**BED["run"], "steps": a.steps * leg // a.legs}})
        t0 = time.perf_counter()
        res = fb.run(cfg, out, overwrite=leg == 1) if leg == 1 else fb.run(cfg, restart=out)
        legs.append({"leg": leg, "to_step": res["final_step"], "wall_s": time.perf_counter() - t0, "rss_MB": rss_mb()})
        print(json.dumps(legs[-1]), flush=True)
    with fb.open_run(out) as ds:
        d = {k: ds[k].values[1:] for k in ("inflow_flux", "outflow_minus_inflow", "relative_divergence", "kinetic_energy",
                                           "max_overlap", "particle_max_speed", "bed_height_mean")}
        steps = ds["diag_step"].values[1:]
    balance = np.abs(d["outflow_minus_inflow"]) / d["inflow_flux"]
    tenth = max(1, len(steps) // 10)
    summary = {
        "steps": int(steps[-1]), "chunks": len(steps),
        "mass_balance_max": float(balance.max()), "mass_balance_first_tenth": float(balance[:tenth].max()),
        "mass_balance_last_tenth": float(balance[-tenth:].max()),
        "relative_divergence_max": float(d["relative_divergence"].max()),
        "relative_divergence_last_tenth": float(d["relative_divergence"][-tenth:].max()),
        "kinetic_energy_second_tenth_mean": float(d["kinetic_energy"][tenth:2 * tenth].mean()),
        "kinetic_energy_last_tenth_mean": float(d["kinetic_energy"][-tenth:].mean()),
        "max_overlap": float(d["max_overlap"].max()), "particle_max_speed": float(d["particle_max_speed"].max()),
        "bed_height_mean_range_mm": [float(1e3 * d["bed_height_mean"].min()), float(1e3 * d["bed_height_mean"].max())],
        "rss_MB_after_legs": [round(x["rss_MB"], 1) for x in legs],
        "wall_s_per_leg": [round(x["wall_s"], 1) for x in legs],
    }
    print(json.dumps(summary, indent=1))
    res_path = ROOT / "benchmarks" / "results" / "soak.json"
    res_path.write_text(json.dumps({"legs": legs, "summary": summary}, indent=1) + "\n")


if __name__ == "__main__":
    main()
