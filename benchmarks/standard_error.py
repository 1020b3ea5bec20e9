"""How well ``fluidbed_jax.analysis.standard_error`` (overlapping batch means, batches a fifth of the
window long) estimates the error of a correlated series' mean, on synthetic series
whose true error is sampled over many replicates: AR(1) series (correlation times tau = 5.7 and 39
samples) and damped oscillations (AR(2), periods 13.6 and 27.5 samples), at 60-1000 samples.

    python benchmarks/standard_error.py [--reps 3000] [--out benchmarks/results/standard_error.json]

Prints, per process and length, N / tau or the periods per window, and the rms estimate over the
true error (the standard deviation of the replicates' means).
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=3000)
    ap.add_argument("--out", default="benchmarks/results/standard_error.json")
    a = ap.parse_args(argv)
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
