"""Study (d): calibrate a correction to the DEM closure on the a-priori DNS dataset, then run the
unresolved CFD-DEM bed with it and compare the bed with the DNS's.

    python benchmarks/calibration.py DNS_RUN.h5 CFDDEM_CONFIG [--set KEY=VALUE ...] [--baseline CFDDEM_RUN.h5]
        [--t-start 0.1] [--forms constant porosity-temperature] [--filter exact] [--runs-dir runs]
        [--out benchmarks/results/calibration_<dns>.json]

1. The a-priori dataset of the DNS run (``fluidbed analyze``'s ``DNS_RUN_analysis.nc``, computed and
   written beside the run when absent) from ``--t-start`` on.
2. The correction ``c(phi, T*) = exp(a0 + a1 phi + a2 T*)`` on the CFD-DEM config's closure
   (:func:`fluidbed_jax.calibration.fit`, Levenberg–Marquardt on the per-particle vertical forces)
   for each form: ``constant`` (a0 alone, the paper's remedy of a constant factor on the closure),
   ``porosity`` and ``porosity-temperature``. Each form is also fitted on the first half of the
   snapshots and scored on the second (a held-out check that the fit is not of one state's noise).
3. The CFD-DEM run of the config with each form's coefficients (``cfd_dem.correction``), written
   to ``RUNS_DIR/<config name>_<form>.h5`` (continued with ``--restart`` when a shorter one is
   there), beside the uncorrected run (``--baseline``, or ``RUNS_DIR/<config name>.h5``; run when
   absent).
4. Bed statistics of each run from ``--t-start`` on (mean bed height 2<z>, bed porosity, pressure
   drop over the weight, bed-height period and rms), a JSON record and a figure of the bed heights.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

import fluidbed_jax as fb  # noqa: E402
from fluidbed_jax.analysis import analyze, bed_statistics  # noqa: E402
from fluidbed_jax.calibration import FORMS, correction, dataset_arrays, fit  # noqa: E402
from fluidbed_jax.cli import _parse_overrides  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def analysis_dataset(dns: Path, t_start: float) -> xr.Dataset:
    """The a-priori dataset of a DNS run from ``t_start`` on (read when the file beside the run covers it)."""
    path = dns.with_name(dns.stem + "_analysis.nc")
    if path.exists():
        a = xr.load_dataset(path, engine="h5netcdf")
        with fb.open_run(dns) as ds:
            want = ds["time"].values[(ds["time"].values >= t_start) & (ds["step"].values > 0)]
        if len(a["time"]) == len(want) and np.allclose(a["time"].values, want):
            return a
        print(f"{path} does not cover the snapshots from t = {t_start} s: analysing again")
    a, _ = analyze(dns, t_start=t_start)
    tmp = path.with_name(path.name + ".partial")
    a.to_netcdf(tmp, engine="h5netcdf")
    tmp.replace(path)
    return a


def score(data: dict, coef) -> dict:
    """Loss and ``eq1_total`` of a correction on a dataset (:func:`dataset_arrays`)."""
    c = np.asarray(correction(np.asarray(coef, float), data["porosity"], data["temperature"]))
    scale = np.mean(data["F_dns"]) ** 2
    return {"loss": float(np.mean((data["F_dns"] - c * data["F_dem"]) ** 2) / scale),
            "eq1_total": float(np.mean(c * data["F_dem"]) / np.mean(data["F_dns"]))}


def fits(a: xr.Dataset, closure: str, filt: str, forms) -> dict:
    data = dataset_arrays(a, closure, filt)
    n = len(a["time"])
    first, second = (dataset_arrays(a.isel(time=s), closure, filt) for s in (slice(0, n // 2), slice(n // 2, n)))
    out = {}
    for form in forms:
        f = fit(data, form)
        half = fit(first, form)
        f["held_out"] = {"coefficients_first_half": half["coefficients"], "second_half_uncorrected": score(second, [0.0]),
                         "second_half_with_first_half_fit": score(second, half["coefficients"]),
                         "second_half_with_full_fit": score(second, f["coefficients"])}
        out[form] = f
    out["_samples"] = {"snapshots": n, "mean_porosity": float(np.mean(data["porosity"])),
                       "mean_temperature": float(np.mean(data["temperature"]))}
    return out


def cfd_dem_run(cfg, path: Path) -> Path:
    """Run (or continue) a CFD-DEM config to its ``run.steps`` at ``path``."""
    if path.exists():
        with fb.open_run(path) as ds:
            done = int(ds["diag_step"].values[-1])
            have = fb.run_config(ds)["cfd_dem"].get("correction", [0.0, 0.0, 0.0])
        if not np.allclose(have, cfg.cfd_dem.correction, rtol=1e-5, atol=1e-6):
            raise SystemExit(f"{path}: ran with cfd_dem.correction = {have}, not {list(cfg.cfd_dem.correction)}")
        if done >= cfg.run.steps:
            return path
        fb.run(cfg, restart=path)
    else:
        fb.run(cfg, path)
    return path


def bed_row(path: Path, t_start: float) -> dict:
    b = bed_statistics(path, t_start=t_start)
    m, s = b["mean"], b["std"]
    return {"run": str(path), "t": [b["t_start"], b["t_end"]],
            "bed_height_mm": 1e3 * m["bed_height_mean"], "bed_height_std_mm": 1e3 * s["bed_height_mean"],
            "bed_porosity": m.get("bed_porosity"), "pressure_drop_over_weight": b["pressure_drop_over_weight"],
            "period_s": b["bed_height_period_s"], "period_crossings_s": b["bed_height_period_crossings_s"],
            "rms_mm": 1e3 * b["bed_height_rms"]}


def figure(rows: dict, out: Path, t_start: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.5, 3.6))
    for label, r in rows.items():
        with fb.open_run(r["run"]) as ds:
            t, h = ds["diag_time"].values, 1e3 * ds["bed_height_mean"].values
        ax.plot(t, h, lw=1.6 if label == "DNS" else 1.0, color="k" if label == "DNS" else None,
                label=f"{label}: {r['bed_height_mm']:.1f} mm")
    ax.axvline(t_start, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("bed height 2<z> (mm)")
    ax.legend(fontsize=8, frameon=False, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dns", type=Path)
    ap.add_argument("config", type=Path)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override, as fluidbed run --set")
    ap.add_argument("--baseline", type=Path, default=None)
    ap.add_argument("--t-start", type=float, default=0.1)
    ap.add_argument("--forms", nargs="+", default=["constant", "porosity-temperature"], choices=list(FORMS))
    ap.add_argument("--filter", default="exact")
    ap.add_argument("--runs-dir", type=Path, default=ROOT / "runs")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    cfg = fb.load_config(args.config)
    if args.set:
        cfg = cfg.replace(_parse_overrides(args.set))
    closure = cfg.cfd_dem.closure
    out = args.out or ROOT / "benchmarks" / "results" / f"calibration_{args.dns.stem}.json"

    t0 = time.perf_counter()
    a = analysis_dataset(args.dns, args.t_start)
    f = fits(a, closure, args.filter, args.forms)
    print(f"a-priori fits on {f['_samples']['snapshots']} snapshots ({time.perf_counter() - t0:.0f} s):")
    for form in args.forms:
        r = f[form]
        h = r["held_out"]
        print(f"  {form:>22}: coefficients {np.round(r['coefficients'], 4).tolist()}, eq1_total {r['eq1_total_before']:.3f} -> "
              f"{r['eq1_total_after']:.3f}, loss {r['loss_before']:.3f} -> {r['loss_after']:.3f}; held-out second half "
              f"eq1_total {h['second_half_uncorrected']['eq1_total']:.3f} -> {h['second_half_with_first_half_fit']['eq1_total']:.3f}")

    rows = {"DNS": bed_row(args.dns, args.t_start)}
    base = args.baseline or args.runs_dir / f"{cfg.run.name}.h5"
    rows["CFD-DEM"] = bed_row(cfd_dem_run(cfg, base), args.t_start)
    for form in args.forms:
        coef = [round(c, 6) for c in f[form]["coefficients"]]
        name = f"{cfg.run.name}_{form}"
        run_cfg = cfg.replace({"cfd_dem.correction": coef, "run.name": name, "run.output": ""})
        tc = time.perf_counter()
        path = cfd_dem_run(run_cfg, args.runs_dir / f"{name}.h5")
        rows[f"CFD-DEM, {form} correction"] = dict(bed_row(path, args.t_start), coefficients=coef,
                                                   wall_s=time.perf_counter() - tc)
    for label, r in rows.items():
        print(f"  {label:>40}: 2<z> {r['bed_height_mm']:.2f} +- {r['bed_height_std_mm']:.2f} mm, porosity "
              f"{r['bed_porosity']:.3f}, dp/W {r['pressure_drop_over_weight']:.3f}, period {r['period_s']} s "
              f"(mean-crossings {r['period_crossings_s']} s), rms {r['rms_mm']:.2f} mm")
    fig = ROOT / "benchmarks" / "figures" / f"calibration_{args.dns.stem}.png"
    figure(rows, fig, args.t_start)
    rec = {"dns": str(args.dns), "config": str(args.config), "closure": closure, "filter": args.filter,
           "t_start": args.t_start, "fits": f, "beds": rows, "figure": str(fig.relative_to(ROOT))}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rec, indent=1, default=lambda x: None if isinstance(x, float) and math.isnan(x) else x))
    print(f"wrote {out} and {fig}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
