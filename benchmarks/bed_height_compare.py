"""Mean bed height 2<z> of several bed runs against time, in one figure, with a reference height.

    python benchmarks/bed_height_compare.py RUN [RUN ...] --out FIG.png [--ref 29.0] [--labels A B]
        [--save-csv DIR]

Each RUN is a run file (.h5), whose 2<z> comes from its diagnostics (every chunk), or a series this
script saved before (.csv, columns ``t_s,bed_height_mean_mm``), so that a figure can be redrawn
after its run file is gone. ``--save-csv DIR`` writes each run file's series there as
``<run name>_bed_height.csv``. ``--ref`` (mm) draws a reference height, by default the paper's
time-mean 29.0 mm (Kriebitzsch et al. 2013), and ``--top`` (mm) the heights of top sieves or lids
to mark.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

import fluidbed_jax as fb

CSV_HEADER = "t_s,bed_height_mean_mm"


def read_series(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(t in s, 2<z> in mm) of a run file or of a saved series."""
    if path.endswith(".csv"):
        with open(path) as f:
            header = f.readline().strip()
        if header != CSV_HEADER:
            raise ValueError(f"{path!r}: header {header!r}, expected {CSV_HEADER!r}")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        return data[:, 0], data[:, 1]
    with fb.open_run(path) as ds:
        return ds["diag_time"].values, 1e3 * ds["bed_height_mean"].values


def save_series(path: str, t: np.ndarray, h_mm: np.ndarray) -> None:
    np.savetxt(path, np.column_stack([t, h_mm]), delimiter=",", fmt=("%.5f", "%.3f"), header=CSV_HEADER, comments="")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run files (.h5) or saved series (.csv)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--labels", nargs="+")
    ap.add_argument("--ref", type=float, default=29.0, help="reference height (mm); 0 for none")
    ap.add_argument("--top", type=float, nargs="*", default=[], help="heights to mark (mm), e.g. a sieve")
    ap.add_argument("--save-csv", metavar="DIR", help="write each run file's 2<z> series to DIR/<name>_bed_height.csv")
    a = ap.parse_args(argv)
    labels = a.labels or a.runs
    if len(labels) != len(a.runs):
        ap.error(f"--labels: {len(labels)} given for {len(a.runs)} runs")
    for run in a.runs:
        if not os.path.isfile(run):
            ap.error(f"run file {run!r}: not found")
    if a.save_csv and not os.path.isdir(a.save_csv):
        ap.error(f"--save-csv {a.save_csv!r}: not a directory")
    series = []
    for run in a.runs:
        try:
            series.append(read_series(run))
        except (ValueError, OSError) as exc:
            ap.error(f"run {run!r}: {exc}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.4))
    for run, label, (t, h) in zip(a.runs, labels, series):
        ax.plot(t, h, lw=1.2, label=label)
        if a.save_csv and not run.endswith(".csv"):
            name = os.path.splitext(os.path.basename(run))[0]
            path = os.path.join(a.save_csv, f"{name}_bed_height.csv")
            save_series(path, t, h)
            print(path)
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
