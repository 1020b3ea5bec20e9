"""The paper's bed (configs/paper_bed.toml: 2000 spheres, 148 x 56 x 420 cells at d/10) on one GPU,
inside a wall-clock budget: one prepared script for a lent device (15 minutes of device time in all,
10 minutes per command).

    python benchmarks/paper_gpu.py --out DIR --budget-s 540 [--expand 1.3] [--ramp 0.01] [--schemes config paper]
        [--parts configs/paper_bed_d6.5.toml configs/paper_bed.toml] [--parts-steps 20] [--parts-start NPY|config]

``--schemes``: the forcing each run and each part is timed with, side by side from the same start:
``config`` the config's own (the carried default), ``paper`` the paper's Uhlmann (2005) direct
forcing (``ib.scheme = "direct"``, one pass, markers on the surface: ``ib.retraction = 0``) at the
paper's dt = 1e-5 s (collision substeps of 1e-6 s, contacts of 1e-5 s, as the config's). With two,
the run budget of items 2-4 is split evenly between them.

1. ``fluidbed plan``-style facts (cells, markers, memory) and the device JAX sees;
1b. the bed step's parts for each ``--parts`` config (``benchmarks/bed_step.py``'s ``time_parts``:
   the whole step, the fluid step alone and the particle advance alone, medians of 3 interleaved
   calls of ``--parts-steps`` steps, compile apart; IB = whole - fluid - particles), from the
   fluidized start ``--parts-start`` (default ``configs/paper_bed_fluidized_start.npy``, in the
   repository: no packing needed; ``config``: each config's own start), with simulated seconds per
   wall hour (``--parts none`` skips this);
2. per scheme, a probe run of one chunk (compile + run, reported apart from the steady rate);
3. a restart from the probe that fills the rest of the budget (the number of steps is set from the
   probe's measured rate, leaving 15 % for output and analysis);
4. the bed statistics and the a-priori closure test on the snapshots of the second half;
5. ``DIR/paper_gpu.json``: timings, steps, simulated time, bed statistics, closure ratios, per scheme
   (also printed: the run files may not come back from the device).

The start differs from the config's packed bed only where a short budget needs it: by default the
packed bed (``runs/paper_bed_packing.npy``; carry it to the device, it takes ~4 min to make on a
2-core CPU) is stretched vertically by ``--expand 1.3`` (2<z> ~ 29 mm, the paper's fluidized mean)
and the gas is turned on over ``--ramp 0.01`` s, so that the bed is fluidized within ~0.05 s rather
than after the ~0.2 s plug lift of a packed start. ``--expand 1 --ramp 0.05`` runs the config as is.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

SCHEMES = {"config": {}, "paper": {"ib.scheme": "direct", "ib.iterations": 1, "ib.retraction": 0.0,
                                   "run.dt": 1e-5, "collisions.substeps": 10, "collisions.contact_substeps": 10}}
"""Config overrides of each ``--schemes`` value: the config's own forcing, and the paper's."""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/paper_bed.toml")
    ap.add_argument("--out", required=True, help="output folder (e.g. $OUT on the device)")
    ap.add_argument("--budget-s", type=float, default=420.0, help="wall-clock seconds for the whole script")
    ap.add_argument("--expand", type=float, default=1.3)
    ap.add_argument("--ramp", type=float, default=0.01)
    ap.add_argument("--chunk", type=int, default=500)
    ap.add_argument("--max-steps", type=int, default=100000)
    ap.add_argument("--parts", nargs="+", default=["configs/paper_bed_d6.5.toml", "configs/paper_bed.toml"])
    ap.add_argument("--parts-steps", type=int, default=20)
    ap.add_argument("--parts-start", default="configs/paper_bed_fluidized_start.npy")
    ap.add_argument("--schemes", nargs="+", choices=sorted(SCHEMES), default=["config"])
    args = ap.parse_args(argv)
    if len(set(args.schemes)) != len(args.schemes):
        ap.error(f"--schemes {' '.join(args.schemes)}: each scheme once")
    t_script = time.perf_counter()

    import jax

    import fluidbed_jax as fb
    from fluidbed_jax.cli import json_safe, plan_dict

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = fb.load_config(args.config).replace(
        {"particles.expand": args.expand, "boundary.inflow_ramp_time": args.ramp, "run.chunk": args.chunk,
         "run.snapshot_every": 2, "run.steps": args.chunk}
    )
    report = {"device": str(jax.devices()[0]), "plan": plan_dict(cfg), "expand": args.expand, "ramp_s": args.ramp}
    if args.parts != ["none"]:
        report["parts"] = {name: step_parts(args.parts, args.parts_steps, args.parts_start, SCHEMES[name])
                           for name in args.schemes}
        (out / "paper_gpu.json").write_text(json.dumps(json_safe(report), indent=1, default=str))  # kept if the run fails
    for i, name in enumerate(args.schemes):
        budget = (args.budget_s - (time.perf_counter() - t_script)) / (len(args.schemes) - i)
        try:
            report[name] = run_budget(cfg.replace(SCHEMES[name]), out / f"paper_bed_{name}.h5", budget, args)
        except Exception as exc:  # noqa: BLE001 -- keep the other scheme's run and the timings so far
            report[name] = {"error": f"{type(exc).__name__}: {exc}"}
        print(json.dumps({name: report[name]}, default=str), flush=True)
        (out / "paper_gpu.json").write_text(json.dumps(json_safe(report), indent=1, default=str))
    report["script_wall_s"] = time.perf_counter() - t_script
    report = json_safe(report)
    (out / "paper_gpu.json").write_text(json.dumps(report, indent=1, default=str))
    print(json.dumps({k: report[k] for k in report if k != "plan"}, default=str))
    return 0


def run_budget(cfg, run_file: Path, budget_s: float, args) -> dict:
    """A probe chunk, a second chunk for the steady rate, then as many chunks as ``budget_s`` leaves
    (15 % kept for output and analysis); the bed statistics and closure ratios over the second half."""
    import fluidbed_jax as fb
    from fluidbed_jax.analysis import analyze

    t0 = time.perf_counter()
    probe = fb.run(cfg, run_file, overwrite=True, progress=False)
    rep = {"ib": {"scheme": cfg.ib.scheme, "iterations": cfg.ib.iterations, "retraction": cfg.ib.retraction},
           "probe": {k: probe[k] for k in ("steps", "wall_s", "compile_s")}}
    # steady rate from the probe: its single chunk is compile + run, so time a second chunk
    second = fb.run(cfg.replace({"run.steps": 2 * args.chunk}), restart=run_file, progress=False)
    step_s = second["wall_s"] / second["steps"]
    rep["step_ms"] = 1e3 * step_s
    rep["simulated_s_per_wall_hour"] = 3600.0 / step_s * cfg.run.dt
    left = budget_s - (time.perf_counter() - t0)
    n_more = int(0.85 * left / step_s) // args.chunk * args.chunk
    total = min(args.max_steps, 2 * args.chunk + max(n_more, 0))
    if total > 2 * args.chunk:
        try:
            res = fb.run(cfg.replace({"run.steps": total}), restart=run_file, progress=False)
            rep["main"] = {"steps": res["steps"], "wall_s": res["wall_s"], "steps_per_s": res["steps_per_s"]}
        except fb.SimulationError as exc:  # keep what was run: the file holds every finished chunk
            rep["run_error"] = str(exc)
    with fb.open_run(run_file) as ds:
        t_end = float(ds["diag_time"].values[-1])
    rep["simulated_s"] = t_end
    try:
        _, summary = analyze(run_file, t_start=0.5 * t_end)
        rep["bed"] = summary["bed"]
        rep["closures"] = {k: v["mean_ratio"] for k, v in summary["ratio"].items()}
    except fb.io.RunFileError as exc:  # too short a run for statistics: keep the timings
        rep["analysis_error"] = str(exc)
    return rep


def step_parts(configs, steps: int, start: str, overrides: dict) -> dict:
    """``time_parts`` of each config's bed step (with ``overrides``) from the sphere centres in
    ``start`` (``"config"``: the config's own start)."""
    import sys

    import fluidbed_jax as fb
    from fluidbed_jax.scene import initial_state, scene_from_config

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bed_step import time_parts

    out = {}
    for path in configs:
        cfg = fb.load_config(path).replace(overrides)
        if start != "config":
            cfg = cfg.replace({"particles.init": "file", "particles.positions_file": start})
        scene = scene_from_config(cfg)
        r = time_parts(cfg, scene, initial_state(cfg, scene), steps, repeats=3, reference=False)
        r["simulated_s_per_wall_hour"] = 3.6e6 / r["ms_per_step"]["bed"] * cfg.run.dt
        out[path] = r
        print(f"{path} {overrides or ''}: {r['grid']} cells, bed {r['ms_per_step']['bed']:.2f} ms/step (fluid {r['ms_per_step']['fluid']:.2f}, "
              f"particles {r['ms_per_step']['particles']:.2f}, IB {r['ib_ms']:.2f}), compile {r['compile_s']['bed']:.0f} s; "
              f"{r['simulated_s_per_wall_hour']:.3g} simulated s per wall hour", flush=True)
    return out


if __name__ == "__main__":
    raise SystemExit(main())
