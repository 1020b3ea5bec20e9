"""The paper's table beside one or more bed analyses: bed height, porosity, forces over the weight,
the oscillation, and the three force ratios per closure with their standard errors.

    python benchmarks/paper_table.py ANALYSIS.json [ANALYSIS.json ...] [--labels A B ...]
        [--area-scale S] [--filter exact]

Each ANALYSIS.json is the output of ``fluidbed analyze RUN.h5 --json``. The paper's column is
Kriebitzsch et al. (2013): mean fluidized bed height 29.0 mm, porosity 0.563, a wave-like periodic
expansion, and the DEM force ~33 % below the DNS force (a ratio of ~0.67) for Ergun / Wen-Yu and
Beetstra. ``--area-scale`` multiplies the heights to compare beds of different cross-sections
(a bed of the same porosity in a cross-section ``A`` stands ``A / A_paper`` times as high as in the
paper's: 0.987 for the 14.77 x 5.54 mm box of d/6.5). Values ``+-`` are standard deviations over
time for the bed's state and standard errors of the time mean (in brackets, or after the ratio)
otherwise; ``n/a`` where the window is too short for one.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from fluidbed_jax.references import SEED

CLOSURE_NAMES = {"ergun_wen_yu": "Ergun / Wen–Yu", "beetstra": "Beetstra", "tenneti": "Tenneti", "tang": "Tang"}
PAPER_RATIO = {"ergun_wen_yu": f"≈ {1 - SEED.dem_force_deficit:.2f}", "beetstra": f"≈ {1 - SEED.dem_force_deficit:.2f}"}


def _f(x, fmt, scale=1.0):
    return "n/a" if x is None else format(scale * x, fmt)


def columns(summary: dict, area_scale: float, filt: str) -> dict:
    """The table's rows for one analysis summary, by row name."""
    b = summary["bed"]
    m, sd, se = b["mean"], b["std"], b.get("sem", {})
    h = 1e3 * area_scale
    rows = {
        "window": f"{b['t_start']:.2f}–{b['t_end']:.2f} s ({summary['snapshots']} snapshots, {b['samples']} diagnostics)",
        "2⟨z⟩": f"{_f(m['bed_height_mean'], '.1f', h)} ± {_f(sd['bed_height_mean'], '.1f', h)} mm "
                f"(s.e. {_f(se.get('bed_height_mean'), '.1f', h)}; 99 % height {_f(m['bed_height_99'], '.1f', h)} mm)",
        "bed porosity": f"{m['bed_porosity']:.3f} ± {sd['bed_porosity']:.3f} (s.e. {_f(se.get('bed_porosity'), '.3f')})",
        "Δp / W; gas force on the spheres / W": f"{_f(b['pressure_drop_over_weight'], '.2f')}; {_f(b['force_z_over_weight'], '.2f')}",
        "oscillation": f"rms {_f(b['bed_height_rms'], '.1f', 1e3)} mm; spectral period {_f(b['bed_height_period_s'], '.2f')} s; "
                       f"mean-crossing cycles: {b['bed_height_cycles']} ({_f(b['bed_height_period_crossings_s'], '.2f')} s each)",
    }
    for c, name in CLOSURE_NAMES.items():
        r = summary["ratio"].get(f"{c}/{filt}")
        if r is None:
            continue
        rows[f"{name}: `eq1_total` (`drag`, `model_a`); equilibrium prediction"] = (
            f"{r['eq1_total']:.3f} ± {_f(r.get('eq1_total_sem'), '.3f')} ({r['drag']:.3f}, {r['model_a']:.3f}); "
            f"{_f(r['equilibrium_prediction'], '.3f')}")
    rows["particle-averaged local porosity ⟨ε⟩"] = f"{summary['mean_porosity'][filt]:.3f}"
    return rows


def paper_column() -> dict:
    rows = {"window": "", "2⟨z⟩": f"{1e3 * SEED.bed_height_dns:.1f} mm", "bed porosity": f"{SEED.porosity_dns:.3f}",
            "Δp / W; gas force on the spheres / W": "", "oscillation": "wave-like periodic expansion"}
    for c, name in CLOSURE_NAMES.items():
        rows[f"{name}: `eq1_total` (`drag`, `model_a`); equilibrium prediction"] = PAPER_RATIO.get(c, "")
    rows["particle-averaged local porosity ⟨ε⟩"] = ""
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("analyses", nargs="+", help="JSON outputs of fluidbed analyze --json")
    ap.add_argument("--labels", nargs="+")
    ap.add_argument("--area-scale", type=float, default=1.0, help="factor on the heights (e.g. 0.987)")
    ap.add_argument("--filter", default="exact", choices=("exact", "gaussian"))
    a = ap.parse_args(argv)
    labels = a.labels or [os.path.basename(p) for p in a.analyses]
    if len(labels) != len(a.analyses):
        ap.error(f"--labels: {len(labels)} given for {len(a.analyses)} analyses")
    if not a.area_scale > 0:
        ap.error(f"--area-scale {a.area_scale}: must be > 0")
    cols = []
    for path in a.analyses:
        try:
            with open(path) as f:
                summary = json.load(f)
            cols.append(columns(summary, a.area_scale, a.filter))
        except OSError as exc:
            ap.error(f"analysis {path!r}: {exc.strerror}")
        except (ValueError, KeyError, TypeError) as exc:
            ap.error(f"analysis {path!r}: not a fluidbed analyze --json summary of a resolved bed ({type(exc).__name__}: {exc})")
    paper = paper_column()
    print("| quantity | paper | " + " | ".join(labels) + " |")
    print("|---" * (2 + len(labels)) + "|")
    for row in paper:
        print(f"| {row} | {paper[row]} | " + " | ".join(c.get(row, "") for c in cols) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
