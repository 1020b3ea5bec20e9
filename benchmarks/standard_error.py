"""How well ``fluidbed_jax.analysis.standard_error`` (overlapping batch means, batches a fifth of the
window long) estimates the error of a correlated series' mean, on synthetic series
whose true error is sampled over many replicates: AR(1) series (correlation times tau = 5.7 and 39
samples) and damped oscillations (AR(2), periods 13.6 and 27.5 samples), at 60-1000 samples.

    python benchmarks/standard_error.py [--reps 3000] [--out benchmarks/results/standard_error.json]
    python benchmarks/standard_error.py --series SERIES.csv [--t-start T0] [--t-end T1]

Prints, per process and length, N / tau or the periods per window, and the rms estimate over the
true error (the standard deviation of the replicates' means). With ``--series``, a CSV time series
(first column the time in s, a header row naming the columns, as ``results/cpu_bed_timeseries.csv``
or ``bed_height_compare.py --save-csv`` writes) instead: per column over the window, its mean,
standard deviation, standard error and effective sample count.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from fluidbed_jax.analysis import standard_error

# name: (AR coefficients, what one window holds per sample: 1/tau for AR(1), 1/period for AR(2))
PROCESSES = {
    "AR(1), rho = 0.7": ([0.7], 0.3 / 1.7),
    "AR(1), rho = 0.95": ([0.95], 0.05 / 1.95),
    "AR(2) oscillation, period 13.6": ([1.6, -0.8], math.acos(1.6 / (2 * math.sqrt(0.8))) / (2 * math.pi)),
    "AR(2) oscillation, period 27.5": ([1.9, -0.95], math.acos(1.9 / (2 * math.sqrt(0.95))) / (2 * math.pi)),
}


def series(coefs, n, reps, rng, burn=500):
    e = rng.standard_normal((reps, n + burn))
    x = np.zeros_like(e)
    for i in range(len(coefs), n + burn):
        x[:, i] = sum(c * x[:, i - j - 1] for j, c in enumerate(coefs)) + e[:, i]
    return x[:, burn:]


def series_errors(ap, path, t0, t1):
    """Print the time means of a CSV series' columns over [t0, t1] with their standard errors."""
    try:
        d = np.genfromtxt(path, delimiter=",", names=True)
    except (OSError, ValueError) as e:
        ap.error(f"--series {path}: cannot be read as a CSV time series with a header row ({e})")
    names = d.dtype.names or ()
    if d.ndim != 1 or len(names) < 2:
        ap.error(f"--series {path}: needs a header row, a time column first and at least one data column")
    t = d[names[0]]
    m = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    if m.sum() < 10:
        ap.error(f"--series {path}: {int(m.sum())} samples in [{t0}, {t1}] s; at least 10 are needed")
    print(f"{path}: {int(m.sum())} samples, t = {t[m][0]:.3f}-{t[m][-1]:.3f} s")
    print("| column | mean | std | standard error | effective samples |")
    print("|---|---|---|---|---|")
    for k in names[1:]:
        x = d[k][m]
        sem, neff = standard_error(x)
        print(f"| {k} | {x.mean():.4g} | {x.std(ddof=1):.3g} | {sem:.3g} | {neff:.1f} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=3000)
    ap.add_argument("--out", default="benchmarks/results/standard_error.json")
    ap.add_argument("--series", help="a CSV time series to estimate the errors of, instead of the synthetic study")
    ap.add_argument("--t-start", type=float, default=-math.inf)
    ap.add_argument("--t-end", type=float, default=math.inf)
    a = ap.parse_args(argv)
    if a.series is not None:
        return series_errors(ap, a.series, a.t_start, a.t_end)
    if a.reps < 100:
        ap.error(f"--reps {a.reps}: at least 100 replicates are needed")
    rng = np.random.default_rng(5)
    rows = []
    print("| process | samples N | N / tau (AR(1)) or periods per window (AR(2)) | rms estimate / true error |")
    print("|---|---|---|---|")
    for name, (coefs, per_sample) in PROCESSES.items():
        for n in (60, 120, 240, 1000):
            x = series(coefs, n, a.reps, rng)
            truth = float(x.mean(axis=1).std(ddof=1))
            est = np.array([standard_error(xi)[0] for xi in x])
            q = float(np.sqrt(np.mean(est**2)) / truth)
            rows.append({"process": name, "samples": n, "windows": n * per_sample, "rms_over_true": q})
            print(f"| {name} | {n} | {n * per_sample:.1f} | {q:.2f} |")
    with open(a.out, "w") as f:
        json.dump({"reps": a.reps, "rows": rows}, f, indent=1)
    print(a.out)


if __name__ == "__main__":
    main()
