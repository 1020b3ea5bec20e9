"""The calibrated marker retraction ``r_d(d/h)`` of the carried scheme.

The regularised delta kernel spreads the no-slip condition over about one grid spacing on either side
of the marker shell, so a sphere whose markers sit on its surface acts larger than it is, by a
fraction of ``h`` (Breugem, J. Comput. Phys. 231, 2012; Tang, Kriebitzsch, Peters, van der Hoef &
Kuipers, Int. J. Multiphase Flow 62, 2014, calibrate the same effect as a hydrodynamic diameter). The
carried scheme holds no-slip at the shell exactly at a steady state, whatever ``dt``, so the steady
drag depends only on where the shell sits: moving the markers inward by ``r_d`` grid spacings
corrects the effective diameter. ``r_d`` is calibrated per ``d/h`` so that the steady drag of static
random arrays (phi = 0.437, Re = 33.3, 64 spheres, three packings, roma3, float32) equals the
grid-converged drag, 0.980 x Beetstra (Richardson extrapolation of r_d = 0.3 h runs at d/9.9, 13.9
and 20, apparent order 2.5; see :data:`SOURCE`). The table is interpolated linearly in ``d/h`` and
no value is given outside it.
"""

from __future__ import annotations

import numpy as np

# (d/h, r_d in grid spacings) for roma3 and the carried scheme; SOURCE says how each was measured
TABLE: tuple[tuple[float, float], ...] = (
    (4.00, 0.719),
    (4.94, 0.590),
    (5.88, 0.523),
    (6.59, 0.493),
    (8.00, 0.449),
    (9.89, 0.420),
    (13.89, 0.379),
)
SOURCE = "benchmarks/ib_convergence.py calibrate, rows in benchmarks/results/ib_convergence.jsonl"
KERNEL = "roma3"
# the retraction of the direct scheme, whose steady drag depends on dt and which is not calibrated
DIRECT_RETRACTION = 0.3


def table_range() -> tuple[float, float]:
    return TABLE[0][0], TABLE[-1][0]


def calibrated_retraction(d_over_h: float, kernel: str = KERNEL) -> float:
    """``r_d`` (grid spacings) at ``d/h``, linear between the table's points.

    Raises ValueError for another kernel or a ``d/h`` outside the table, naming what is allowed."""
    if kernel != KERNEL:
        raise ValueError(f"the retraction is calibrated for the {KERNEL} kernel only, not {kernel!r}; give it explicitly")
    lo, hi = table_range()
    if not lo - 1e-6 <= d_over_h <= hi + 1e-6:
        raise ValueError(f"d/h = {d_over_h:.3g} is outside the calibrated retraction table ({lo:g} <= d/h <= {hi:g}); "
                         "give the retraction explicitly or change the resolution")
    x, y = zip(*TABLE)
    return float(np.interp(d_over_h, x, y))
