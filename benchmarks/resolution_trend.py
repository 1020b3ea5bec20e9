"""One bed's statistics at several resolutions, the change between neighbouring resolutions against
its statistical error, and which quantities have converged.

    python benchmarks/resolution_trend.py A.json B.json [C.json ...] --d-over-h 6.5 8 10 [--filter exact]
        [--json OUT.json]

Each X.json is ``fluidbed analyze RUN.h5 --json`` of the same bed at one resolution, over the same
time window, coarsest first. For every quantity (2<z>, bed porosity, the rms of 2<z>, the
particle-averaged porosity, and ``eq1_total``, ``drag``, ``model_a`` per closure) the table gives
the value with its standard error at each resolution and the change to the next finer one, in
units of the two standard errors combined, ``z = |q_f - q_c| / sqrt(se_f^2 + se_c^2)``.

A quantity is called converged at the finest resolution when its last change is within two
combined standard errors (``z <= 2``: no change the runs' length can resolve) and, with three or
more resolutions, either the change before it was within two as well or the last is not larger
than it (a resolved change that is not growing). It is "changing" otherwise. Quantities without a standard error (the period, the rms) are listed without
a verdict. Every standard error is that of a correlated time series' mean (``fluidbed analyze``:
overlapping batch means), and the runs are independent, so two runs' errors add in quadrature.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

CLOSURES = {"ergun_wen_yu": "Ergun / Wen–Yu", "beetstra": "Beetstra", "tenneti": "Tenneti", "tang": "Tang"}
Z_CONVERGED = 2.0


def quantities(summary: dict, filt: str) -> dict:
    """``name -> (value, standard error or None, unit scale, format)`` for one analysis summary."""
    b = summary["bed"]
    m, se = b["mean"], b.get("sem", {})
    q = {
        "2⟨z⟩ (mm)": (m["bed_height_mean"], se.get("bed_height_mean"), 1e3, ".2f"),
        "bed porosity": (m["bed_porosity"], se.get("bed_porosity"), 1.0, ".3f"),
        "rms of 2⟨z⟩ (mm)": (b.get("bed_height_rms"), None, 1e3, ".2f"),
        "spectral period (s)": (b.get("bed_height_period_s"), None, 1.0, ".3f"),
        "particle-averaged porosity ⟨ε⟩": (summary["mean_porosity"][filt], None, 1.0, ".3f"),
    }
    for c, name in CLOSURES.items():
        r = summary["ratio"].get(f"{c}/{filt}")
        if r is None:
            continue
        for metric in ("eq1_total", "drag", "model_a"):
            q[f"{name} `{metric}`"] = (r[metric], r.get(f"{metric}_sem"), 1.0, ".3f")
    return q


def change(coarse: tuple, fine: tuple) -> dict | None:
    """The change from a coarser to a finer resolution and its size in combined standard errors."""
    (qc, sc, _, _), (qf, sf, _, _) = coarse, fine
    if qc is None or qf is None:
        return None
    out = {"delta": qf - qc}
    if sc is not None and sf is not None and (sc > 0 or sf > 0):
        out["z"] = abs(qf - qc) / math.hypot(sc, sf)
    return out


def verdict(changes: list) -> str:
    """``converged`` / ``changing`` from the changes between neighbouring resolutions (coarse to
    fine); ``n/a`` where the last change has no standard error."""
    last = changes[-1]
    if last is None or "z" not in last:
        return "n/a"
    if last["z"] > Z_CONVERGED:
        return "changing"
    before = changes[-2] if len(changes) > 1 else None
    if before is not None and before.get("z", math.inf) > Z_CONVERGED and abs(last["delta"]) > abs(before["delta"]):
        return "changing"
    return "converged"


def trend(summaries: list, d_over_h: list, filt: str = "exact") -> dict:
    """The table as data: per quantity, the values, standard errors, changes and the verdict."""
    qs = [quantities(s, filt) for s in summaries]
    rows = {}
    for name in qs[0]:
        if not all(name in q for q in qs):
            continue
        cells = [q[name] for q in qs]
        changes = [change(cells[i], cells[i + 1]) for i in range(len(cells) - 1)]
        rows[name] = {"d_over_h": d_over_h, "value": [c[0] for c in cells], "sem": [c[1] for c in cells],
                      "changes": changes, "verdict": verdict(changes), "scale": cells[0][2], "format": cells[0][3]}
    return rows


def _fmt(x, fmt, scale):
    return "n/a" if x is None else format(scale * x, fmt)


def markdown(rows: dict, windows: list) -> str:
    levels = rows[next(iter(rows))]["d_over_h"]
    head = ["quantity"] + [f"d/{g:g}" for g in levels]
    head += [f"d/{a:g} → d/{b:g}" for a, b in zip(levels, levels[1:])] + ["by the finest"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|",
             "| window | " + " | ".join(windows) + " |" + " |" * (len(head) - 1 - len(windows))]
    for name, r in rows.items():
        s, f = r["scale"], r["format"]
        vals = [_fmt(v, f, s) + ("" if e is None else f" ± {_fmt(e, f, s)}") for v, e in zip(r["value"], r["sem"])]
        chg = []
        for c in r["changes"]:
            if c is None:
                chg.append("n/a")
            else:
                chg.append(f"{s * c['delta']:+{f}}" + (f" ({c['z']:.1f} s.e.)" if "z" in c else ""))
        lines.append("| " + " | ".join([name] + vals + chg + [r["verdict"]]) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("analyses", nargs="+", help="JSON outputs of fluidbed analyze --json, coarsest first")
    ap.add_argument("--d-over-h", nargs="+", type=float, required=True, help="each analysis's d/h, in the same order")
    ap.add_argument("--filter", default="exact", choices=("exact", "gaussian"))
    ap.add_argument("--json", help="write the table as data to this file")
    a = ap.parse_args(argv)
    if len(a.analyses) < 2:
        ap.error(f"{len(a.analyses)} analysis given: a trend needs two or more resolutions")
    if len(a.d_over_h) != len(a.analyses):
        ap.error(f"--d-over-h: {len(a.d_over_h)} values for {len(a.analyses)} analyses")
    if any(not g > 0 for g in a.d_over_h) or any(b <= c for c, b in zip(a.d_over_h, a.d_over_h[1:])):
        ap.error(f"--d-over-h {' '.join(map(str, a.d_over_h))}: positive and increasing (coarsest first)")
    summaries = []
    for path in a.analyses:
        try:
            with open(path) as fh:
                summaries.append(json.load(fh))
            quantities(summaries[-1], a.filter)
        except OSError as exc:
            ap.error(f"analysis {path!r}: {exc.strerror}")
        except (ValueError, KeyError, TypeError) as exc:
            ap.error(f"analysis {path!r}: not a fluidbed analyze --json summary of a resolved bed ({type(exc).__name__}: {exc})")
    rows = trend(summaries, a.d_over_h, a.filter)
    windows = [f"{s['bed']['t_start']:.2f}–{s['bed']['t_end']:.2f} s" for s in summaries]
    print(markdown(rows, windows))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"windows": windows, "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
