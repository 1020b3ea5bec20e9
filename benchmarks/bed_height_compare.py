"""Mean bed height 2<z> of several bed runs against time, in one figure, with a reference height.

    python benchmarks/bed_height_compare.py RUN.h5 [RUN.h5 ...] --out FIG.png [--ref 29.0] [--labels A B]

Each run's 2<z> comes from its diagnostics (every chunk); ``--ref`` (mm) draws a reference height,
by default the paper's time-mean 29.0 mm (Kriebitzsch et al. 2013), and ``--top`` (mm) the heights
of top sieves or lids to mark.
"""

from __future__ import annotations

import argparse
import os

import fluidbed_jax as fb


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--labels", nargs="+")
    ap.add_argument("--ref", type=float, default=29.0, help="reference height (mm); 0 for none")
    ap.add_argument("--top", type=float, nargs="*", default=[], help="heights to mark (mm), e.g. a sieve")
    a = ap.parse_args(argv)
    labels = a.labels or a.runs
    if len(labels) != len(a.runs):
        ap.error(f"--labels: {len(labels)} given for {len(a.runs)} runs")
    for run in a.runs:
        if not os.path.isfile(run):
            ap.error(f"run file {run!r}: not found")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.4))
    for run, label in zip(a.runs, labels):
        with fb.open_run(run) as ds:
            ax.plot(ds["diag_time"].values, 1e3 * ds["bed_height_mean"].values, lw=1.2, label=label)
    if a.ref:
        ax.axhline(a.ref, color="k", ls="--", lw=1, label=f"paper, time mean {a.ref:g} mm")
    for z in a.top:
        ax.axhline(z, color="0.5", ls=":", lw=1)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("2<z> (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(a.out)


if __name__ == "__main__":
    main()
