"""The DNS pressure gradient through the paper's packed bed, fixed spheres, against Ergun and Beetstra.

    python benchmarks/packed_bed_dns.py [--config configs/paper_bed_d6.5.toml] [--d-over-dx 6.5 9.75]
        [--u0 0.05 0.25] [--mdf 1] [--scheme carried] [--steps 800] [--height 0.0268]
        [--out benchmarks/results/packed_bed_dns.jsonl]

The config's packing (``particles.init = "packed"``: its cached settled bed, 2000 spheres) is held
fixed in the config's box, cut to ``--height`` (the packing's top is at 22.2 mm), and the gas is
ramped over 1 ms to each ``--u0`` (superficial, m/s) and run ``--steps`` steps, with the forcing
``--scheme`` (``carried``: the retraction calibrated at each d/h; ``direct``: 0.3 h) and ``--mdf``
forcing passes (the carried scheme's steady state does not depend on them; more passes reach it in
fewer steps). The near-wall gas is measured twice: in the ring of cells next to the four side
walls, which thins with h, and within ``WALL_LAYER`` = d/3.25 of them (2, 3, 4 cells at d/6.5, 9.75,
13), a layer of fixed thickness whose share converges with h. The box must hold a
whole number of cells at every ``--d-over-dx``: the paper's box at d/6.5 (96 x 36 cells) is
144 x 54 at d/9.75 and 192 x 72 at d/13. Measured from the plane-averaged pressure at the last and
the middle snapshot: the gradient ``-dp/dz`` fitted over the bed's interior (``--slab``, away from
the distributor and the bed's top) and its change over the second half of the run (steadiness).
References at the slab's porosity (the spheres' exact volume in the slab): Ergun (1952), Ergun with
the wall correction of Mehta & Hawley (1969) for the box's hydraulic diameter, and Beetstra et al.
(2007) (``-dp/dz = 18 mu U0 phi F_A / (eps d^2)`` for fixed spheres, convention A). The two speeds
give ``-dp/dz = a U + b U^2`` and from it the speed at which the gradient carries the bed's
buoyant weight, ``(1 - eps)(rho_p - rho_f) g``: the DNS's minimum fluidization velocity at the
packed porosity, beside each closure's. One JSON line per case is appended to ``--out``; cases
already there are not rerun.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
from scipy.optimize import brentq

import fluidbed_jax as fb
from fluidbed_jax.closures import beetstra, ergun_wen_yu, sphere_box_volume
from fluidbed_jax.scene import packed_positions


def slab_porosity(pos, R, z0, z1, size):
    """Gas fraction of the slab z0 < z < z1 across the box: each sphere's exact volume in it."""
    lo = np.array([0.0, 0.0, z0])
    hi = np.array([size[0], size[1], z1])
    vol = sphere_box_volume(pos, R, lo[None, :], hi[None, :])
    return 1.0 - float(np.sum(vol)) / (size[0] * size[1] * (z1 - z0))


def mehta_hawley_gradient(eps, u, mu, rho, d, hydraulic_diameter):
    """Ergun's -dp/dz with the wall factor M = 1 + 4 d / (6 D_h (1 - eps)) (Mehta & Hawley 1969)."""
    m = 1.0 + 4.0 * d / (6.0 * hydraulic_diameter * (1.0 - eps))
    return 150.0 * mu * u * m * m * (1 - eps) ** 2 / (eps**3 * d * d) + 1.75 * rho * u * u * m * (1 - eps) / (eps**3 * d)


def closure_gradient(closure, eps, u, mu, rho, d):
    """-dp/dz through fixed spheres from a convention-A closure: 18 mu U phi F_A(eps, Re) / (eps d^2)."""
    re = rho * d * u / mu
    return 18.0 * mu * u * (1 - eps) * float(closure(eps, re)) / (eps * d * d)


# a wall layer of fixed thickness, whole cells at d/6.5, 9.75 and 13 (2, 3, 4 cells): its flux share
# converges to the bed's own near-wall share as h -> 0, while the one-cell ring thins with h
WALL_LAYER = 1e-3 / 3.25


def _ring(shape, k):
    ring = np.zeros(shape, bool)
    ring[:k, :] = ring[-k:, :] = True
    ring[:, :k] = ring[:, -k:] = True
    return ring


