"""A sphere settling in silicon oil (ten Cate et al. 2002) at rho_p / rho_f = 1.15–1.17: the free-sphere
coupling below the density ratio where the explicit rigid-body inner-fluid estimate of Uhlmann (2005)
goes unstable.

    python benchmarks/ten_cate.py [--experiments E1 E2 E3 E4] [--d-over-dx 6 8] [--scheme carried] [--resume]
    python benchmarks/ten_cate.py --report

Each point is ``fluidbed validate ten-cate --experiment E --d-over-dx N --scheme S --json`` (d = 15 mm,
100 x 100 x 160 mm box, centre released 120 mm above the bottom, roma3, two forcing passes, float64;
the retraction calibrated at the d/h for ``carried``, 0.3 h for ``direct``); rows go to
``benchmarks/results/ten_cate.jsonl`` (rows without a scheme are the direct scheme's).
"""

import argparse
import json
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from fluidbed_jax.cases.settling import TEN_CATE, ten_cate  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "ten_cate.jsonl"


def rows():
    if not OUT.exists():
        return []
    return [json.loads(line) for line in OUT.read_text().splitlines() if line.strip()]


def _scheme(r):
    return r["params"].get("scheme", "direct")


def report():
    print("| scheme | retraction (h) | experiment | Re (measured) | d/h | cells | steps | u_max (m/s) | u_inf measured (m/s) | error | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in sorted(rows(), key=lambda r: (_scheme(r), r["params"]["experiment"], r["params"]["d_over_dx"])):
        p, m = r["params"], r["measured"]
        print(f"| {_scheme(r)} | {p.get('retraction', 0.3):.3f} | {p['experiment']} | {r['reference']['re']:.1f} | {p['d_over_dx']:g} | "
              f"{'x'.join(map(str, p['cells']))} | "
              f"{p['steps']} | {m['u_max']:.4f} | {r['reference']['u_inf']:.3f} | "
              f"{100 * r['error']['u_max_relative']:+.1f} % | {r['wall_s']:.0f} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--experiments", nargs="+", default=list(TEN_CATE), choices=list(TEN_CATE))
    ap.add_argument("--d-over-dx", nargs="+", type=float, default=[8.0])
    ap.add_argument("--scheme", default="carried", choices=["carried", "direct"])
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--report", action="store_true")
    a = ap.parse_args(argv)
    if a.report:
        report()
        return 0
    done = {(_scheme(r), r["params"]["experiment"], r["params"]["d_over_dx"]) for r in rows()} if a.resume else set()
    OUT.parent.mkdir(exist_ok=True)
    for dh in a.d_over_dx:
        for e in a.experiments:
            if (a.scheme, e, dh) in done:
                continue
            r = ten_cate(experiment=e, d_over_dx=dh, scheme=a.scheme)
            with open(OUT, "a") as fh:
                fh.write(json.dumps(r) + "\n")
            print(json.dumps(r), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
