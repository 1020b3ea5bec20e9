"""``fluidbed`` command line: a thin layer over :mod:`fluidbed_jax.api`.

    fluidbed run CONFIG [--out PATH] [--restart PATH] [--overwrite] [--no-progress] [--log] [--set KEY=VALUE ...]
    fluidbed plan CONFIG
    fluidbed sensitivity CONFIG --objective NAME [--window T0 T1] --wrt KEY [--wrt KEY ...] [--steps N]
                         [--mode reverse|forward] [--segment S] [--checkpointing segments|recursive|store]
                         [--checkpoints C] [--json]
    fluidbed validate CASE [--option value ...] [--json]
    fluidbed xdmf RUN.h5
    fluidbed export-start RUN.h5 --out START.npz [--coarsen C] [--json]
    fluidbed sweep CONFIG --set KEY=V1,V2,... [--set ...] [--steps N] [--every K] [--out PATH] [--overwrite] [--json]
    fluidbed analyze RUN.h5 [--out PATH] [--t-start T] [--t-end T] [--every K] [--compact] [--json]
    fluidbed join A.nc B.nc ... --out PATH [--t-start T] [--t-end T] [--compact] [--json]
    fluidbed calibrate ANALYSIS.nc [--closure NAME] [--filter exact|gaussian] [--json]


Bad input (config, arguments, files) prints one ``error:`` line and exits with status 2; a run that
goes unstable prints the step and quantity and exits with status 1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

EXIT_BAD_INPUT = 2
EXIT_UNSTABLE = 1


def _fail(msg: str, code: int = EXIT_BAD_INPUT):
    print(f"error: {msg}", file=sys.stderr)
    return code


def _cmd_run(args) -> int:
    from .config import ConfigError, load_config
    from .io import RunFileError, open_run
    from .models import model_for_config
    from .plotting import plot_run
    from .simulate import SimulationError, run

    from . import distributed

    child = args.coordinator is not None or args.distributed
    try:
        cfg = load_config(args.config)
        if args.set:
            cfg = cfg.replace(_parse_overrides(args.set))
        if not child and cfg.run.processes > 1:  # the config is valid: start its processes
            return distributed.launch_local(args.argv, cfg.run.processes)
        if child:
            distributed.initialize(args.coordinator, args.num_processes, args.process_id)
            n = distributed.process_count()
            if cfg.run.processes not in (1, n):
                raise ConfigError(f"run.processes = {cfg.run.processes}, but {n} processes were started")
        log = sys.stderr if args.log and distributed.is_main() else None
        res = run(cfg, out=args.out, restart=args.restart, overwrite=args.overwrite, progress=not args.no_progress, log=log)
    except (ConfigError, RunFileError) as exc:
        return _fail(str(exc))
    except SimulationError as exc:
        return _fail(str(exc), EXIT_UNSTABLE)
    if not distributed.is_main():
        return 0
    path = Path(res["path"])
    png = path.with_suffix(".png")
    with open_run(path) as ds:
        plot_run(ds, png)
    d = res["diagnostics"]
    print(f"run {cfg.run.name}: {res['steps']} steps to step {res['final_step']} (t = {res['time']:.6g} s)")
    print(f"  wall {res['wall_s']:.2f} s (first chunk incl. compile {res['compile_s']:.2f} s), {res['steps_per_s']:.1f} steps/s")
    if "cfl" in d:
        print(
            f"  final: max|u| = {d['max_velocity']:.4g} m/s, CFL = {d['cfl']:.3g}, KE = {d['kinetic_energy']:.4g} J, "
            f"max|div {model_for_config(cfg).continuity}| h/max|u| = {d['relative_divergence']:.2e}, "
            f"outflow - inflow = {d['outflow_minus_inflow']:.3e} m^3/s"
        )
    if "bed_height_mean" in d:
        print(
            f"  bed: height 2<z> = {1e3 * d['bed_height_mean']:.2f} mm, 99 % = {1e3 * d['bed_height_99']:.2f} mm, "
            f"porosity {d['bed_porosity']:.3f}, granular temperature {d['granular_temperature']:.3g} m^2/s^2, "
            f"max sphere speed {d['particle_max_speed']:.3g} m/s"
            + (f", pressure drop {d['pressure_drop']:.1f} Pa" if "pressure_drop" in d else "")
        )
    from .xdmf import write_xdmf

    xmf = write_xdmf(path)
    print(f"  wrote {path}, {png} and {xmf} (ParaView: Xdmf3 or XDMF reader)")
    return 0


def _share_path(out: Path, index: int, count: int) -> Path:
    return out.with_name(f"{out.name}.share{index}-of-{count}")


def _join_sweep_shares(out: Path, count: int):
    """The whole sweep from the ``count`` processes' share files beside ``out`` (removed after)."""
    import xarray as xr

    from .sweep import merge_shares

    shares = []
    for i in range(count):
        with xr.open_dataset(_share_path(out, i, count), engine="h5netcdf") as s:
            shares.append(s.load())
        _share_path(out, i, count).unlink()
    return merge_shares(shares)


