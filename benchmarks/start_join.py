"""How far a run continued from a start file (``fluidbed export-start``) departs from the run itself.

    fluidbed export-start RUN.h5 --out START.npz
    fluidbed run CONFIG --restart START.npz --out FROM_START.h5 --set run.steps=S
    python benchmarks/start_join.py RUN.h5 FROM_START.h5 [--t-start T] [--json OUT.json]

RUN.h5 goes on past the checkpoint the start was written from (the run in progress, or one
restarted exactly from that checkpoint); FROM_START.h5 is the same bed from the start file: the
spheres exact, the gas rebuilt from a grid twice as coarse in float16, the markers' carried force
from zero. Over the diagnostics both record (every chunk) the script gives, chunk by chunk after
the join, the difference of each bed series (2<z>, the 99 % height, porosity, pressure drop, mean
vertical gas-solid force per particle, granular temperature) in units of that series' standard
deviation in RUN.h5 over ``t >= --t-start`` (the bed's own fluctuation), and at the snapshots both
hold the spheres' rms position difference (in diameters) and rms velocity difference (as a
fraction of the spheres' rms velocity). A join that a run's statistics cannot see keeps these
well below 1 and lets them grow only as two runs of a chaotic bed separate.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import fluidbed_jax as fb
from fluidbed_jax.analysis import BED_SERIES


def compare(exact_path: str, start_path: str, t_start: float = 0.0) -> dict:
    with fb.open_run(exact_path) as ex, fb.open_run(start_path) as st:
        ex_steps, st_steps = ex["diag_step"].values, st["diag_step"].values
        join = int(st_steps[0])
        common = np.intersect1d(ex_steps[ex_steps > join], st_steps[st_steps > join])
        if common.size == 0:
            raise SystemExit(f"no diagnostics of both runs after the join at step {join}: run {start_path} further "
                             f"or wait for {exact_path}")
        ie, is_ = np.searchsorted(ex_steps, common), np.searchsorted(st_steps, common)
        fluct = ex["diag_time"].values >= t_start
        dt = float(ex["diag_time"].values[ie[0]] - ex["diag_time"].values[ie[0] - 1]) / float(common[0] - ex_steps[ie[0] - 1])
        rows = []
        for k, s in enumerate(common):
            row = {"step": int(s), "after_join_s": (int(s) - join) * dt}
            for name in BED_SERIES:
                if name in ex and name in st:
                    sd = float(np.std(ex[name].values[fluct]))
                    d = float(st[name].values[is_[k]] - ex[name].values[ie[k]])
                    row[name] = d / sd if sd > 0 else float("nan")
            rows.append(row)
        snaps = []
        ex_snap, st_snap = ex["step"].values, st["step"].values
        d = fb.load_config(json.loads(ex.attrs["config"])).particles.diameter
        for s in np.intersect1d(ex_snap, st_snap):
            a, b = int(np.searchsorted(ex_snap, s)), int(np.searchsorted(st_snap, s))
            dx = st["particle_position"].values[b] - ex["particle_position"].values[a]
            ve = ex["particle_velocity"].values[a]
            dv = st["particle_velocity"].values[b] - ve
            snaps.append({"step": int(s), "after_join_s": (int(s) - join) * dt,
                          "rms_position_difference_d": float(np.sqrt(np.mean(np.sum(dx**2, -1)))) / d,
                          "rms_velocity_difference_over_rms_velocity": float(np.sqrt(np.mean(np.sum(dv**2, -1)) / np.mean(np.sum(ve**2, -1)))),
                          "max_position_difference_d": float(np.max(np.linalg.norm(dx, axis=-1))) / d})
        std = {name: float(np.std(ex[name].values[fluct])) for name in BED_SERIES if name in ex}
    return {"exact": exact_path, "from_start": start_path, "join_step": join, "join_time_s": join * dt,
            "t_start_fluctuation_s": t_start, "series_std": std, "chunks": rows, "snapshots": snaps}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("exact", help="the run itself, past the start's checkpoint (.h5)")
    p.add_argument("from_start", help="the run from the start file (.h5)")
    p.add_argument("--t-start", type=float, default=0.0, help="the series' fluctuation is measured over t >= this (s)")
    p.add_argument("--json", default=None, help="also write the comparison to this JSON file")
    args = p.parse_args(argv)
    r = compare(args.exact, args.from_start, args.t_start)
    print(f"join at step {r['join_step']} (t = {r['join_time_s']:.5g} s); differences in units of each series' "
          f"standard deviation over t >= {args.t_start} s in {args.exact}")
    names = [n for n in BED_SERIES if n in r["chunks"][0]]
    print(f"  {'after join (ms)':>16}" + "".join(f"{n:>24}" for n in names))
    for row in r["chunks"]:
        print(f"  {1e3 * row['after_join_s']:16.2f}" + "".join(f"{row[n]:24.3f}" for n in names))
    for s in r["snapshots"]:
        print(f"  snapshot {1e3 * s['after_join_s']:.2f} ms after the join: spheres' rms position difference "
              f"{s['rms_position_difference_d']:.2e} d (max {s['max_position_difference_d']:.2e} d), rms velocity "
              f"difference {s['rms_velocity_difference_over_rms_velocity']:.3f} of their rms velocity")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(r, f, indent=1)
        print(f"  wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