def measure(path, slab):
    """``(gradients, wall_share, max_w, layer_share, layer_cells)``: -dp/dz over the slab at each
    snapshot; at the last, the share of the slab's gas flux carried by the ring of cells next to the
    four side walls, max |w|, and the share carried within ``WALL_LAYER`` of the side walls."""
    with h5py.File(path, "r") as h:
        z = np.asarray(h["z"])
        inside = (z > slab[0]) & (z < slab[1])
        grads = [-np.polyfit(z[inside], np.asarray(h["p"][i]).mean(axis=(0, 1))[inside], 1)[0] for i in range(h["p"].shape[0])]
        zf = np.asarray(h["zf"])
        w = np.asarray(h["w"][-1])[:, :, (zf > slab[0]) & (zf < slab[1])]
    flux = w.sum(axis=2)
    share = lambda k: float(flux[_ring(w.shape[:2], k)].sum() / flux.sum())  # noqa: E731
    layer = int(round(WALL_LAYER / (zf[1] - zf[0])))
    return grads, share(1), float(np.abs(w).max()), share(layer), layer


def case(base, d_over_dx, u0, mdf, steps, height, slab, workdir, scheme="direct"):
    h0 = base.spacing[0]
    factor = d_over_dx * h0 / base.particles.diameter
    cells_xy = [n * factor for n in base.domain.cells[:2]]
    if any(abs(c - round(c)) > 1e-6 for c in cells_xy):
        raise SystemExit(f"--d-over-dx {d_over_dx}: the box holds {cells_xy[0]:.3f} x {cells_xy[1]:.3f} cells; "
                         "choose a resolution that divides it (e.g. 6.5, 9.75, 13 for the paper's box at d/6.5)")
    h = base.particles.diameter / d_over_dx
    nz = int(round(height / h))
    cells = [int(round(c)) for c in cells_xy] + [nz]
    size = [c * h for c in cells]
    chunk = steps // 4
    name = f"packed_dns_{d_over_dx:g}_{u0:g}_{mdf}_{scheme}"
    pos = packed_positions(base)
    posfile = Path(workdir) / "packing.npy"
    np.save(posfile, pos)
    cfg = base.replace({
        "run.name": name, "run.steps": steps, "run.chunk": chunk, "run.snapshot_every": 2, "domain.cells": cells,
        "domain.size": size, "boundary.inflow_velocity": u0, "boundary.inflow_ramp_time": 1e-3,
        "particles.motion": "fixed", "particles.init": "file", "particles.positions_file": str(posfile),
        "particles.top_sieve": False, "particles.sieve_gap": 0.0, "ib.iterations": mdf, "ib.scheme": scheme,
    })  # fmt: skip
    out = Path(workdir) / f"{name}.h5"
    t0 = time.perf_counter()
    fb.run(cfg, out, progress=False)
    wall = time.perf_counter() - t0
    grads, wall_share, max_w, layer_share, layer = measure(out, slab)
    out.unlink()
    ring_area = 1.0 - (cells[0] - 2) * (cells[1] - 2) / (cells[0] * cells[1])
    R = base.particles.diameter / 2
    eps = slab_porosity(pos, R, slab[0], slab[1], size)
    return {"d_over_dx": d_over_dx, "u0": u0, "mdf": mdf, "scheme": scheme, "retraction": cfg.ib.retraction, "steps": steps, "cells": cells, "slab": list(slab),
            "porosity": eps, "gradient": float(grads[-1]), "gradient_half": float(grads[-2]) if len(grads) > 2 else None,
            "wall_ring_flux_share": wall_share, "wall_ring_area_share": ring_area, "max_w": max_w, "wall_s": wall,
            "wall_layer_m": WALL_LAYER, "wall_layer_flux_share": layer_share,
            "wall_layer_area_share": float(_ring(cells[:2], layer).mean())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="configs/paper_bed_d6.5.toml")
    ap.add_argument("--d-over-dx", type=float, nargs="+", default=[6.5, 9.75])
    ap.add_argument("--u0", type=float, nargs="+", default=[0.05, 0.25])
    ap.add_argument("--mdf", type=int, nargs="+", default=[1])
    ap.add_argument("--scheme", choices=["carried", "direct"], default="carried")
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--height", type=float, default=0.0268, help="box height (m), above the packing's top")
    ap.add_argument("--slab", type=float, nargs=2, default=[0.004, 0.016], help="the bed's interior (m)")
    ap.add_argument("--out", default="benchmarks/results/packed_bed_dns.jsonl")
    ap.add_argument("--table-only", action="store_true")
    a = ap.parse_args(argv)
    base = fb.load_config(a.config)
    out = Path(a.out)
    rows = [json.loads(x) for x in out.read_text().splitlines() if x.strip()] if out.is_file() else []
    key = lambda r: (r["d_over_dx"], r["u0"], r["mdf"], r.get("scheme", "direct"), r["steps"])  # noqa: E731
    done = {key(r) for r in rows}
    if not a.table_only:
        with tempfile.TemporaryDirectory() as work:
            for res in a.d_over_dx:
                for mdf in a.mdf:
                    for u in a.u0:
                        if (res, u, mdf, a.scheme, a.steps) in done:
                            continue
                        r = case(base, res, u, mdf, a.steps, a.height, a.slab, work, a.scheme)
                        rows.append(r)
                        out.parent.mkdir(parents=True, exist_ok=True)
                        with out.open("a") as fh:
                            fh.write(json.dumps(r) + "\n")
                        print(f"d/dx {res:g} {a.scheme} passes {mdf} U0 {u:g}: -dp/dz = {r['gradient']:.1f} Pa/m "
                              f"(half-way {r['gradient_half']:.1f}), porosity {r['porosity']:.4f}, wall-ring flux share "
                              f"{r['wall_ring_flux_share']:.3f} of area {r['wall_ring_area_share']:.3f}, max |w| {r['max_w']:.3g}, "
                              f"{r['wall_s']:.0f} s", flush=True)
    table(rows, base)
    return 0