def _set_items(items, example: str):
    """``(key, value text, schema default)`` of each ``--set KEY=...`` item: a known config key, given
    once. ``example`` shows the expected form in the error message."""
    from .config import Config, ConfigError

    schema = Config().to_dict()
    seen = set()
    for item in items:
        key, sep, value = item.partition("=")
        sec, _, name = key.partition(".")
        if not sep or not value:
            raise ConfigError(f"--set {item!r}: expected {example}")
        if sec not in schema or name not in schema[sec]:
            raise ConfigError(f"--set {item!r}: unknown config key {key!r}")
        if key in seen:
            raise ConfigError(f"--set {key}: given twice")
        seen.add(key)
        yield key, value, schema[sec][name]


def _parse_overrides(items) -> dict:
    """``KEY=VALUE`` items of ``run --set``: VALUE as JSON where it parses (numbers, true/false, lists
    such as ``[6, 2, 17]``), else as a string; the config's validation then checks its type."""
    out = {}
    for key, value, _ in _set_items(items, "KEY=VALUE (e.g. cfd_dem.closure=ergun_wen_yu or domain.cells=[6,2,17])"):
        try:
            out[key] = json.loads(value)
        except ValueError:
            out[key] = value
    return out


def _parse_sets(items) -> dict:
    """``KEY=V1,V2,...`` items of ``sweep --set``, each value of the key's schema type."""
    from .config import ConfigError

    sets = {}
    for key, values, default in _set_items(items, "KEY=V1,V2,... (e.g. boundary.inflow_velocity=0.4,0.5)"):
        kind = type(default)
        if kind is list:
            raise ConfigError(f"--set {key}: a list-valued key cannot be swept from the command line")
        out = []
        for v in values.split(","):
            try:
                out.append({"true": True, "false": False}[v.lower()] if kind is bool else kind(v))
            except (KeyError, ValueError):
                raise ConfigError(f"--set {key}: value {v!r} is not a {kind.__name__}") from None
        sets[key] = out
    return sets


