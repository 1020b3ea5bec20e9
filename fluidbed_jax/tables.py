"""The tables the config checks and the physics share, at the bottom floor: no jax, no physics
modules (config.py imports only these and the grid).

* the immersed boundary's kernels by name and their support widths (the kernel functions:
  :mod:`fluidbed_jax.ib.kernels`);
* the closure names (their formulas: :mod:`fluidbed_jax.closures.drag`);
* the CFD-DEM dense pressure solve's largest grid;
* the calibrated marker retraction ``r_d(d/h)`` of the carried scheme (its method:
  :mod:`fluidbed_jax.ib.retraction`).
"""


from __future__ import annotations

import numpy as np

# kernel name -> support width in grid spacings
KERNEL_SUPPORT: dict[str, int] = {"roma3": 3, "peskin4": 4}
CLOSURE_NAMES: tuple[str, ...] = ("ergun_wen_yu", "beetstra", "tenneti", "tang")
MAX_DENSE_CELLS = 4096  # CFD-DEM: the dense pressure operator has n_cells^2 entries


# (d/h, r_d in grid spacings) for roma3 and the carried scheme; RETRACTION_SOURCE says how each was measured
RETRACTION_TABLE: tuple[tuple[float, float], ...] = (
    (4.00, 0.719),
    (4.94, 0.590),
    (5.88, 0.523),
    (6.59, 0.493),
    (8.00, 0.449),
    (9.89, 0.420),
    (13.89, 0.379),
)
RETRACTION_SOURCE = "benchmarks/ib_convergence.py calibrate, rows in benchmarks/results/ib_convergence.jsonl"
RETRACTION_KERNEL = "roma3"
# the retraction of the direct scheme, whose steady drag depends on dt and which is not calibrated
DIRECT_RETRACTION = 0.3


def retraction_range() -> tuple[float, float]:
    return RETRACTION_TABLE[0][0], RETRACTION_TABLE[-1][0]


def calibrated_retraction(d_over_h: float, kernel: str = RETRACTION_KERNEL) -> float:
    """``r_d`` (grid spacings) at ``d/h``, linear between the table's points.

    Raises ValueError for another kernel or a ``d/h`` outside the table, naming what is allowed."""
    if kernel != RETRACTION_KERNEL:
        raise ValueError(f"the retraction is calibrated for the {RETRACTION_KERNEL} kernel only, not {kernel!r}; give it explicitly")
    lo, hi = retraction_range()
    if not lo - 1e-6 <= d_over_h <= hi + 1e-6:
        raise ValueError(f"d/h = {d_over_h:.3g} is outside the calibrated retraction table ({lo:g} <= d/h <= {hi:g}); "
                         "give the retraction explicitly or change the resolution")
    x, y = zip(*RETRACTION_TABLE)
    return float(np.interp(d_over_h, x, y))