def table(rows, cfg):
    mu, rho, d = cfg.fluid.viscosity, cfg.fluid.density, cfg.particles.diameter
    g = 9.81
    lx, ly = cfg.domain.size[0], cfg.domain.size[1]
    dh = 4 * lx * ly / (2 * (lx + ly))
    print(f"hydraulic diameter {dh * 1e3:.2f} mm ({dh / d:.2f} d)")
    print("| d/dx | scheme | retraction (h) | passes | U0 (m/s) | porosity | DNS -dp/dz (Pa/m) | change over the 2nd half | Ergun | Ergun, wall-corrected | Beetstra | DNS / Ergun | DNS / wall-corrected | DNS / Beetstra | flux share of the wall ring (its area) | within d/3.25 of the side walls (its area) | max |w| / U0 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r.get("scheme", "direct"), r["mdf"], r["d_over_dx"], r["u0"])):
        e, u = r["porosity"], r["u0"]
        er = closure_gradient(ergun_wen_yu, e, u, mu, rho, d)
        mh = mehta_hawley_gradient(e, u, mu, rho, d, dh)
        be = closure_gradient(beetstra, e, u, mu, rho, d)
        ch = (r["gradient"] - r["gradient_half"]) / r["gradient"] if r.get("gradient_half") else math.nan
        layer = (f"{r['wall_layer_flux_share']:.3f} ({r['wall_layer_area_share']:.3f})" if "wall_layer_flux_share" in r
                 else "n/a")
        print(f"| {r['d_over_dx']:g} | {r.get('scheme', 'direct')} | {r.get('retraction', 0.3):.3f} | {r['mdf']} | {u:g} | {e:.4f} | {r['gradient']:.1f} | {ch:+.1e} | {er:.1f} | {mh:.1f} | {be:.1f} | "
              f"{r['gradient'] / er:.3f} | {r['gradient'] / mh:.3f} | {r['gradient'] / be:.3f} | "
              f"{r['wall_ring_flux_share']:.3f} ({r['wall_ring_area_share']:.3f}) | {layer} | {r['max_w'] / u:.1f} |")
    # minimum fluidization: -dp/dz = a U + b U^2 through the two speeds, equal to the bed's buoyant weight
    groups = {}
    for r in rows:
        groups.setdefault((r.get("scheme", "direct"), r["d_over_dx"], r["mdf"]), []).append(r)
    rho_p = cfg.particles.density
    print("| scheme | d/dx | passes | porosity | U_mf, DNS (m/s) | Ergun | Ergun, wall-corrected | Beetstra |")
    print("|---|---|---|---|---|---|---|---|")
    for (scheme, res, mdf), rs in sorted(groups.items()):
        rs = sorted(rs, key=lambda r: r["u0"])
        if len(rs) < 2:
            continue
        (u1, g1), (u2, g2) = (rs[0]["u0"], rs[0]["gradient"]), (rs[-1]["u0"], rs[-1]["gradient"])
        b = (g2 / u2 - g1 / u1) / (u2 - u1)
        a_ = g1 / u1 - b * u1
        e = float(np.mean([r["porosity"] for r in rs]))
        need = (1 - e) * (rho_p - rho) * g
        dns = brentq(lambda u: a_ * u + b * u * u - need, 1e-4, 5.0)
        erg = brentq(lambda u: closure_gradient(ergun_wen_yu, e, u, mu, rho, d) - need, 1e-4, 5.0)
        emh = brentq(lambda u: mehta_hawley_gradient(e, u, mu, rho, d, dh) - need, 1e-4, 5.0)
        bee = brentq(lambda u: closure_gradient(beetstra, e, u, mu, rho, d) - need, 1e-4, 5.0)
        print(f"| {scheme} | {res:g} | {mdf} | {e:.4f} | {dns:.3f} | {erg:.3f} | {emh:.3f} | {bee:.3f} |")


if __name__ == "__main__":
    sys.exit(main())