def _cmd_sweep(args) -> int:
    from . import distributed
    from .config import ConfigError, load_config
    from .io import RunFileError, check_output_dir
    from .sweep import members_of, sweep

    try:
        cfg = load_config(args.config)
        sets = _parse_sets(args.set)
        out = Path(args.out) if args.out else Path("runs") / f"{cfg.run.name}_sweep.h5"
        if out.suffix not in (".h5", ".nc"):
            raise ConfigError(f"--out {str(out)!r}: must end with .h5 or .nc")
        if out.exists() and not args.overwrite:
            raise ConfigError(f"output {str(out)!r} exists: choose another --out or pass --overwrite")
        if args.steps is not None and args.steps < 1:
            raise ConfigError(f"--steps {args.steps}: must be >= 1")
        members = members_of(sets)
        for m in members:
            cfg.replace(m)  # every member valid before the output directory is made
        if args.processes < 1 or args.processes > len(members):
            raise ConfigError(f"--processes {args.processes}: allowed 1 ... {len(members)} (the sweep's members)")
        check_output_dir(out)  # before the members run, not after
        if args.share is None and not args.distributed and args.processes > 1:
            # independent local processes (the members need no collectives), each with its share
            rc = distributed.launch_local(args.argv, args.processes, quiet=(), joined=False)
            return rc or _finish_sweep(args, sets, out, _join_sweep_shares(out, args.processes))
        share = (0, 1)
        if args.share is not None:
            share = tuple(int(x) for x in args.share.split("/"))
        elif args.distributed:
            distributed.initialize()
            share = (distributed.process_index(), distributed.process_count())

        def bar(done, total):
            print(f"sweep {cfg.run.name}: {done}/{total} members done", file=sys.stderr)

        ds = sweep(cfg, sets, steps=args.steps, every=args.every, progress=None if args.json else bar, share=share)
    except (ConfigError, RunFileError) as exc:
        return _fail(str(exc))
    if share[1] > 1:  # one of several: its members to a file beside the output, joined by process 0
        ds.to_netcdf(_share_path(out, *share), engine="h5netcdf")
        if args.share is not None:
            return 0
        distributed.barrier("fluidbed-sweep-shares")
        if share[0] != 0:
            return 0
        ds = _join_sweep_shares(out, share[1])
    return _finish_sweep(args, sets, out, ds)


def _finish_sweep(args, sets, out: Path, ds) -> int:
    """Write the sweep's output and print its summary."""
    tmp = out.with_name(out.name + ".partial")
    ds.to_netcdf(tmp, engine="h5netcdf")
    tmp.replace(out)
    shown = [k for k in ("bed_height_mean", "particle_mean_force_z", "pressure_drop", "kinetic_energy") if k in ds][:3]
    half = ds.sizes["time"] // 2
    rows = []
    for i in range(ds.sizes["member"]):
        row = {k: ds[k].values[i].item() for k in sets}
        row.update({f"{d}_mean_second_half": float(ds[d].values[i, half:].mean()) for d in shown})
        rows.append(row)
    if args.json:
        print(json.dumps({"output": str(out), "members": rows, "wall_s": ds.attrs["wall_s"], "compile_s": ds.attrs["compile_s"],
                          "compiled_groups": ds.attrs["compiled_groups"]}))
    else:
        print(f"wrote {out}: {ds.sizes['member']} members in {ds.attrs['compiled_groups']} compiled group(s), "
              f"run {ds.attrs['wall_s']:.1f} s + compile {ds.attrs['compile_s']:.1f} s")
        for r in rows:
            print("  " + ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in r.items()))
    return 0


def _cmd_xdmf(args) -> int:
    from .io import RunFileError
    from .xdmf import write_xdmf

    try:
        xmf = write_xdmf(args.run)
    except RunFileError as exc:
        return _fail(str(exc))
    print(f"wrote {xmf} and {xmf.with_name(xmf.stem + '_mesh.h5')}")
    return 0


def _cmd_plan(args) -> int:
    from .config import ConfigError, load_config

    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        return _fail(str(exc))
    plan = plan_dict(cfg)
    if args.json:
        print(json.dumps(plan))
        return 0
    for k, v in plan.items():
        if k != "warnings":
            print(f"{k:>24}: {v}")
    for msg in plan["warnings"]:
        print(f"warning: {msg}")
    return 0


