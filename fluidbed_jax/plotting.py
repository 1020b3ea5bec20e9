"""PNG figures of a run (matplotlib, Agg backend: no screen needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_run(ds, png) -> Path:
    """Diagnostics against time and the last snapshot's vertical velocity in the mid x–z plane."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    t = np.asarray(ds["diag_time"])
    axes[0].plot(t, np.asarray(ds["kinetic_energy"]), label="kinetic energy (J)")
    axes[0].set_xlabel("t (s)")
    axes[0].set_ylabel("kinetic energy (J)")
    ax2 = axes[0].twinx()
    ax2.plot(t, np.asarray(ds["max_velocity"]), "C1", label="max |u| (m/s)")
    ax2.set_ylabel("max |u| (m/s)", color="C1")
    axes[1].semilogy(t, np.maximum(np.asarray(ds["relative_divergence"]), 1e-300), label="max|div u| h / max|u|")
    axes[1].semilogy(t, np.maximum(np.abs(np.asarray(ds["outflow_minus_inflow"])), 1e-300), label="|outflow - inflow| (m³/s)")
    axes[1].set_xlabel("t (s)")
    axes[1].legend(fontsize=8)
    axes[1].set_title("mass conservation")
    if "w" in ds and ds.sizes.get("time", 0) > 0:
        w = ds["w"].isel(time=-1)
        mid = w.sizes["y"] // 2
        sl = np.asarray(w.isel(y=mid)).T
        ext = [float(ds["x"][0]) - 0.5 * float(ds["x"][1] - ds["x"][0]), float(ds["x"][-1]) + 0.5 * float(ds["x"][1] - ds["x"][0]),
               float(ds["zf"][0]), float(ds["zf"][-1])]
        im = axes[2].imshow(sl, origin="lower", extent=[e * 1e3 for e in ext], aspect="auto", cmap="viridis")
        fig.colorbar(im, ax=axes[2], label="w (m/s)")
        axes[2].set_xlabel("x (mm)")
        axes[2].set_ylabel("z (mm)")
        axes[2].set_title(f"w at mid-y, t = {float(ds['time'][-1]):.4g} s")
    fig.tight_layout()
    png = Path(png)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png