def plan_dict(cfg) -> dict:
    """What ``fluidbed plan`` states about a config: cells, steps, markers, memory, CFL and viscous
    numbers, whether it fits one 80 GB GPU, and the stability map's warnings. Runs nothing."""
    from .config import advisories
    from .fluid.poisson import default_poisson_method
    from .grid import Grid
    from .models import model_for_config

    g = Grid(tuple(cfg.domain.cells), tuple(cfg.domain.size), cfg.bc)
    poisson = cfg.numerics.poisson if cfg.numerics.poisson != "auto" else default_poisson_method(g)
    nbytes = 8 if cfg.run.precision == "float64" else 4
    fluid = cfg.fluid.enabled
    # State: u, v, w, p, 3 tendencies; the step holds about 3 padded copies and 3 temporaries more.
    state_bytes = 7 * g.n_cells * nbytes if fluid else 0
    peak = 4 * state_bytes
    s = cfg.stability() if fluid else {"velocity_scale": 0.0, "cfl": 0.0, "viscous_number": 0.0}
    pt = cfg.particles
    model = model_for_config(cfg)
    plan = {
        "name": cfg.run.name,
        "scene": model.describe(cfg),
        "cells": list(g.shape),
        "n_cells": g.n_cells if fluid else 0,
        "spacing_m": list(g.spacing),
        "boundaries": g.face_kinds(),
        "steps": cfg.run.steps,
        "dt_s": cfg.run.dt,
        "simulated_time_s": cfg.run.steps * cfg.run.dt,
        "chunks": -(-cfg.run.steps // cfg.run.chunk),
        "precision": cfg.run.precision,
        "viscous": cfg.numerics.viscous,
        "poisson": poisson,
    }
    if pt.count > 0:
        plan["spheres"] = pt.count
    own, own_bytes = model.plan(cfg, g, nbytes)  # the model's own entries (markers, gas cells, closure)
    plan.update(own)
    peak += own_bytes
    if pt.count > 0:
        plan["collision_substeps_per_step"] = cfg.collisions.substeps
        plan["contact_duration_s"] = cfg.collisions.contact_substeps * cfg.run.dt / cfg.collisions.substeps
        if pt.init == "packed":
            from .scene import cached_packing, packing_path

            where = packing_path(cfg)
            plan["initial_packing"] = (f"read from {where} (settled by this config's protocol)"
                                       if cached_packing(cfg) is not None else
                                       f"settled under gravity without fluid on the first run, cached in {where}")
    plan.update({
        "state_memory_MB": state_bytes / 1e6,
        "peak_memory_estimate_MB": peak / 1e6,
        "fits_80GB_gpu": peak < 80e9,
        "velocity_scale_m_s": s["velocity_scale"],
        "cfl": s["cfl"],
        "viscous_number": s["viscous_number"],
        "warnings": advisories(cfg),
    })
    return plan


def _cmd_analyze(args) -> int:
    from .analysis import analyze, plot_analysis, write_analysis
    from .io import RunFileError

    out = Path(args.out) if args.out else Path(args.run).with_name(Path(args.run).stem + "_analysis.nc")
    if out.exists() and not args.overwrite:
        return _fail(f"output {str(out)!r} exists: choose another --out or pass --overwrite")
    if args.every < 1 or args.cell_diameters <= 0 or args.t_start < 0 or (args.t_end is not None and args.t_end < args.t_start):
        return _fail("--every must be >= 1, --cell-diameters > 0, --t-start >= 0 and --t-end >= --t-start")
    try:
        model = _run_model(args.run)
        if not model.resolved_forces:
            return _bed_only(args, model)
        ds, summary = analyze(args.run, t_start=args.t_start, t_end=args.t_end, every=args.every,
                              cell_diameters=args.cell_diameters)
    except RunFileError as exc:
        return _fail(str(exc))
    write_analysis(ds, out, compact_file=args.compact)
    figs = plot_analysis(ds, args.run, out.parent, t_start=args.t_start)
    summary["output"] = str(out)
    summary["figures"] = [str(p) for p in figs]
    _print_analysis(args, summary, f"a-priori test of {args.run}")
    return 0


def _print_analysis(args, summary, title) -> None:
    """The a-priori summary of :func:`analysis.analyze` (or of a join): one JSON object with ``--json``."""
    if args.json:
        print(json.dumps(json_safe(summary)))
        return
    print(f"{title}: {summary['snapshots']} snapshots x {summary['particles']} particles, "
          f"coarse cells {summary['coarse_cells']}")
    print(_bed_line(summary["bed"]))
    eps = ", ".join(f"{k} {v:.3f}" for k, v in summary["mean_porosity"].items())
    print(f"  particle-averaged local porosity: {eps}; <pressure force>/weight {_num(summary['pressure_force_over_weight'], '.3f')}, "
          f"<F_DNS,z>/weight {_num(summary['F_dns_over_weight'], '.3f')}")
    print(f"  {'closure/filter':>24}  eq1_total (paper) +- standard error   drag  model_a  homogeneous-equilibrium prediction")
    for key, r in summary["ratio"].items():
        q = r["per_particle_quartiles"]
        print(f"  {key:>24}: {r['eq1_total']:8.3f} +- {_num(r['eq1_total_sem'], '.3f'):>5}            {r['drag']:6.3f}  {r['model_a']:6.3f}  "
              f"{_num(r['equilibrium_prediction'], '.3f')} at <eps> = {r['mean_porosity']:.3f}"
              f"   (eq1 per particle quartiles {q[0]:.2f} {q[1]:.2f} {q[2]:.2f})")
    if summary.get("joins"):
        print(f"  joined {len(summary['segments'])} segments at t = {', '.join(f'{t:.4g}' for t in summary['joins'])} s")
    print(f"  wrote {summary['output']}" + (f" and {', '.join(summary['figures'])}" if summary.get("figures") else ""))


def _cmd_join(args) -> int:
    from .analysis import join_analyses, write_analysis
    from .io import RunFileError

    out = Path(args.out)
    if out.exists() and not args.overwrite:
        return _fail(f"output {str(out)!r} exists: choose another --out or pass --overwrite")
    for p in args.analyses:
        if not Path(p).is_file():
            return _fail(f"analysis {p!r}: not found (make it with: fluidbed analyze RUN.h5)")
    try:
        ds, summary = join_analyses(args.analyses, t_start=args.t_start, t_end=args.t_end)
    except (RunFileError, OSError, ValueError) as exc:
        return _fail(str(exc))
    write_analysis(ds, out, compact_file=args.compact)
    summary["output"] = str(out)
    _print_analysis(args, summary, f"a-priori test of {len(args.analyses)} joined segments")
    return 0


def _cmd_export_start(args) -> int:
    from .io import RunFileError
    from .starts import write_start

    if not Path(args.run).is_file():
        return _fail(f"run file {args.run!r}: not found")
    try:
        info = write_start(args.run, args.out, coarsen=args.coarsen)
    except RunFileError as exc:
        return _fail(str(exc))
    if args.json:
        print(json.dumps(info))
    else:
        print(f"wrote {info['path']}: step {info['step']}, t = {info['time']:.6g} s, gas coarsened {info['coarsen']}x "
              f"(float16), spheres exact, {info['bytes'] / 1e6:.2f} MB; continue with "
              f"fluidbed run CONFIG --restart {info['path']} --out NEW.h5")
    return 0


def _cmd_calibrate(args) -> int:
    from .calibration import calibrate

    path = Path(args.analysis)
    if not path.is_file():
        return _fail(f"analysis {str(path)!r}: not found (make it with: fluidbed analyze RUN.h5)")
    try:
        out = calibrate(path, args.closure, args.filter)
    except (ValueError, KeyError, OSError) as exc:
        msg = str(exc).strip("'\"")
        return _fail(f"analysis {str(path)!r}: {msg} (an analysis dataset from fluidbed analyze is needed)")
    if args.json:
        print(json.dumps(json_safe(out)))
        return 0
    print(f"closure {out['closure']} ({out['filter']} filter): <eps> = {out['mean_porosity']:.3f}, "
          f"<T*> = {out['mean_temperature']:.3g}; the drag_scale that matches the means: {out['drag_scale_for_eq1']:.4f}")
    for form, r in out["fits"].items():
        a = ", ".join(f"{x:.4g}" for x in r["coefficients"])
        print(f"  {form:>22}: cfd_dem.correction = [{a}]  loss {r['loss_before']:.4g} -> {r['loss_after']:.4g}, "
              f"eq1_total {r['eq1_total_before']:.3f} -> {r['eq1_total_after']:.3f}")
    return 0


def _run_model(path):
    """The model that wrote a run file."""
    from .config import load_config
    from .io import open_run, run_config
    from .models import model_for_config

    with open_run(path) as ds:
        return model_for_config(load_config(run_config(ds)))


def _scaled(x, k):
    return None if x is None else k * x


def _bed_line(b) -> str:
    m, sd = b["mean"], b["std"]
    return (f"  bed, t = {b['t_start']:.3f}..{b['t_end']:.3f} s ({b['samples']} samples): 2<z> = "
            f"{1e3 * m['bed_height_mean']:.2f} +- {1e3 * sd['bed_height_mean']:.2f} mm "
            f"(standard error {_num(_scaled(b.get('sem', {}).get('bed_height_mean'), 1e3), '.2f', ' mm')}), 99 % height "
            f"{1e3 * m['bed_height_99']:.2f} +- {1e3 * sd['bed_height_99']:.2f} mm, porosity {m['bed_porosity']:.3f}, "
            f"dp/weight {_num(b['pressure_drop_over_weight'], '.3f')}, <F_z>/weight {_num(b['force_z_over_weight'], '.3f')}, "
            f"height oscillation period {_num(b['bed_height_period_s'], '.3g', ' s')} (spectral), "
            f"{_num(b['bed_height_period_crossings_s'], '.3g', ' s')} over {b['bed_height_cycles']} cycles (mean crossings), "
            f"rms {1e3 * b['bed_height_rms']:.2f} mm")


def _bed_only(args, model) -> int:
    """A run without a resolved force on its spheres (CFD-DEM, granular) has none to test closures
    against: its bed statistics only."""
    from .analysis import bed_statistics

    summary = {"model": model.name, "bed": bed_statistics(args.run, t_start=args.t_start, t_end=args.t_end)}
    if args.json:
        print(json.dumps(json_safe(summary)))
    else:
        print(f"{args.run}: a {model.name} run (the a-priori closure test needs a DNS bed run); bed statistics")
        print(_bed_line(summary["bed"]))
    return 0


def json_safe(x):
    """``x`` with every non-finite float replaced by ``None`` (strict JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _num(x, fmt: str, unit: str = "") -> str:
    return "n/a" if x is None else format(x, fmt) + unit


def _cmd_validate(args) -> int:
    from .cases import CASES

    fn, options = CASES[args.case]
    kwargs = {name: getattr(args, name) for name, *_ in options}
    try:
        out = fn(**kwargs)
    except ValueError as exc:
        return _fail(str(exc))
    except RuntimeError as exc:  # the case's run went unstable or ran out of a capacity (step and quantity named)
        return _fail(f"validate {args.case}: {exc}", EXIT_UNSTABLE)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"case {out['case']}  ({out['wall_s']:.2f} s)")
        for key in ("params", "measured", "reference", "error"):
            print(f"  {key}:")
            for k, v in out[key].items():
                print(f"    {k}: {v}")
    return 0


def _cmd_sensitivity(args) -> int:
    from .config import ConfigError, load_config
    from .sensitivity import sensitivity

    try:
        cfg = load_config(args.config)
        if args.checkpoints is not None and args.checkpoints < 1:
            raise ConfigError(f"--checkpoints {args.checkpoints}: must be >= 1")
        out = sensitivity(cfg, args.objective, args.wrt, window=args.window, steps=args.steps, mode=args.mode,
                          segment=args.segment, checkpointing=args.checkpointing, checkpoints=args.checkpoints)
    except ConfigError as exc:
        return _fail(str(exc))
    if args.json:
        print(json.dumps({k: out[k] for k in ("objective", "value", "gradient", "wall_s")}))
    else:
        t0, t1 = out["window"]
        print(f"{out['objective']} averaged over {t0:g}-{t1:g} s ({out['steps']} steps, {out['mode']} mode, {out['wall_s']:.2f} s):"
              f" {out['value']:.6g}")
        for k, g in out["gradient"].items():
            print(f"  d/d {k}: {g:.6g}")
    return 0


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        self.exit(EXIT_BAD_INPUT, f"error: {message} (see '{self.prog} --help')\n")


def _add_analysis_parsers(sub) -> None:
    """The subcommands that read run files' results: analyze, join, calibrate."""
    a = sub.add_parser("analyze", help="a-priori test of DEM drag closures against a bed run's DNS forces")
    a.add_argument("run", help="run file (.h5) of a fluidized-bed run")
    a.add_argument("--out", help="output dataset (default RUN_analysis.nc)")
    a.add_argument("--t-start", type=float, default=0.0, help="skip snapshots before this time (s): the start-up")
    a.add_argument("--t-end", type=float, default=None, help="skip snapshots after this time (s); default: to the run's end")
    a.add_argument("--every", type=int, default=1, help="use every k-th snapshot")
    a.add_argument("--cell-diameters", type=float, default=3.0, help="DEM cell size in particle diameters (paper: ~3)")
    a.add_argument("--overwrite", action="store_true")
    a.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    a.add_argument("--compact", action="store_true",
                   help="write the vertical components only, in float32 (what the summary, calibrate and join use; ~6x smaller)")
    j = sub.add_parser("join", help="join the analysis datasets of a run's consecutive segments (runs from start files)")
    j.add_argument("analyses", nargs="+", help="analysis datasets of fluidbed analyze, one per segment")
    j.add_argument("--out", required=True, help="the joined dataset")
    j.add_argument("--t-start", type=float, default=0.0, help="skip records before this time (s): the start-up")
    j.add_argument("--t-end", type=float, default=None, help="skip records after this time (s)")
    j.add_argument("--overwrite", action="store_true")
    j.add_argument("--compact", action="store_true", help="write the joined dataset compact (see analyze --compact)")
    j.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    k = sub.add_parser("calibrate", help="fit a correction exp(a0 + a1 (1 - eps) + a2 T*) to a closure on fluidbed analyze's dataset")
    k.add_argument("analysis", help="the analysis dataset (RUN_analysis.nc) of fluidbed analyze")
    k.add_argument("--closure", default="beetstra", help="the closure to correct (default beetstra)")
    k.add_argument("--filter", default="exact", help="the porosity filter of the analysis (exact or gaussian)")
    k.add_argument("--json", action="store_true", help="print the fits as one JSON object")


def build_parser():
    from .cases import CASES

    p = _Parser(prog="fluidbed", description="Particle-resolved DNS of gas-fluidized beds (JAX)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="run a config")
    r.add_argument("config")
    r.add_argument("--out", default=None, help="output .h5 (default: run.output or runs/<name>.h5)")
    r.add_argument("--restart", default=None,
                   help="continue from this run file's checkpoint (appended to unless --out names another file), "
                        "or from a start file (.npz of fluidbed export-start) into a new run file")
    r.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    r.add_argument("--no-progress", action="store_true")
    r.add_argument("--log", action="store_true",
                   help="one line per snapshot on stderr: step, simulated time, wall seconds per step, CFL (for runs in the background)")
    r.add_argument("--distributed", action="store_true",
                   help="one of several processes started by a cluster launcher (srun, mpirun): join them with "
                        "jax.distributed, which reads the launcher's environment")
    # one of the local processes fluidbed run starts for run.processes > 1 (fluidbed_jax.distributed.launch_local)
    r.add_argument("--coordinator", default=None, help=argparse.SUPPRESS)
    r.add_argument("--process-id", type=int, default=None, help=argparse.SUPPRESS)
    r.add_argument("--num-processes", type=int, default=None, help=argparse.SUPPRESS)
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. cfd_dem.closure=ergun_wen_yu or domain.cells=[6,2,17] "
                        "(repeatable; give the same on --restart)")
    pl = sub.add_parser("plan", help="grid, steps, memory and stability numbers, without running")
    pl.add_argument("config")
    pl.add_argument("--json", action="store_true")
    _add_analysis_parsers(sub)
    s = sub.add_parser("sensitivity", help="gradient of a time-averaged diagnostic with respect to config keys")
    s.add_argument("config")
    s.add_argument("--objective", required=True, help="a diagnostic of the run file (e.g. kinetic_energy, bed_height_mean)")
    s.add_argument("--window", nargs=2, type=float, metavar=("T0", "T1"), default=None, help="averaging window (s); default the whole run")
    s.add_argument("--wrt", action="append", required=True, metavar="KEY", help="config key, e.g. fluid.viscosity (repeatable)")
    s.add_argument("--steps", type=int, default=None, help="steps to run (default run.steps)")
    s.add_argument("--mode", choices=("reverse", "forward"), default="reverse")
    s.add_argument("--segment", type=int, default=None, help="steps per recomputed segment (default about sqrt(steps); 0: store all)")
    s.add_argument("--checkpointing", choices=("segments", "recursive", "store"), default="segments",
                   help="reverse-mode memory: jax.checkpoint segments, diffrax's RecursiveCheckpointAdjoint, or every step stored")
    s.add_argument("--checkpoints", type=int, default=None, help="stored states for --checkpointing recursive (default diffrax's)")
    s.add_argument("--json", action="store_true", help='print {"objective", "value", "gradient", "wall_s"}')
    w = sub.add_parser("sweep", help="run the product of config values (vmapped where they share a compiled scene)")
    w.add_argument("config")
    w.add_argument("--set", action="append", required=True, metavar="KEY=V1,V2,...", help="a swept key and its values (repeatable)")
    w.add_argument("--steps", type=int, default=None, help="steps per member (default run.steps)")
    w.add_argument("--every", type=int, default=None, help="keep the diagnostics every K steps (default run.chunk)")
    w.add_argument("--out", default=None, help="output .h5 (default runs/<name>_sweep.h5)")
    w.add_argument("--overwrite", action="store_true")
    w.add_argument("--json", action="store_true")
    w.add_argument("--processes", type=int, default=1, help="split the members over N local processes (jax.distributed)")
    w.add_argument("--distributed", action="store_true",
                   help="one of several processes started by a cluster launcher: the members are split over them")
    w.add_argument("--share", default=None, help=argparse.SUPPRESS)  # I/N: one of the local processes of --processes N
    e = sub.add_parser("export-start", help="keep a run's last checkpoint as a small start file: the spheres exactly, "
                                            "the gas on a coarser grid (fluidbed_jax.starts)")
    e.add_argument("run", help="run file (.h5)")
    e.add_argument("--out", required=True, help="the start file (.npz); never overwritten")
    e.add_argument("--coarsen", type=int, default=2, help="the gas grid's coarsening factor (divides every cell count; default 2)")
    e.add_argument("--json", action="store_true")
    x = sub.add_parser("xdmf", help="(re)write RUN.xmf and RUN_mesh.h5 for ParaView, e.g. after a run was stopped")
    x.add_argument("run", help="run file (.h5)")
    v = sub.add_parser("validate", help="run a named validation case")
    vs = v.add_subparsers(dest="case", required=True, parser_class=_Parser)
    for name, (_, options) in CASES.items():
        c = vs.add_parser(name)
        for opt, typ, default, help_ in options:
            c.add_argument(f"--{opt.replace('_', '-')}", dest=opt, type=typ, default=default, help=help_)
        c.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings on the command line: one line each, ``warning: ...`` on stderr (no source line)."""
    print(f"warning: {message}", file=sys.stderr if file is None else file)


def main(argv=None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    args.argv = argv
    import warnings

    warnings.showwarning = _show_warning
    if getattr(args, "coordinator", None) is not None or getattr(args, "distributed", False):
        return _joined(args)
    return _command(args)


def _joined(args) -> int:
    """A command in one of several joined processes: a failure ends this process at once (a normal
    exit would wait for the others at JAX's shutdown barrier while they wait for it in a collective)."""
    import traceback

    from .distributed import exit_now

    try:
        rc = _command(args)
    except BaseException:
        traceback.print_exc()
        exit_now(1)
    if rc:
        exit_now(rc)
    return rc


def _command(args) -> int:
    if args.command == "run":
        return _cmd_run(args)
    if args.command == "analyze":
        return _cmd_analyze(args)
    if args.command == "plan":
        return _cmd_plan(args)
    if args.command == "sensitivity":
        return _cmd_sensitivity(args)
    if args.command == "xdmf":
        return _cmd_xdmf(args)
    if args.command == "join":
        return _cmd_join(args)
    if args.command == "export-start":
        return _cmd_export_start(args)
    if args.command == "sweep":
        return _cmd_sweep(args)
    if args.command == "calibrate":
        return _cmd_calibrate(args)
    return _cmd_validate(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
